"""What `pip install .` (not the checkout's editable install) puts on a machine.

The bundled data lives beside the code in the repository; an installed copy
must find it in the same place relative to its own code, or `ganrrt serve`
starts on an empty database.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = ("pyproject.toml", "README.md", "app", "planner", "training", "storage", "static_scenarios")


def files_under(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*")
            if p.is_file() and "__pycache__" not in p.parts}


@pytest.mark.slow
def test_an_installed_copy_finds_every_bundled_file(tmp_path):
    # built from a copy, so the build folder setuptools writes is not the checkout's
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(ROOT / name, src / name)
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                    "--target", str(target), str(src)], check=True, capture_output=True, timeout=300)

    # the installed code, imported on its own (not the checkout), says where its bundle is
    found = subprocess.run([sys.executable, "-c", "from storage.store import BUNDLED_DIR; print(BUNDLED_DIR)"],
                           cwd=tmp_path, env={"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"},
                           check=True, capture_output=True, text=True, timeout=120).stdout.strip()
    bundled = Path(found)
    assert bundled == (target / "static_scenarios").resolve()
    assert files_under(bundled) == files_under(ROOT / "static_scenarios")
    assert (bundled / "models").is_dir() and any((bundled / "models").iterdir())
