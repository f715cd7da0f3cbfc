"""The SQLite store: schema, transactions, round trips, assignments, drafts,
models and training runs."""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import sqlite3
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from support import demo_obj, write_demo, write_small_dataset

from planner.scenario import Demonstration
from storage.formats import FormatError, read_dataset
from storage.store import MIGRATIONS, Store, StoreError, _split_sql, model_file_json

ROOT = Path(__file__).resolve().parents[2]


def _demo(volunteer="v9", scenario="hall_a", source="teleop") -> Demonstration:
    o = demo_obj(volunteer)
    return Demonstration(scenario=scenario, volunteer=volunteer, source=source, poses=np.array(o["poses"]))


def test_schema_is_versioned_with_wal_and_foreign_keys(fresh_store):
    assert fresh_store.schema_version == len(MIGRATIONS)
    conn = fresh_store._conn()
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1
    assert conn.execute("PRAGMA busy_timeout").fetchone()[0] >= 1000
    with pytest.raises(sqlite3.IntegrityError):
        with fresh_store._write() as c:
            c.execute("INSERT INTO demos (name, scenario, volunteer, source, poses, fingerprint, created_at)"
                      " VALUES ('x', 'no_such_scenario', 'v', 'teleop', '[]', 'f', 0)")


def test_reopen_keeps_data_and_newer_schema_is_refused(tmp_path, small_dataset):
    path = tmp_path / "s.db"
    with Store(path) as s:
        s.import_folder(small_dataset)
    with Store(path) as s:
        assert s.scenario_ids() == ["hall_a"] and len(s.demos()) == 1
        with s._write() as c:
            c.execute(f"PRAGMA user_version = {len(MIGRATIONS) + 1}")
    with pytest.raises(StoreError, match="newer than this ganrrt"):
        Store(path)


def test_an_upgrade_is_refused_while_another_process_has_the_database_open(tmp_path):
    """An older ganrrt server left running beside a newer command: the command upgraded the file,
    and the server, which had read the version once, went on writing without the new tables (a
    withdrawn participant's showings kept; a QA pass). The upgrade waits until it is stopped."""
    path = tmp_path / "old.db"
    with database_of_schema(path, len(MIGRATIONS) - 1):
        pass
    with contextlib.closing(sqlite3.connect(path)) as c:  # as every ganrrt leaves it
        assert c.execute("PRAGMA journal_mode=WAL").fetchone()[0] == "wal"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sqlite3, sys, time\nc = sqlite3.connect(sys.argv[1])\n"
         "c.execute('SELECT count(*) FROM scenarios').fetchone()\nprint('open', flush=True)\ntime.sleep(120)",
         str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "open"
        with pytest.raises(StoreError, match=rf"needs upgrading from schema version {len(MIGRATIONS) - 1} to "
                                             rf"{len(MIGRATIONS)}, and process {holder.pid} has it open"):
            Store(path)
        with sqlite3.connect(path) as c:  # nothing was changed
            assert c.execute("PRAGMA user_version").fetchone()[0] == len(MIGRATIONS) - 1
    finally:
        holder.kill()
        holder.wait()
    # stopped: upgraded, though this process holds the file too (its own connections never count) ...
    with contextlib.closing(sqlite3.connect(path)) as own:
        own.execute("SELECT count(*) FROM scenarios").fetchone()
        with Store(path) as s:
            assert s.schema_version == len(MIGRATIONS) and s.upgraded_from == len(MIGRATIONS) - 1
            # ... and the check leaves this process's locks as they were: another process still sees
            # it (a first version probed the -shm file with a descriptor of its own, whose close
            # dropped SQLite's lock: the next process rebuilt the WAL index under the open store)
            seen = subprocess.run([sys.executable, "-c", "import sys\nfrom storage.store import _process_holding\n"
                                   "print(_process_holding(sys.argv[1]))", str(path)],
                                  capture_output=True, text=True, cwd=ROOT, timeout=60)
            assert seen.stdout.strip() == str(os.getpid()), seen.stderr


def test_a_store_refuses_to_write_once_a_newer_ganrrt_has_upgraded_the_file(tmp_path):
    """The other half: a process of this version, open while a newer one upgrades the file, stops
    writing (from this version on; older ones checked the version at open only)."""
    with Store(tmp_path / "s.db") as s:
        s.ensure_person("v-1", "volunteer")
        with sqlite3.connect(s.path) as newer:
            newer.execute(f"PRAGMA user_version = {len(MIGRATIONS) + 1}")
        with pytest.raises(StoreError, match=rf"was upgraded to schema version {len(MIGRATIONS) + 1} by a newer "
                                             r"ganrrt while this one \(schema \d+\) had it open; nothing was written"):
            s.ensure_person("v-2", "volunteer")
        assert [r["id"] for r in s._read("SELECT id FROM people ORDER BY id")] == ["v-1"]


@contextmanager
def database_of_schema(path, version: int):
    """A database file as a ganrrt of schema ``version`` made it (its first ``version`` migrations), open
    for the test to fill; stamped with that version when the block ends."""
    conn = sqlite3.connect(path)
    for script in MIGRATIONS[:version]:
        for stmt in _split_sql(script):
            conn.execute(stmt)
    yield conn
    conn.execute(f"PRAGMA user_version = {int(version)}")
    conn.commit()
    conn.close()


