"""The database's schema: the numbered migrations every ganrrt database is made of, in order.

A migration, once released, is history: it is never edited (a database made by it must open the
same way), only followed by a new one. ``PRAGMA user_version`` holds how many have been applied;
``storage.store.Store`` applies the rest under the write lock when it opens a file.
"""

from __future__ import annotations

import functools
import re

MIGRATIONS: list[str] = [
    # 1: the foundation
    """
    CREATE TABLE maps (
        name TEXT PRIMARY KEY,
        image_png BLOB NOT NULL,
        resolution REAL NOT NULL,
        origin_x REAL NOT NULL, origin_y REAL NOT NULL, origin_yaw REAL NOT NULL,
        negate INTEGER NOT NULL, occupied_thresh REAL NOT NULL, free_thresh REAL NOT NULL,
        sha256 TEXT NOT NULL
    );
    CREATE TABLE scenarios (
        id TEXT PRIMARY KEY,
        map TEXT NOT NULL REFERENCES maps(name),
        spec TEXT NOT NULL,
        split TEXT CHECK (split IN ('train', 'test')),
        origin TEXT NOT NULL DEFAULT 'import',
        created_at REAL NOT NULL
    );
    CREATE TABLE people (
        id TEXT PRIMARY KEY,
        role TEXT NOT NULL CHECK (role IN ('volunteer', 'participant')),
        created_at REAL NOT NULL
    );
    CREATE TABLE demos (
        id INTEGER PRIMARY KEY,
        name TEXT NOT NULL UNIQUE,
        scenario TEXT NOT NULL REFERENCES scenarios(id),
        volunteer TEXT NOT NULL,
        source TEXT NOT NULL CHECK (source IN ('teleop', 'synthetic', 'import')),
        poses TEXT NOT NULL,
        fingerprint TEXT NOT NULL UNIQUE,
        started_at REAL, finished_at REAL,
        created_at REAL NOT NULL,
        excluded_at REAL, excluded_by TEXT, exclude_reason TEXT
    );
    CREATE INDEX demos_scenario ON demos(scenario);
    CREATE TABLE assignments (
        volunteer TEXT NOT NULL,
        scenario TEXT NOT NULL REFERENCES scenarios(id),
        assigned_at REAL NOT NULL,
        closed_at REAL,
        PRIMARY KEY (volunteer, scenario, assigned_at)
    );
    CREATE TABLE drafts (
        volunteer TEXT PRIMARY KEY,
        scenario TEXT NOT NULL REFERENCES scenarios(id),
        poses TEXT NOT NULL,
        started_at REAL NOT NULL,
        updated_at REAL NOT NULL
    );
    CREATE TABLE models (
        id INTEGER PRIMARY KEY,
        kind TEXT NOT NULL,
        version INTEGER NOT NULL,
        params TEXT NOT NULL,
        weights BLOB NOT NULL,
        training_demos TEXT NOT NULL,
        log TEXT NOT NULL,
        metrics TEXT NOT NULL,
        run_id INTEGER,
        created_at REAL NOT NULL,
        UNIQUE (kind, version)
    );
    CREATE TABLE active_models (
        kind TEXT PRIMARY KEY,
        model_id INTEGER NOT NULL REFERENCES models(id)
    );
    CREATE TABLE training_runs (
        id INTEGER PRIMARY KEY,
        method TEXT NOT NULL,
        params TEXT NOT NULL,
        status TEXT NOT NULL,
        epoch INTEGER NOT NULL DEFAULT 0,
        epochs INTEGER NOT NULL,
        log TEXT NOT NULL DEFAULT '[]',
        checkpoint BLOB,
        model_id INTEGER REFERENCES models(id),
        error TEXT,
        pid INTEGER,
        created_at REAL NOT NULL,
        updated_at REAL NOT NULL
    );
    CREATE TABLE planned_paths (
        id INTEGER PRIMARY KEY,
        scenario TEXT NOT NULL REFERENCES scenarios(id),
        planner TEXT NOT NULL,
        model_id INTEGER REFERENCES models(id),
        seed INTEGER, nodes INTEGER,
        cost REAL, time_s REAL,
        path TEXT NOT NULL,
        purpose TEXT NOT NULL DEFAULT 'plan',
        created_at REAL NOT NULL
    );
    CREATE TABLE eval_runs (
        id INTEGER PRIMARY KEY,
        params TEXT NOT NULL,
        results TEXT NOT NULL,
        created_at REAL NOT NULL
    );
    CREATE TABLE studies (
        id INTEGER PRIMARY KEY,
        code TEXT NOT NULL UNIQUE,
        name TEXT NOT NULL,
        config TEXT NOT NULL,
        created_at REAL NOT NULL
    );
    CREATE TABLE responses (
        id INTEGER PRIMARY KEY,
        study_id INTEGER NOT NULL REFERENCES studies(id),
        participant TEXT NOT NULL,
        stage TEXT NOT NULL,
        trial TEXT NOT NULL,
        answer TEXT NOT NULL,
        shown TEXT NOT NULL,
        shown_at REAL, answered_at REAL NOT NULL,
        UNIQUE (study_id, participant, stage, trial)
    );
    """,
    # 2: study participants (one completion per participant id per study)
    """
    CREATE TABLE study_participants (
        study_id INTEGER NOT NULL REFERENCES studies(id),
        participant TEXT NOT NULL,
        started_at REAL NOT NULL,
        completed_at REAL,
        completion_code TEXT UNIQUE,
        PRIMARY KEY (study_id, participant)
    );
    """,
    # 3: the researcher's page: settings (the passphrase's salted scrypt hash,
    # never the passphrase) and every sign-in attempt, for rate limiting and audit
    """
    CREATE TABLE settings (
        key TEXT PRIMARY KEY,
        value TEXT NOT NULL,
        updated_at REAL NOT NULL
    );
    CREATE TABLE researcher_attempts (
        id INTEGER PRIMARY KEY,
        at REAL NOT NULL,
        client TEXT NOT NULL,
        name TEXT NOT NULL DEFAULT '',
        outcome TEXT NOT NULL CHECK (outcome IN ('ok', 'wrong', 'locked', 'unset'))
    );
    CREATE INDEX researcher_attempts_at ON researcher_attempts(at);
    CREATE INDEX researcher_attempts_client ON researcher_attempts(client, at);
    """,
    # 4: a session resumed by a reload (its browser's token, no passphrase) is logged
    # too, as 'resumed'. SQLite cannot change a CHECK in place: the table is rebuilt,
    # every row kept with its id (inside the migration's one transaction).
    """
    CREATE TABLE researcher_attempts_v4 (
        id INTEGER PRIMARY KEY,
        at REAL NOT NULL,
        client TEXT NOT NULL,
        name TEXT NOT NULL DEFAULT '',
        outcome TEXT NOT NULL CHECK (outcome IN ('ok', 'wrong', 'locked', 'unset', 'resumed'))
    );
    INSERT INTO researcher_attempts_v4 (id, at, client, name, outcome)
        SELECT id, at, client, name, outcome FROM researcher_attempts;
    DROP TABLE researcher_attempts;
    ALTER TABLE researcher_attempts_v4 RENAME TO researcher_attempts;
    CREATE INDEX researcher_attempts_at ON researcher_attempts(at);
    CREATE INDEX researcher_attempts_client ON researcher_attempts(client, at);
    """,
    # 5: a study can be closed to new participants (those who started may finish)
    """
    ALTER TABLE studies ADD COLUMN closed_at REAL;
    """,
    # 6: who withdrew from a study (their answers deleted): that anonymous id gives
    # the study nothing more, also from a page still open or a browser coming back
    """
    CREATE TABLE study_withdrawals (
        study_id INTEGER NOT NULL REFERENCES studies(id),
        participant TEXT NOT NULL,
        withdrawn_at REAL NOT NULL,
        PRIMARY KEY (study_id, participant)
    );
    """,
    # 7: the SHA-256 of a withdrawn participant's completion code (not the code): a lookup by
    # the code they were given says "withdrew already", as one by their id does
    """
    ALTER TABLE study_withdrawals ADD COLUMN code_sha256 TEXT;
    """,
    # 8: when an answered step was first shown and how often (a reload shows it again, and
    # shown_at, the last showing, then timed only the part after the reload)
    """
    ALTER TABLE responses ADD COLUMN first_shown_at REAL;
    ALTER TABLE responses ADD COLUMN times_shown INTEGER;
    """,
    # 9: the operator's `ganrrt researcher unlock` is logged as 'unlock': wrong passphrases
    # before it no longer count for the sign-in limits (they stay in the log). The table
    # is rebuilt for the CHECK as in 4, every row kept with its id.
    """
    CREATE TABLE researcher_attempts_v9 (
        id INTEGER PRIMARY KEY,
        at REAL NOT NULL,
        client TEXT NOT NULL,
        name TEXT NOT NULL DEFAULT '',
        outcome TEXT NOT NULL CHECK (outcome IN ('ok', 'wrong', 'locked', 'unset', 'resumed', 'unlock'))
    );
    INSERT INTO researcher_attempts_v9 (id, at, client, name, outcome)
        SELECT id, at, client, name, outcome FROM researcher_attempts;
    DROP TABLE researcher_attempts;
    ALTER TABLE researcher_attempts_v9 RENAME TO researcher_attempts;
    CREATE INDEX researcher_attempts_at ON researcher_attempts(at);
    CREATE INDEX researcher_attempts_client ON researcher_attempts(client, at);
    """,
    # 10: a step's showings before it is answered (when first, how often), kept over a restart of
    # the server: they were in its memory only, so an answer after a restart counted the showings
    # since (a QA pass). The answer takes them over and its row here goes.
    """
    CREATE TABLE study_showings (
        study_id INTEGER NOT NULL REFERENCES studies(id),
        participant TEXT NOT NULL,
        stage TEXT NOT NULL,
        trial TEXT NOT NULL,
        first_shown_at REAL NOT NULL,
        times_shown INTEGER NOT NULL,
        PRIMARY KEY (study_id, participant, stage, trial)
    );
    """,
    # 11: a volunteer's assignment counts each scenario's open assignments and looks up what the
    # volunteer drove: without these it scanned the whole assignments table once per scenario,
    # 482 ms a visitor at 1000 scenarios and 8000 past assignments, in the write lock (a QA pass)
    """
    CREATE INDEX assignments_scenario ON assignments(scenario, closed_at, assigned_at);
    CREATE INDEX demos_volunteer ON demos(volunteer);
    """,
]



def _split_sql(script: str) -> list[str]:
    return [s.strip() for s in script.split(";") if s.strip()]


@functools.cache
def _schema_tables() -> frozenset[str]:
    """The tables the migrations leave: created, less dropped, renames followed."""
    tables: set[str] = set()
    for script in MIGRATIONS:
        for stmt in _split_sql(script):
            if m := re.match(r"\s*CREATE TABLE (?:IF NOT EXISTS )?(\w+)", stmt, re.I):
                tables.add(m.group(1))
            elif m := re.match(r"\s*DROP TABLE (?:IF EXISTS )?(\w+)", stmt, re.I):
                tables.discard(m.group(1))
            elif m := re.match(r"\s*ALTER TABLE (\w+) RENAME TO (\w+)", stmt, re.I):
                tables.discard(m.group(1))
                tables.add(m.group(2))
    return frozenset(tables)
