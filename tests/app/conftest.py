"""The fixtures of the app tests, in one place pytest looks for them.

Test modules ask for them by name (``server``, ``rserver``, ``study_server``,
``page``, ...) and import only the helpers they call; importing a fixture
into a module that also takes it as an argument is what linters read as a
redefinition.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from browser_support import page, page_at_failure, server_at_failure
from researcher_fixtures import rserver, training_dataset
from study_app_fixtures import study_db_template, study_server, study_template
from teleop_fixtures import corridor_dataset, server

__all__ = ["corridor_dataset", "page", "rserver", "server", "study_db_template", "study_server", "study_template",
           "training_dataset"]


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    """A failed browser test's report says what its page showed and what its server was
    doing, read before any fixture's teardown (the server it talks to stops first)."""
    report = yield
    pg = item.funcargs.get("page") if report.when == "call" and report.failed else None
    if pg is not None:
        report.sections.append(("page at failure", page_at_failure(pg, item.funcargs["tmp_path"] / "at-failure.png"
                                                                   if "tmp_path" in item.funcargs
                                                                   else Path(f"/tmp/{item.name}-at-failure.png"))))
        report.sections.append(("server at failure", server_at_failure(item.funcargs)))
    return report