def test_migration_4_keeps_the_sign_in_log_and_takes_resumed_sessions(tmp_path):
    # A database made by a ganrrt of schema 3, with a sign-in log.
    path = tmp_path / "v3.db"
    with database_of_schema(path, 3) as conn:
        conn.execute("INSERT INTO researcher_attempts (id, at, client, name, outcome) VALUES "
                     "(7, 10.0, 'ip:a', 'Ada', 'ok'), (9, 11.0, 'ip:b', 'Mallory', 'wrong')")
        with pytest.raises(sqlite3.IntegrityError):  # schema 3 has no 'resumed'
            conn.execute("INSERT INTO researcher_attempts (at, client, outcome) VALUES (12.0, 'ip:a', 'resumed')")
    with Store(path) as s:
        assert s.schema_version == len(MIGRATIONS) >= 4
        assert [(r["id"], r["outcome"], r["name"]) for r in s.researcher_attempts()] == [
            (9, "wrong", "Mallory"), (7, "ok", "Ada")]
        s.record_researcher_attempt("ip:a", "resumed", "Ada", at=13.0)
        assert [r["outcome"] for r in s.researcher_attempts()] == ["resumed", "wrong", "ok"]
        assert [r["outcome"] for r in s.researcher_attempts(failed_only=True)] == ["wrong"]
        assert s.researcher_failures(0, client="ip:b") == [11.0]
        names = {r[0] for r in s._read("SELECT name FROM sqlite_master WHERE tbl_name = 'researcher_attempts'")}
        assert names == {"researcher_attempts", "researcher_attempts_at", "researcher_attempts_client"}
        with pytest.raises(sqlite3.IntegrityError):
            with s._write() as c:
                c.execute("INSERT INTO researcher_attempts (at, client, outcome) VALUES (1, 'x', 'bogus')")


def test_a_failed_write_leaves_nothing(fresh_store, small_dataset):
    fresh_store.import_folder(small_dataset)
    before = fresh_store.counts()
    with pytest.raises(RuntimeError):
        with fresh_store._write() as c:
            c.execute("INSERT INTO people (id, role, created_at) VALUES ('p1', 'volunteer', 0)")
            raise RuntimeError("crash in the middle")
    assert fresh_store.counts() == before


def test_import_conflicting_scenario_aborts_whole_import(tmp_path, fresh_store, small_dataset):
    fresh_store.import_folder(small_dataset)
    other = write_small_dataset(tmp_path / "other", with_demo=False)
    p = other / "scenarios" / "hall_a.json"
    p.write_text(p.read_text().replace('"x": 5.4', '"x": 5.3'))
    write_demo(other / "demos" / "new.json", demo_obj("v5") | {"poses": demo_obj()["poses"][:-1] + [[99.0, 5.3, 2.0, 0.0]]})
    before = fresh_store.counts()
    with pytest.raises(StoreError, match=r"hall_a.json: field 'id': scenario 'hall_a' is already stored with different content"):
        fresh_store.import_folder(other)
    assert fresh_store.counts() == before
    assert fresh_store.scenario("hall_a").goal.x == 5.4


def test_import_conflict_names_the_file_it_came_from_and_partial_skips_only_it(tmp_path, fresh_store,
                                                                               small_dataset):
    fresh_store.import_folder(small_dataset)
    other = write_small_dataset(tmp_path / "other", with_demo=False)
    # the conflicting scenario in a file not named after its id, plus a new valid one
    edited = other / "scenarios" / "my_edit.json"
    (other / "scenarios" / "hall_a.json").rename(edited)
    edited.write_text(edited.read_text().replace('"x": 5.4', '"x": 5.3'))
    fresh = other / "scenarios" / "hall_b.json"
    fresh.write_text(edited.read_text().replace('"hall_a"', '"hall_b"'))
    write_demo(other / "demos" / "on_conflict.json",
               demo_obj("v5") | {"poses": demo_obj()["poses"][:-1] + [[99.0, 5.3, 2.0, 0.0]]})
    write_demo(other / "demos" / "on_new.json",
               demo_obj("v6") | {"scenario": "hall_b", "poses": demo_obj()["poses"][:-1] + [[99.0, 5.3, 2.0, 0.0]]})
    before = fresh_store.counts()
    with pytest.raises(StoreError, match=r"other/scenarios/my_edit\.json: field 'id': scenario 'hall_a' is already "
                                         r"stored with different content.*nothing was imported"):
        fresh_store.import_folder(other)
    assert fresh_store.counts() == before

    rep = fresh_store.import_folder(other, partial=True)
    assert rep.scenarios_added == ["hall_b"] and rep.demos_added == 1
    rejected = {Path(e.file).name: e.message for e in rep.rejected}
    assert set(rejected) == {"my_edit.json", "on_conflict.json"}
    assert "already stored with different content" in rejected["my_edit.json"]
    assert rejected["on_conflict.json"] == "its scenario 'hall_a' was rejected"
    assert fresh_store.scenario("hall_a").goal.x == 5.4  # the stored one untouched
    assert [d.volunteer for d in fresh_store.demos(scenario="hall_b")] == ["v6"]


