"""Fixtures of the study tests: the bundled scenarios imported once per
session, and a study on them planned once per session; each test gets a
private copy of the database file."""

from __future__ import annotations

import pytest
from study_fixtures import TEST_NODES, copy_db, register_models

from app.studies import create_study, load_study
from storage.store import BUNDLED_DIR, Store


@pytest.fixture(scope="session")
def bundled_template(tmp_path_factory):
    """A database file with the bundled scenarios and synthetic demos, no models."""
    path = tmp_path_factory.mktemp("bundled_template") / "bundled.db"
    with Store(path) as store:
        store.import_folder(BUNDLED_DIR, origin="bundled")  # scenarios and demos; not the bundled models
    return path


@pytest.fixture(scope="session")
def study_template(bundled_template, tmp_path_factory):
    """(database file, study code): the bundled data, two active models and a default study."""
    path = copy_db(bundled_template, tmp_path_factory.mktemp("study_template") / "template.db")
    with Store(path) as store:
        register_models(store, kinds=("nn-rtirl", "gan-rtirl"))
        code = create_study(store, name="template study", nodes=TEST_NODES, seed=3).code
    return path, code


@pytest.fixture
def study_store(study_template, tmp_path):
    """(store, study): a private copy of the template database."""
    path, code = study_template
    store = Store(copy_db(path, tmp_path / "study.db"))
    yield store, load_study(store, code)
    store.close()


@pytest.fixture
def bundled_store(study_store):
    """The bundled scenarios with active models (and the template study)."""
    return study_store[0]


@pytest.fixture
def no_model_store(bundled_template, tmp_path):
    """The bundled scenarios without any model."""
    store = Store(copy_db(bundled_template, tmp_path / "bare.db"))
    yield store
    store.close()
