"""The fixtures of the app tests, in one place pytest looks for them.

Test modules ask for them by name (``server``, ``rserver``, ``study_server``,
``page``, ...) and import only the helpers they call; importing a fixture
into a module that also takes it as an argument is what linters read as a
redefinition.
"""

from __future__ import annotations

from browser_support import page
from researcher_fixtures import rserver, training_dataset
from study_app_fixtures import study_db_template, study_server, study_template
from teleop_fixtures import corridor_dataset, server

__all__ = ["corridor_dataset", "page", "rserver", "server", "study_db_template", "study_server", "study_template",
           "training_dataset"]