def test_import_refuses_ids_and_map_names_differing_only_in_letter_case(tmp_path, fresh_store, small_dataset):
    # On a disk that ignores case the two would be one file: an export would lose one of them.
    fresh_store.import_folder(small_dataset)
    other = write_small_dataset(tmp_path / "other", with_demo=False)
    twin = other / "scenarios" / "HALL_A.json"
    (other / "scenarios" / "hall_a.json").rename(twin)
    twin.write_text(twin.read_text().replace('"hall_a"', '"HALL_A"').replace('"x": 5.4', '"x": 5.3'))
    before = fresh_store.counts()
    with pytest.raises(StoreError, match=r"HALL_A\.json: field 'id': scenario 'HALL_A' differs from the stored "
                                         r"'hall_a' only in letter case.*nothing was imported"):
        fresh_store.import_folder(other)
    assert fresh_store.counts() == before

    maps = write_small_dataset(tmp_path / "maps_twin", with_demo=False)
    (maps / "maps" / "hall.yaml").rename(maps / "maps" / "Hall.yaml")
    scn = maps / "scenarios" / "hall_a.json"
    scn.rename(maps / "scenarios" / "hall_c.json")
    (maps / "scenarios" / "hall_c.json").write_text(
        scn.with_name("hall_c.json").read_text().replace('"hall_a"', '"hall_c"').replace("hall.yaml", "Hall.yaml"))
    rep = fresh_store.import_folder(maps, partial=True)
    rejected = {Path(e.file).name: e.message for e in rep.rejected}
    assert "map 'Hall' differs from the stored 'hall' only in letter case" in rejected["Hall.yaml"]
    assert rejected["hall_c.json"] == "its map 'Hall' was rejected"
    assert fresh_store.scenario_ids() == ["hall_a"] and fresh_store.counts() == before

    # the same name with other content: refused with what to do about it (it said only that)
    edited = write_small_dataset(tmp_path / "map_edited", with_demo=False)
    yaml = edited / "maps" / "hall.yaml"
    yaml.write_text(yaml.read_text().replace("free_thresh: 0.196", "free_thresh: 0.2"))
    with pytest.raises(StoreError, match=r"hall\.yaml: map 'hall' is already stored with different content; a map "
                                         r"is named after its YAML file: rename the file"):
        fresh_store.import_folder(edited)


