"""Fixtures shared by every test folder."""

from __future__ import annotations

from pathlib import Path

import pytest
from support import write_small_dataset

from storage.store import Store


@pytest.fixture
def small_dataset(tmp_path) -> Path:
    return write_small_dataset(tmp_path / "dataset")


@pytest.fixture
def fresh_store(tmp_path):
    store = Store(tmp_path / "test.db")
    yield store
    store.close()