def test_a_non_ganrrt_file_given_as_the_database_is_refused_and_left_alone(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("not a database")
    with pytest.raises(StoreError, match=r"notes\.txt: cannot be opened as a ganrrt database"):
        Store(text)
    assert text.read_text() == "not a database"
    with pytest.raises(StoreError, match="is a folder, not a database file"):
        Store(tmp_path)  # SQLite says "unable to open database file"
    other = tmp_path / "other_app.sqlite"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE notes (body TEXT)")
    with pytest.raises(StoreError, match="an SQLite database with tables, but not a ganrrt one"):
        Store(other)
    with sqlite3.connect(other) as conn:
        tables = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
        assert tables == ["notes"] and conn.execute("PRAGMA user_version").fetchone()[0] == 0


def test_ids_beyond_sqlite_integers_name_nothing(fresh_store):
    huge = 10 ** 20
    assert fresh_store.model(huge) is None and fresh_store.model(str(huge)) is None
    assert fresh_store.model(f"gan-rtirl:{huge}") is None
    assert fresh_store.run(huge) is None and fresh_store.study(str(huge)) is None


def test_import_is_idempotent(fresh_store, small_dataset):
    rep1 = fresh_store.import_folder(small_dataset)
    rep2 = fresh_store.import_folder(small_dataset)
    assert rep1.scenarios_added == ["hall_a"] and rep1.demos_added == 1
    assert rep2.scenarios_unchanged == ["hall_a"] and rep2.demos_added == 0 and rep2.demos_unchanged == 1


def test_an_export_is_one_state_of_the_database_whatever_another_process_commits_meanwhile(
        tmp_path, fresh_store, small_dataset, monkeypatch):
    """An export read scenarios and demonstrations query by query: an import committed between
    them gave a folder that never matched the database (100 scenarios with 509 of 206 or 824 demos)."""
    fresh_store.import_folder(small_dataset)
    other = Store(fresh_store.path)  # another connection, as another process would have
    read_demos = fresh_store.demos

    def demos_after_a_commit(*a, **k):
        if not other.demos(volunteer="v2"):
            other.save_demo(_demo("v2"))  # lands between the export's reads
        return read_demos(*a, **k)
    monkeypatch.setattr(fresh_store, "demos", demos_after_a_commit)
    fresh_store.export_folder(tmp_path / "out")
    assert [d.volunteer for d in read_dataset(tmp_path / "out").demos] == ["v1"]  # before the commit
    assert sorted(d.volunteer for d in fresh_store.demos()) == ["v1", "v2"]  # and the commit is stored
    other.close()


def test_import_export_import_round_trips_exactly(tmp_path, fresh_store, small_dataset):
    fresh_store.import_folder(small_dataset)
    fresh_store.save_demo(_demo("v2"), started_at=1.0, finished_at=9.0)
    out1 = tmp_path / "out1"
    fresh_store.export_folder(out1)
    again = Store(tmp_path / "again.db")
    again.import_folder(out1)
    out2 = tmp_path / "out2"
    again.export_folder(out2)
    a, b = read_dataset(out1), read_dataset(out2)
    assert a.scenarios.keys() == b.scenarios.keys() == {"hall_a"}
    sa, sb = a.scenarios["hall_a"], b.scenarios["hall_a"]
    assert np.array_equal(sa.map.image, sb.map.image)
    assert (sa.start, sa.goal, sa.pedestrians, sa.split) == (sb.start, sb.goal, sb.pedestrians, sb.split)
    key = lambda d: (d.volunteer, d.source)  # noqa: E731
    da, db_ = sorted(a.demos, key=key), sorted(b.demos, key=key)
    assert [key(d) for d in da] == [("v1", "import"), ("v2", "teleop")]
    assert all(np.array_equal(x.poses, y.poses) for x, y in zip(da, db_))
    # the files themselves are identical, byte for byte
    files1 = sorted(p.relative_to(out1) for p in out1.rglob("*") if p.is_file())
    files2 = sorted(p.relative_to(out2) for p in out2.rglob("*") if p.is_file())
    assert files1 == files2
    assert all((out1 / f).read_bytes() == (out2 / f).read_bytes() for f in files1)
    # and the originally imported demo keeps its poses exactly
    orig = read_dataset(small_dataset).demos[0]
    assert np.array_equal(next(d for d in da if d.volunteer == "v1").poses, orig.poses)
    again.close()


def test_save_demo_validates_and_names_the_field(fresh_store, small_dataset):
    fresh_store.import_folder(small_dataset)
    bad = _demo()
    bad = Demonstration(bad.scenario, bad.volunteer, bad.source, bad.poses[: len(bad.poses) // 2])
    before = fresh_store.counts()
    with pytest.raises(FormatError, match=r"field 'poses\[\d+\]': last pose is .* from the goal"):
        fresh_store.save_demo(bad)
    assert fresh_store.counts() == before
    with pytest.raises(FormatError, match="unknown scenario 'nope'"):
        fresh_store.save_demo(_demo(scenario="nope"))


def test_assignment_spreads_volunteers_and_skips_driven(tmp_path, fresh_store, small_dataset):
    fresh_store.import_folder(small_dataset)
    # a second scenario on the same map
    extra = write_small_dataset(tmp_path / "b", with_demo=False)
    p = extra / "scenarios" / "hall_a.json"
    p.write_text(p.read_text().replace('"hall_a"', '"hall_b"').replace('"x": 5.4', '"x": 5.2'))
    p.rename(extra / "scenarios" / "hall_b.json")
    fresh_store.import_folder(extra)
    # equal coverage (no human demos anywhere) for the concurrency part
    fresh_store.exclude_demo(fresh_store.demos()[0].db_id, by="test")
    a = fresh_store.assign_scenario("alice")
    b = fresh_store.assign_scenario("bob")
    assert {a, b} == {"hall_a", "hall_b"}, "two volunteers at once get different scenarios"
    assert fresh_store.assign_scenario("alice") == a, "an open assignment is kept"
    assert fresh_store.current_assignment("alice") == a
    fresh_store.save_demo(_demo("alice", scenario="hall_a") if a == "hall_a" else
                          Demonstration("hall_b", "alice", "teleop", _hall_b_poses()))
    assert fresh_store.current_assignment("alice") is None
    nxt = fresh_store.assign_scenario("alice")
    assert nxt is not None and nxt != a, "a driven scenario is not assigned again"
    # with unequal coverage the least-driven scenario goes first
    fresh_store.save_demo(Demonstration(nxt, "alice", "teleop",
                                        _demo("alice").poses if nxt == "hall_a" else _hall_b_poses()))
    assert fresh_store.assign_scenario("alice") is None, "alice drove everything"
    assert fresh_store.assign_scenario("dave") == a, "bob's open assignment counts: dave gets the scenario bob is not on"


def test_a_volunteers_assignment_reads_indexes_not_the_whole_assignments_table(fresh_store):
    """It scanned every past assignment once per scenario (482 ms a visitor at 1000 scenarios
    and 8000 past assignments, in the write lock; a QA pass): the counts and lookups go through
    indexes (migration 11), so the time grows with the scenarios, not with the visits."""
    from storage.store import ASSIGNMENT_LOADS

    with fresh_store._in_use():
        steps = [r[-1] for r in fresh_store._conn().execute("EXPLAIN QUERY PLAN " + ASSIGNMENT_LOADS, (0.0, "v", "v"))]
    assert [s.split(" USING")[0] for s in steps if s.startswith("SCAN")] == ["SCAN s"], steps  # the scenarios once
    assert any("assignments_scenario" in s for s in steps) and any("demos_volunteer" in s for s in steps), steps


def test_each_volunteer_walks_the_scenarios_in_an_order_of_their_own(tmp_path):
    """After the first scenario every volunteer went on in alphabetical order (a skip or a
    drive at a time): all of them met the same neighbours, and a new scenario late in the
    alphabet was reached after dozens of others with just as few demonstrations."""
    with Store(tmp_path / "s.db") as store:
        store.load_bundled()  # 100 scenarios, only synthetic demos: every one equally needed
        ids = sorted(store.scenario_ids())
        walks = {}
        for v in ("vol-a", "vol-b", "vol-c"):
            walk = []
            for _ in range(30):
                sid = store.assign_scenario(v)
                walk.append(sid)
                store.skip_assignment(v, sid)
            walks[v] = walk
    for v, walk in walks.items():
        assert len(set(walk)) == 30, "no scenario twice"
        pos = [ids.index(sid) for sid in walk]
        next_along = sum(b == a + 1 for a, b in zip(pos, pos[1:]))
        assert next_along <= 3, f"{v} walked alphabetically: {walk}"
    # and the volunteers' walks differ from the first step on
    assert len({w[0] for w in walks.values()}) == 3 and walks["vol-a"][:5] != walks["vol-b"][:5]


def _hall_b_poses():
    o = demo_obj("alice")
    poses = np.array(o["poses"])
    poses[-1, 1] = 5.2
    return poses


def test_drafts_upsert_and_clear_on_submit(fresh_store, small_dataset):
    fresh_store.import_folder(small_dataset)
    d = _demo("carol")
    fresh_store.save_draft("carol", "hall_a", d.poses[:10], started_at=100.0)
    fresh_store.save_draft("carol", "hall_a", d.poses[:20], started_at=100.0)
    got = fresh_store.draft("carol")
    assert got["scenario"] == "hall_a" and np.array_equal(got["poses"], d.poses[:20])
    fresh_store.save_demo(d)
    assert fresh_store.draft("carol") is None


def test_models_are_versioned_never_overwritten(fresh_store):
    i1, v1 = fresh_store.save_model("gan-rtirl", {"h": 10}, b"\x00w1", [1, 2], [{"epoch": 1}], {"homotopy": 0.9})
    i2, v2 = fresh_store.save_model("gan-rtirl", {"h": 10}, b"\x00w2", [1, 2], [], {})
    assert (v1, v2) == (1, 2) and i1 != i2
    assert fresh_store.model("gan-rtirl:1")["weights"] == b"\x00w1"
    assert fresh_store.model(i2)["weights"] == b"\x00w2"
    fresh_store.set_active_model(i1)
    assert fresh_store.active_model("gan-rtirl")["version"] == 1
    fresh_store.set_active_model(i2)
    assert fresh_store.active_model("gan-rtirl")["version"] == 2
    assert [m["active"] for m in fresh_store.models("gan-rtirl")] == [False, True]
    with pytest.raises(StoreError):
        fresh_store.set_active_model(999)


def strict_json(text: str):
    """Parse as standard JSON (Python's json alone also takes NaN and Infinity)."""
    def refuse(word):
        raise ValueError(f"not JSON: {word}")
    return json.loads(text, parse_constant=refuse)


def test_numbers_with_no_value_are_stored_as_standard_json(fresh_store):
    """Epoch 1's class change and a metric over no plans are NaN; stored as Python writes them
    (NaN), SQLite's json functions, jq and browsers refused the whole log or model file."""
    log = [{"epoch": 1, "class_change": math.nan, "train_fd": 0.5}, {"epoch": 2, "class_change": 0.25}]
    mid, _ = fresh_store.save_model("rtirl", {"seed": 0}, b"w", [1], log, {"test_fd": math.nan, "best_epoch": 2})
    rid = fresh_store.create_run("rtirl", {"seed": 0}, epochs=2)
    fresh_store.update_run(rid, log=log)
    with sqlite3.connect(fresh_store.path) as conn:
        got = conn.execute("SELECT json_extract(log, '$[0].class_change'), json_extract(log, '$[1].class_change'),"
                           " json_extract(metrics, '$.best_epoch') FROM models WHERE id = ?", (mid,)).fetchone()
        assert got == (None, 0.25, 2)
        assert conn.execute("SELECT json_extract(log, '$[0].train_fd') FROM training_runs WHERE id = ?",
                            (rid,)).fetchone() == (0.5,)
    # read back, a number with no value is NaN again for the code that computes with it
    m = fresh_store.model(mid)
    assert math.isnan(m["log"][0]["class_change"]) and m["log"][1]["class_change"] == 0.25
    assert math.isnan(m["metrics"]["test_fd"]) and m["metrics"]["best_epoch"] == 2
    assert math.isnan(fresh_store.run(rid)["log"][0]["class_change"])
    assert math.isnan(fresh_store.run_progress(rid)["log"][0]["class_change"])
    file_obj = strict_json(model_file_json(m))
    assert file_obj["log"][0]["class_change"] is None and file_obj["metrics"]["test_fd"] is None


def test_an_evaluation_with_metrics_of_no_value_is_stored_as_standard_json(fresh_store):
    """A planner whose every plan failed has NaN distances; a scene with no people an infinite
    distance to them: stored as Python writes them, SQLite's json_extract refused the whole row."""
    params = {"planners": ["rrt", "gan-rrt*"], "models": {"rrt": None, "gan-rrt*": "gan-rtirl:1"}}
    results = {"params": params,
               "table": {"rrt": {"homotopy_rate": [0.5, 0.1], "dissimilarity": [math.nan, math.nan]}},
               "per_scenario": [{"planner": "rrt", "scenario": "a", "ok": True, "min_ped_distance": math.inf},
                                {"planner": "rrt", "scenario": "b", "ok": False, "error": "no path"}]}
    eid = fresh_store.save_eval_run(params, results)
    with sqlite3.connect(fresh_store.path) as conn:
        row = conn.execute("SELECT json_extract(results, '$.table.rrt.homotopy_rate[0]'),"
                           " json_extract(results, '$.table.rrt.dissimilarity[0]'), params, results"
                           " FROM eval_runs WHERE id = ?", (eid,)).fetchone()
    assert row[:2] == (0.5, None)
    strict_json(row[2]), strict_json(row[3])
    run = fresh_store.eval_runs()[0]
    assert run["params"] == params and run["results"]["params"]["models"]["rrt"] is None  # no model: None
    assert all(math.isnan(v) for v in run["results"]["table"]["rrt"]["dissimilarity"])
    assert run["results"]["table"]["rrt"]["homotopy_rate"] == [0.5, 0.1]
    rows = run["results"]["per_scenario"]
    assert math.isnan(rows[0]["min_ped_distance"]) and rows[1] == results["per_scenario"][1]


def test_one_evaluation_is_read_by_its_id_and_the_list_holds_no_results(fresh_store):
    """What the Evaluation tab reads: the list (id, params, time) without the large results, one
    evaluation whole by id, and the newest id (to notice one stored by ``ganrrt eval``)."""
    assert fresh_store.eval_run_summaries() == [] and fresh_store.newest_eval_id() is None
    assert fresh_store.eval_run(1) is None
    first = fresh_store.save_eval_run({"split": "test"}, {"params": {"split": "test"}, "table": {},
                                                          "per_scenario": [{"ok": True}]})
    second = fresh_store.save_eval_run({"split": "all"}, {"params": {"split": "all"}, "table": {}, "per_scenario": []})
    summaries = fresh_store.eval_run_summaries()
    assert [r["id"] for r in summaries] == [first, second] and "results" not in summaries[0]
    assert summaries[1]["params"] == {"split": "all"} and summaries[1]["created_at"] > 0
    assert fresh_store.eval_run(first) == fresh_store.eval_runs()[0]
    assert fresh_store.newest_eval_id() == second


def test_the_bundled_model_files_are_standard_json():
    for path in sorted((Path(__file__).resolve().parents[2] / "static_scenarios" / "models").glob("*.json")):
        strict_json(path.read_text(encoding="utf-8"))


def test_training_run_updates(fresh_store):
    rid = fresh_store.create_run("rtirl", {"seed": 1}, epochs=5)
    fresh_store.update_run(rid, status="running", epoch=2, log=[{"epoch": 1}, {"epoch": 2}], checkpoint=b"ck")
    r = fresh_store.run(rid)
    assert (r["status"], r["epoch"], r["checkpoint"]) == ("running", 2, b"ck") and len(r["log"]) == 2
    with pytest.raises(ValueError, match="unknown training-run field"):
        fresh_store.update_run(rid, statuss="x")


def test_concurrent_writers_from_threads(fresh_store, small_dataset):
    fresh_store.import_folder(small_dataset)
    errors = []

    def work(k):
        try:
            for j in range(20):
                fresh_store.ensure_person(f"p{k}-{j}", "volunteer")
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert fresh_store.counts()["people"] == 80


@pytest.fixture
def zone_not_utc(monkeypatch):
    """A server whose local time is not UTC (a POSIX zone string: no tz database needed)."""
    monkeypatch.setenv("TZ", "XST+5")
    time.tzset()
    yield
    monkeypatch.undo()
    time.tzset()


def test_exclude_demo_keeps_it_but_hides_it(fresh_store, small_dataset, zone_not_utc):
    fresh_store.import_folder(small_dataset)
    d = fresh_store.demos()[0]
    fresh_store.exclude_demo(d.db_id, by="researcher", reason="drove into a wall")
    assert fresh_store.demos() == []
    kept = fresh_store.demos(include_excluded=True)
    assert len(kept) == 1
    info = fresh_store.demo_info()[0]
    assert info["excluded_by"] == "researcher" and info["exclude_reason"] == "drove into a wall"
    # a second exclusion (another researcher's, another server's) leaves the first's name, time and reason
    # (its time as the pages write it: local, with the zone; it wrote UTC where the pages wrote local time)
    from app.wording import when
    assert when(info["excluded_at"]).endswith(" XST")
    with pytest.raises(StoreError, match=rf"demonstration {d.db_id} was excluded already, by researcher on "
                                         rf"{re.escape(when(info['excluded_at']))}$"):
        fresh_store.exclude_demo(d.db_id, by="Zed", reason="second")
    assert fresh_store.demo_info()[0] == info
    with pytest.raises(StoreError, match="no demonstration with id 999"):
        fresh_store.exclude_demo(999, by="Zed")
    with pytest.raises(StoreError, match="no demonstration with id 999"):
        fresh_store.include_demo(999)
    fresh_store.include_demo(d.db_id)
    fresh_store.include_demo(d.db_id)  # in use already: stays so
    assert len(fresh_store.demos()) == 1


def test_an_export_with_excluded_demos_says_so_and_its_import_excludes_them_again(tmp_path, fresh_store,
                                                                                   small_dataset):
    """An export with the excluded demos wrote them as ordinary ones: re-imported, they went into training."""
    from storage.formats import DatasetInvalid

    fresh_store.import_folder(small_dataset)
    d = fresh_store.demos()[0]
    fresh_store.exclude_demo(d.db_id, by="Ada, lab", reason='drove into a wall, "twice"')
    before = fresh_store.demo_info()[0]
    plain, full = tmp_path / "plain", tmp_path / "full"
    fresh_store.export_folder(plain)
    assert not (plain / "excluded.csv").exists() and not list((plain / "demos").glob("*.json"))
    fresh_store.export_folder(full, include_excluded=True)
    lines = (full / "excluded.csv").read_text().splitlines()
    assert lines[0] == "demo,excluded_by,excluded_at,reason" and lines[1].startswith(f"{d.id},")
    with Store(tmp_path / "again.db") as other:
        rep = other.import_folder(full)
        assert rep.demos_added == 1 and rep.demos_excluded == 1 and "1 of them excluded" in rep.summary()
        assert other.demos() == []
        got = other.demo_info()[0]
        assert (got["excluded_by"], got["exclude_reason"]) == ("Ada, lab", 'drove into a wall, "twice"')
        assert abs(got["excluded_at"] - before["excluded_at"]) < 1.0  # written to the second
    # a bad row names its line and column; nothing is imported
    (full / "excluded.csv").write_text("demo,excluded_by,excluded_at,reason\nnowhere,Ada,2026-12-18T10:00:00,x\n"
                                       f"{d.id},Ada,yesterday,x\n")
    with Store(tmp_path / "third.db") as third:
        with pytest.raises(DatasetInvalid) as err:
            third.import_folder(full)
        text = str(err.value)
        assert "excluded.csv: field 'line 2: demo': no demos/nowhere.json" in text
        assert "excluded.csv: field 'line 3: excluded_at': 'yesterday' is not an ISO 8601 time" in text
        assert third.counts()["demos"] == 0



def test_a_broken_or_partly_bad_exclusion_list_never_lets_an_excluded_demo_in(tmp_path, fresh_store, small_dataset):
    """Found by the QA pass: an unclosed quote swallowed the next rows (that demo was imported
    included), --partial imported the demo of a bad row as an ordinary one, line numbers
    counted records, a BOM read as a missing column, and an import onto stored demos dropped
    the exclusions without a word."""
    from storage.formats import DatasetInvalid

    fresh_store.import_folder(small_dataset)
    d = fresh_store.demos()[0]
    fresh_store.exclude_demo(d.db_id, by="Ada", reason="r")
    full = tmp_path / "full"
    fresh_store.export_folder(full, include_excluded=True)
    csv_file = full / "excluded.csv"
    head = "demo,excluded_by,excluded_at,reason\n"

    def refused(text, *words, partial=False):
        csv_file.write_bytes(text.encode("utf-8") if isinstance(text, str) else text)
        with Store(tmp_path / f"t{len(list(tmp_path.glob('t*.db')))}.db") as st:
            with pytest.raises(DatasetInvalid) as err:
                st.import_folder(full, partial=partial)
            assert st.counts()["demos"] == 0
        for w in words:
            assert w in str(err.value), str(err.value)

    # an unclosed quote: the whole file is unreadable, refused even with --partial, naming the line
    refused(head + f'{d.id},Ada,2026-12-18T10:00:00,"oops\nnowhere,Bob,2026-12-18T10:00:00,y\n',
            "line 2: not valid CSV", "even with --partial", partial=True)
    # a bad time after a reason over three lines: the line where its row starts
    refused(head + f'{d.id},Ada,2026-12-18T10:00:00,"a\nlong\nreason"\nx,Bob,bad,y\n', "field 'line 5: demo'")
    # a spreadsheet's BOM is fine
    csv_file.write_bytes(b"\xef\xbb\xbf" + (head + f"{d.id},Ada,2026-12-18T10:00:00+00:00,r\n").encode())
    with Store(tmp_path / "bom.db") as st:
        assert st.import_folder(full).demos_excluded == 1 and st.demos() == []
    # --partial with a bad row: its demo is held back, not imported as one to train on
    csv_file.write_text(head + f"{d.id},Ada,yesterday,r\n")
    with Store(tmp_path / "partial.db") as st:
        rep = st.import_folder(full, partial=True)
        assert rep.demos_added == 0 and st.counts()["demos"] == 0
        assert any(f"{d.id}.json: held back: its row in excluded.csv is invalid" in str(e) for e in rep.rejected)
    # a short row names the missing column; an empty file lists nobody
    refused(head + f"{d.id},Ada\n", "field 'line 2: excluded_at': missing: the row has 2 of 4 columns")
    csv_file.write_text("")
    with Store(tmp_path / "empty.db") as st:
        assert st.import_folder(full).demos_excluded == 0 and len(st.demos()) == 1
    # onto a store that has the demo already: said, the stored state kept
    csv_file.write_text(head + f"{d.id},Ada,2026-12-18T10:00:00,r\n")
    fresh_store.include_demo(d.db_id)
    rep = fresh_store.import_folder(full)
    assert rep.exclusions_not_applied == 1 and "stay as stored" in rep.summary()
    assert len(fresh_store.demos()) == 1


# ---------------------------------------------------------------- crashes and concurrent opens


def test_a_failed_write_inside_a_transaction_dooms_all_of_it(fresh_store):
    """store.atomic() groups writes; an error inside, even one a caller catches,
    leaves none of them stored."""
    with pytest.raises(StoreError, match="nothing of it was stored"):
        with fresh_store.atomic():
            fresh_store.save_model("rtirl", {}, b"w1", [], [], {})
            try:
                fresh_store.set_active_model(9999)  # no such model
            except StoreError:
                pass
    assert fresh_store.models() == []
    with fresh_store.atomic():
        mid, _ = fresh_store.save_model("rtirl", {}, b"w1", [], [], {})
        fresh_store.set_active_model(mid)
    assert fresh_store.active_model("rtirl")["id"] == mid


def test_when_sqlite_has_rolled_back_itself_the_real_error_is_raised(fresh_store):
    """A full disk: SQLite ends the transaction itself; the store's own ROLLBACK
    raised 'cannot rollback - no transaction is active' over the real cause."""
    with pytest.raises(sqlite3.OperationalError, match="database or disk is full"):
        with fresh_store._write() as conn:
            conn.execute("ROLLBACK")  # what SQLite does on SQLITE_FULL
            raise sqlite3.OperationalError("database or disk is full")
    fresh_store.save_model("rtirl", {}, b"w", [], [], {})  # and the store writes on
    assert len(fresh_store.models()) == 1


def test_the_bundled_data_loads_all_or_nothing(tmp_path, small_dataset, monkeypatch):
    with Store(tmp_path / "b.db") as s:
        def killed(paths):
            raise KeyboardInterrupt  # as if the process died after the scenarios were written

        monkeypatch.setattr(s, "import_model_files", killed)
        with pytest.raises(KeyboardInterrupt):
            s.load_bundled(small_dataset)
        assert s.holds_no_data() and not s.bundle_loaded() and s.scenario_ids() == []
        monkeypatch.undo()
        rep = s.load_bundled(small_dataset)
        assert rep.scenarios_added == ["hall_a"] and s.bundle_loaded() and not s.holds_no_data()


def test_a_stored_model_without_an_active_one_is_activated_by_the_bundle(tmp_path, fresh_store):
    """A database left with the bundled model stored but not active (a load
    interrupted before loads were one transaction) got it never activated:
    the import skipped weights it had, and planning said no model was stored."""
    rec = {"kind": "rtirl", "params": {}, "weights": b"bundled", "training_demos": [], "log": [], "metrics": {}}
    f = tmp_path / "rtirl.json"
    f.write_text(model_file_json(rec))
    mid, _ = fresh_store.save_model("rtirl", {}, b"bundled", [], [], {})
    assert fresh_store.active_model("rtirl") is None
    assert fresh_store.import_model_files([f]) == []  # nothing new stored
    assert fresh_store.active_model("rtirl")["id"] == mid


CREATE_AT = """
import sys, time
sys.path.insert(0, {root!r})
from storage.store import Store
time.sleep(max(0.0, {at} - time.time()))
with Store({db!r}) as s:
    print(s.schema_version)
"""


def test_processes_creating_one_database_at_once_all_open_it(tmp_path):
    """The schema version was read before the write lock: a second process saw
    version 0 and failed on 'table maps already exists'."""
    root = str(Path(__file__).resolve().parents[2])
    for attempt in range(4):
        db = tmp_path / f"race{attempt}.db"
        at = time.time() + 1.5
        procs = [subprocess.Popen([sys.executable, "-c", CREATE_AT.format(root=root, at=at, db=str(db))],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(3)]
        outs = [p.communicate(timeout=60) for p in procs]
        assert [p.returncode for p in procs] == [0, 0, 0], [e for _, e in outs]
        assert {o.strip() for o, _ in outs} == {str(len(MIGRATIONS))}


def test_a_database_with_a_table_missing_is_refused_by_name(tmp_path):
    db = tmp_path / "d.db"
    Store(db).close()
    conn = sqlite3.connect(db)
    conn.execute("DROP TABLE demos")
    conn.commit()
    conn.close()
    with pytest.raises(StoreError, match=r"d\.db: a damaged or incomplete ganrrt database: table\(s\) demos missing"):
        Store(db)


def test_close_lets_a_write_under_way_in_another_thread_finish(fresh_store):
    """A server stopping while a page's callback used the store closed the connection under it:
    the write was cut in the middle, and once a query's C call crashed the process (a
    segmentation fault in a CI run). Now close waits for what is under way, and refuses the rest."""
    from storage.store import Store, StoreClosedError

    started, done = threading.Event(), {}

    def write():
        with fresh_store.atomic() as conn:
            conn.execute("INSERT INTO settings (key, value, updated_at) VALUES ('qa.a', '1', 0)")
            started.set()
            time.sleep(0.5)
            conn.execute("INSERT INTO settings (key, value, updated_at) VALUES ('qa.b', '1', 0)")
        done["ok"] = True

    t = threading.Thread(target=write)
    t.start()
    started.wait(10)
    fresh_store.close()
    t.join(10)
    assert done.get("ok"), "the write was cut"
    with Store(fresh_store.path) as again:
        assert again._read("SELECT count(*) FROM settings WHERE key LIKE 'qa.%'")[0][0] == 2
    with pytest.raises(StoreClosedError):
        fresh_store.counts()


def test_migration_9_keeps_the_sign_in_log_and_takes_unlocks(tmp_path):
    path = tmp_path / "v8.db"  # a database made by a ganrrt of schema 8, with a sign-in log
    with database_of_schema(path, 8) as conn:
        conn.execute("INSERT INTO researcher_attempts (id, at, client, name, outcome) VALUES "
                     "(7, 10.0, 'ip:a', 'Ada', 'ok'), (9, 11.0, 'ip:b', 'Mallory', 'wrong'), (12, 12.0, 'ip:a', "
                     "'Ada', 'resumed')")
        with pytest.raises(sqlite3.IntegrityError):  # schema 8 has no 'unlock'
            conn.execute("INSERT INTO researcher_attempts (at, client, outcome) VALUES (13.0, 'cli', 'unlock')")
    with Store(path) as s:
        assert s.schema_version == len(MIGRATIONS) >= 9
        assert [(r["id"], r["outcome"]) for r in s.researcher_attempts()] == [(12, "resumed"), (9, "wrong"),
                                                                              (7, "ok")]
        assert s.researcher_failures(0) == [11.0] and s.researcher_signed_in_before("ip:a", 0)
        assert s.unlock_researcher_sign_in(0, by="op") == 1
        assert s.researcher_failures(0) == [] and s.researcher_failures(0, client="ip:b") == []
        assert [r["outcome"] for r in s.researcher_attempts()][0] == "unlock"
        names = {r[0] for r in s._read("SELECT name FROM sqlite_master WHERE tbl_name = 'researcher_attempts'")}
        assert names == {"researcher_attempts", "researcher_attempts_at", "researcher_attempts_client"}
        with pytest.raises(sqlite3.IntegrityError):
            with s._write() as c:
                c.execute("INSERT INTO researcher_attempts (at, client, outcome) VALUES (1, 'x', 'bogus')")


def test_the_store_keeps_the_scenarios_and_maps_used_last_not_every_one_read(tmp_path, small_dataset, monkeypatch):
    """A server that had shown 1000 scenarios held 1.2 GB of parsed scenarios and maps (a QA pass):
    the store keeps those of the SCENARIOS_KEPT used last; one read again is parsed again, the same."""
    import dataclasses

    import storage.store as store_module

    monkeypatch.setattr(store_module, "SCENARIOS_KEPT", 2)
    hall = read_dataset(small_dataset).scenarios["hall_a"]
    with Store(tmp_path / "kept.db") as store:
        for k in range(4):
            own_map = dataclasses.replace(hall.map, name=f"hall_{k}")
            assert store.save_scenario(dataclasses.replace(hall, id=f"hall_{k}", map=own_map))
        first = store.scenario("hall_0")
        assert store.scenario("hall_0") is first  # kept while among the last used
        for k in (1, 2, 3):
            store.scenario(f"hall_{k}")
        assert len(store._scenarios) == 2 and len(store._maps) == 2
        again = store.scenario("hall_0")
        assert again is not first  # parsed again ...
        assert again.id == "hall_0" and again.map.name == "hall_0" and again.pedestrians == first.pedestrians
        np.testing.assert_array_equal(again.map.image, first.map.image)  # ... to the same content
        assert store.scenario("hall_3") is store.scenario("hall_3")
