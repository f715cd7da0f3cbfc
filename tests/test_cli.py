"""The researcher CLI: import (all or nothing, --partial), export, scenarios."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from support import demo_obj, write_demo

from app.cli import main
from storage.store import Store


def run(db, *args):
    return main(["--db", str(db), "--bare", *args])


def test_import_then_list_then_export(tmp_path, small_dataset, capsys):
    db = tmp_path / "g.db"
    assert run(db, "import", str(small_dataset)) == 0
    assert "1 scenario(s), 1 demo(s) added" in capsys.readouterr().out
    assert run(db, "scenarios") == 0
    out = capsys.readouterr().out
    assert "hall_a" in out and "1 scenario(s), 1 demonstration(s) in use" in out and "excluded (" not in out
    with Store(db) as s:  # an excluded demo is counted as excluded, not silently dropped from the count
        s.exclude_demo(s.demos()[0].db_id, by="test")
    assert run(db, "scenarios") == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[-1] == "excluded" and lines[1].split()[-3:] == ["0", "0", "1"]
    assert lines[-1] == "1 scenario(s), 0 demonstration(s) in use, 1 excluded (stored, left out of training and evaluation)"
    # an export leaves it out, and says so (a round trip lost it without a word)
    assert run(db, "export", str(tmp_path / "plain")) == 0
    assert capsys.readouterr().out.strip() == (
        f"wrote 1 scenario(s) and 0 demonstration(s) to {tmp_path / 'plain'}; 1 excluded demonstration(s) left "
        "out (--include-excluded writes them, with excluded.csv)")
    assert run(db, "export", str(tmp_path / "all"), "--include-excluded") == 0
    assert capsys.readouterr().out.strip() == (f"wrote 1 scenario(s) and 1 demonstration(s) to {tmp_path / 'all'} "
                                               "(1 of them excluded, listed in excluded.csv)")
    with Store(db) as s:
        s.include_demo(s.demos(include_excluded=True)[0].db_id)
    assert run(db, "export", str(tmp_path / "out")) == 0
    exported = json.loads((tmp_path / "out" / "scenarios" / "hall_a.json").read_text())
    assert exported["map"] == "../maps/hall.yaml" and exported["goal"] == {"x": 5.4, "y": 2.0}
    assert (tmp_path / "out" / "demos" / "hall_a__v1.json").is_file()
    # refusing to write into a non-empty folder
    assert run(db, "export", str(tmp_path / "out")) == 2
    assert "not empty" in capsys.readouterr().err


def test_import_all_or_nothing_names_each_bad_file(tmp_path, small_dataset, capsys):
    db = tmp_path / "g.db"
    bad = dict(demo_obj("v2"))
    bad["poses"] = bad["poses"][:5]
    write_demo(small_dataset / "demos" / "short.json", bad)
    assert run(db, "import", str(small_dataset)) == 2
    err = capsys.readouterr().err
    assert "short.json: field 'poses[4]': last pose is" in err and "nothing was imported" in err
    with Store(db) as s:
        assert s.counts()["scenarios"] == 0 and s.counts()["demos"] == 0
    assert run(db, "import", "--partial", str(small_dataset)) == 1
    out = capsys.readouterr().out
    assert "rejected:" in out and "short.json" in out
    with Store(db) as s:
        assert s.scenario_ids() == ["hall_a"] and len(s.demos()) == 1


def test_new_database_gets_the_bundled_scenarios(tmp_path, capsys):
    db = tmp_path / "fresh.db"
    assert main(["--db", str(db), "scenarios"]) == 0
    out, err = capsys.readouterr()
    assert "100 scenario(s)" in out
    assert "bundled data: 35 map(s), 100 scenario(s), 206 demo(s) added; model(s)" in out + err
    assert "not read" not in out + err  # the bundle's models/ is read, by the bundle's own loader


def test_output_piped_into_a_reader_that_has_gone_ends_quietly(tmp_path, small_dataset):
    """`ganrrt scenarios | head -1`: once the reader has closed the pipe, no traceback, 141 as for SIGPIPE."""
    root = Path(__file__).resolve().parent.parent
    db = tmp_path / "g.db"
    assert run(db, "import", str(small_dataset)) == 0
    r, w = os.pipe()
    os.close(r)  # the reader is gone before the first line is written, whatever the pipe's buffer holds
    try:
        proc = subprocess.run([sys.executable, "-c", "from app.cli import main; raise SystemExit(main())",
                               "--db", str(db), "--bare", "scenarios"],
                              cwd=root, stdout=w, stderr=subprocess.PIPE, timeout=60)
    finally:
        os.close(w)
    err = proc.stderr.decode()
    assert proc.returncode == 141, err
    assert err == ""


BAD_OPTIONS = [
    (["render", "hall_a", "--out", "x.png", "--scale", "0"], "argument --scale: must be at least 1, got 0"),
    (["plan", "hall_a", "--planner", "rrt", "--out", "x.json", "--seed", "-1"], "argument --seed: must be at least 0"),
    (["plan", "hall_a", "--planner", "rrt", "--out", "x.json", "--nodes", "1"], "argument --nodes: must be at least 2"),
    (["train", "--method", "rtirl", "--runs", "0"], "argument --runs: must be at least 1, got 0"),
    (["train", "--method", "rtirl", "--workers", "-2"], "argument --workers: must be at least 1, got -2"),
    (["train", "--method", "rtirl", "--epochs", "many"], "argument --epochs: expected an integer, got 'many'"),
    (["eval", "--runs", "0"], "argument --runs: must be at least 1"),
    (["eval", "--overlays", "-1"], "argument --overlays: must be at least 0"),
    (["researcher", "attempts", "--limit", "0"], "argument --limit: must be at least 1"),
    (["study", "create", "--name", "x", "--nodes", "99"], "argument --nodes: must be at least 100, got 99"),
    # a node budget is memory allocated up front: these ended in numpy's MemoryError, and a study's
    # seed past SQLite's 64 bits in an OverflowError after every path was planned
    (["study", "create", "--name", "x", "--nodes", "99999999999"], "argument --nodes: must be at most 1000000"),
    (["study", "create", "--name", "x", "--seed", "9" * 23], "argument --seed: must be at most 4294967295"),
    (["eval", "--nodes", "99999999999"], "argument --nodes: must be at most 1000000"),
    (["eval", "--seed", "9" * 23], "argument --seed: must be at most 4294967295"),
    (["train", "--method", "rtirl", "--nodes", "1000001"], "argument --nodes: must be at most 1000000"),
    (["plan", "hall_a", "--planner", "rrt", "--out", "x.json", "--nodes", "1000001"],
     "argument --nodes: must be at most 1000000"),
    (["plan", "hall_a", "--planner", "rrt", "--out", "x.json", "--seed", str(2**32)],
     "argument --seed: must be at most 4294967295"),
    # a training's bounds are the researcher page's (planner/limits.py): these started, with an ETA of
    # 15 000 years, or planned with a budget the page refuses
    (["train", "--method", "nn-rtirl", "--epochs", "99999999999"], "argument --epochs: must be at most 500, got 99999999999"),
    (["train", "--method", "nn-rtirl", "--nodes", "2"], "argument --nodes: must be at least 200, got 2"),
    (["train", "--method", "gan-rtirl", "--pretrain-epochs", "501"], "argument --pretrain-epochs: must be at most 500"),
    # plans per scenario: the pages took 1-20 and 1-50, the command lines any number
    (["train", "--method", "rtirl", "--runs", "51"], "argument --runs: must be at most 50, got 51"),
    (["eval", "--runs", "1000"], "argument --runs: must be at most 50, got 1000"),
]


@pytest.mark.parametrize("argv,words", BAD_OPTIONS, ids=[" ".join(a[:1] + a[-2:]) for a, _ in BAD_OPTIONS])
def test_an_out_of_range_option_is_refused_by_name_before_anything_runs(tmp_path, capsys, argv, words):
    db = tmp_path / "g.db"
    with pytest.raises(SystemExit) as exc:
        run(db, *argv)
    assert exc.value.code == 2
    assert words in capsys.readouterr().err
    assert not db.exists()  # refused before the database was even opened


def test_bad_files_and_folders_get_a_message_naming_them_not_a_traceback(tmp_path, small_dataset, capsys):
    db = tmp_path / "g.db"
    assert run(db, "import", str(small_dataset)) == 0
    capsys.readouterr()
    not_db = tmp_path / "notes.txt"
    not_db.write_text("hello")
    assert main(["--db", str(not_db), "scenarios"]) == 2
    assert f"--db: {not_db}: cannot be opened as a ganrrt database" in capsys.readouterr().err
    assert not_db.read_text() == "hello"
    assert main(["--db", str(tmp_path), "scenarios"]) == 2  # a folder: SQLite said "unable to open database file"
    assert f"--db: {tmp_path} is a folder, not a database file" in capsys.readouterr().err

    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    assert run(db, "render", "hall_a", "--out", str(a_file / "x.png")) == 1
    assert capsys.readouterr().err == f"ganrrt render: {a_file} is a file, not a folder\n"
    assert run(db, "export", str(a_file)) == 1
    assert f"{a_file} is a file, not a folder" in capsys.readouterr().err
    (tmp_path / "dir.json").mkdir()
    assert run(db, "plan", "hall_a", "--planner", "rrt", "--out", str(tmp_path / "dir.json")) == 1
    assert "dir.json: Is a directory" in capsys.readouterr().err
    assert run(db, "render", "hall_a", "--out", str(tmp_path / "x.jpg")) == 2
    assert "--out: " in capsys.readouterr().err and not (tmp_path / "x.jpg").exists()

    assert run(db, "eval", "--planners", "rrt", "--split", "train", "--out", str(a_file)) == 2
    assert f"--out: {a_file} is a file" in capsys.readouterr().err
    with Store(db) as s:
        assert s.eval_runs() == []  # refused before planning, nothing stored

    # an invalid scenario file given to render / plan: the format's message, no traceback
    bad = tmp_path / "bad.json"
    bad.write_text((small_dataset / "scenarios" / "hall_a.json").read_text().replace('"split": "train"',
                                                                                     '"split": "later"'))
    assert run(db, "render", str(bad), "--out", str(tmp_path / "b.png")) == 2
    assert "bad.json: field 'split'" in capsys.readouterr().err
    assert run(db, "plan", str(bad), "--planner", "rrt", "--out", str(tmp_path / "b.json")) == 2
    assert "bad.json: field 'split'" in capsys.readouterr().err


def test_model_and_id_references_that_name_nothing(tmp_path, small_dataset, capsys):
    db = tmp_path / "g.db"
    assert run(db, "import", str(small_dataset)) == 0
    capsys.readouterr()
    assert run(db, "models", "activate", "abc") == 2
    assert "model reference 'abc': expected an id or 'kind:version'" in capsys.readouterr().err
    huge = str(10 ** 20)
    assert run(db, "models", "activate", huge) == 2
    assert f"no stored model '{huge}'" in capsys.readouterr().err
    assert run(db, "train", "--resume", huge) == 2
    assert f"--resume: no training run {huge}" in capsys.readouterr().err
    assert run(db, "study-report", huge) == 2
    assert f"no study '{huge}'" in capsys.readouterr().err
    with Store(db) as s:  # a finished run names its model as `ganrrt models` does, not by its row id
        s.save_model("nn-rtirl", {}, b"w", [], [], {})
        mid, _ = s.save_model("rtirl", {}, b"w", [], [], {})
        rid = s.create_run("rtirl", {}, 3)
        s.update_run(rid, status="finished", epoch=3, model_id=mid)
    assert run(db, "train", "--resume", str(rid)) == 2
    assert f"--resume: run {rid} has finished already (model rtirl:1)" in capsys.readouterr().err


def test_export_scenario_list_trims_spaces_and_repeats(tmp_path, small_dataset, capsys):
    db = tmp_path / "g.db"
    assert run(db, "import", str(small_dataset)) == 0
    capsys.readouterr()
    out = tmp_path / "out"
    assert run(db, "export", str(out), "--scenarios", " hall_a, hall_a,") == 0
    assert "wrote 1 scenario(s) and 1 demonstration(s)" in capsys.readouterr().out
    assert sorted(p.name for p in (out / "demos").iterdir()) == ["hall_a__v1.json"]
    assert run(tmp_path / "again.db", "import", str(out)) == 0  # what export writes imports again


def test_synthesize_on_a_folder_that_is_not_a_dataset(tmp_path, capsys):
    assert run(tmp_path / "g.db", "synthesize", "--data", str(tmp_path / "nowhere")) == 2
    err = capsys.readouterr().err
    assert "--data: 1 invalid file(s):" in err and "nowhere: not a folder" in err
    assert "imported" not in err  # reading a folder imports nothing; nothing to say about it


def test_db_may_follow_the_command_and_wins_over_one_before_it(tmp_path, small_dataset, capsys):
    db = tmp_path / "g.db"
    assert main(["import", str(small_dataset), "--db", str(db), "--bare"]) == 0
    capsys.readouterr()
    elsewhere = tmp_path / "elsewhere.db"
    assert main(["--db", str(elsewhere), "scenarios", "--db", str(db)]) == 0
    assert "1 scenario(s), 1 demonstration(s)" in capsys.readouterr().out
    assert not elsewhere.exists()
    assert main(["researcher", "attempts", "--db", str(db)]) == 0  # a nested command takes it too
    assert "no sign-in attempts recorded" in capsys.readouterr().out


def test_a_database_whose_creation_was_interrupted_gets_the_bundled_data_next_time(tmp_path, small_dataset,
                                                                                    monkeypatch, capsys):
    """The bundle went only into a file that did not exist: a first command killed
    while creating it, an empty file, or a second command opening the file the
    first had just made left the database empty for good."""
    import storage.store

    monkeypatch.setattr(storage.store, "BUNDLED_DIR", small_dataset)
    schema_only = tmp_path / "killed.db"
    Store(schema_only).close()  # the tables, then the kill before any data
    empty = tmp_path / "empty.db"
    empty.write_bytes(b"")
    for db in (schema_only, empty):
        assert main(["--db", str(db), "scenarios"]) == 0
        captured = capsys.readouterr()
        assert "with the bundled data" in captured.err and "1 scenario(s), 1 demonstration(s)" in captured.out
    # a database made --bare and given data of its own is never filled with the bundle
    own = tmp_path / "own.db"
    with Store(own) as s:
        s.save_model("rtirl", {}, b"mine", [], [], {})
    assert main(["--db", str(own), "scenarios"]) == 0
    assert "0 scenario(s)" in capsys.readouterr().out
    # nor is one made --bare and still empty, by a later command without --bare or by the server
    bare = tmp_path / "bare.db"
    assert main(["--db", str(bare), "--bare", "scenarios"]) == 0
    capsys.readouterr()
    assert main(["--db", str(bare), "scenarios"]) == 0
    captured = capsys.readouterr()
    assert "0 scenario(s)" in captured.out and "bundled" not in captured.err
    from app.server import GanrrtServer

    assert main(["--db", str(bare), "--bare", "scenarios"]) == 0  # again --bare: nothing to say
    assert capsys.readouterr().err == ""
    # --bare on a database that already holds the bundle cannot make it bare: it says so
    assert main(["--db", str(empty), "--bare", "scenarios"]) == 0
    captured = capsys.readouterr()
    assert "1 scenario(s)" in captured.out
    assert f"--bare: {empty} already holds the bundled data" in captured.err and "new file" in captured.err
    srv = GanrrtServer(empty, port=0, verbose=False, roles=[], load_bundled=False)  # serve --bare
    try:
        assert srv.load_message.startswith("--bare: this database already holds the bundled data")
    finally:
        srv.close()
    srv = GanrrtServer(bare, port=0, verbose=False, roles=[])
    try:
        assert srv.load_message == "bundled data not loaded: this database was made with --bare"
        assert srv.store.counts()["scenarios"] == 0
    finally:
        srv.close()
    # nor does the server fill one that holds data of its own and never had the bundle
    srv = GanrrtServer(own, port=0, verbose=False, roles=[])
    try:
        assert "this database holds data of its own" in srv.load_message
        assert srv.store.counts()["scenarios"] == 0
    finally:
        srv.close()


def test_a_database_that_cannot_be_written_is_named_in_one_line(tmp_path, small_dataset, capsys, monkeypatch):
    """Read-only (or a full disk): a one-line message, not a traceback; eval and
    study create refuse before their planning, not after it."""
    import sqlite3

    import training.evaluate

    db = tmp_path / "g.db"
    assert run(db, "import", str(small_dataset)) == 0
    capsys.readouterr()

    def readonly(*_a, **_k):
        raise sqlite3.OperationalError("attempt to write a readonly database")

    monkeypatch.setattr(Store, "set_active_model", readonly)
    with Store(db) as s:
        s.save_model("rtirl", {}, b"w", [], [], {})
    assert run(db, "models", "activate", "rtirl:1") == 1
    assert capsys.readouterr().err == (f"ganrrt models: --db {db}: attempt to write a readonly database "
                                       "(the file or its folder is read-only; the write was not made)\n")

    monkeypatch.setattr(Store, "_write", readonly)
    monkeypatch.setattr(training.evaluate, "evaluate", lambda *a, **k: pytest.fail("planned before refusing"))
    assert run(db, "eval", "--planners", "rrt", "--split", "train") == 2
    assert f"--db: {db}: cannot be written (attempt to write a readonly database" in capsys.readouterr().err


def test_runs_says_when_a_runs_process_is_gone(tmp_path, capsys):
    db = tmp_path / "g.db"
    assert run(db, "runs") == 0  # none yet: said, not a header alone
    assert capsys.readouterr().out == "no training runs yet (`ganrrt train --method gan-rtirl` starts one)\n"
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    with Store(db) as s:
        rid = s.create_run("rtirl", {}, 3, pid=gone.pid)
        s.update_run(rid, status="running", epoch=1)
        mine = s.create_run("rtirl", {}, 3, pid=os.getpid())
        s.update_run(mine, status="running")
        done = s.create_run("rtirl", {}, 3, pid=gone.pid)
        s.save_model("rtirl", {}, b"w1", [], [], {})  # rtirl:1, id 1
        mid, _ = s.save_model("rtirl", {}, b"w2", [], [], {})  # rtirl:2
        s.update_run(done, status="finished", epoch=3, model_id=mid)
    assert run(db, "runs") == 0
    rows = capsys.readouterr().out.splitlines()
    assert f"its process {gone.pid} is gone; continue it with `ganrrt train --resume {rid}`" in rows[rid]
    # the word the researcher page says too (app.wording.run_status): it read 'running' here
    assert rows[rid].split()[2] == "interrupted"
    assert "gone" not in rows[mine] and rows[mine].split()[2] == "running"  # a live owner: still running
    assert rows[done].split()[3:] == ["3/3", "rtirl:2"]  # the model as `ganrrt models` names it, not its id


def test_training_on_scenarios_without_a_split_says_why_nothing_is_learnt(tmp_path, small_dataset, capsys):
    """A scenario file without "split" (optional) is never trained on: the error said only that no
    training scenario had a demonstration, of a folder whose one scenario had one."""
    scn = small_dataset / "scenarios" / "hall_a.json"
    obj = json.loads(scn.read_text())
    obj.pop("split")
    scn.write_text(json.dumps(obj))
    assert run(tmp_path / "g.db", "train", "--method", "rtirl", "--epochs", "1", "--data", str(small_dataset)) == 2
    err = capsys.readouterr().err
    assert "no training scenario has a demonstration to learn from; 1 scenario(s) with demonstrations have " \
           'no split (hall_a): only scenarios with "split": "train" are trained on' in err, err


def test_a_training_whose_plans_all_fail_says_why_and_is_stored_as_failed(tmp_path, small_dataset, capsys,
                                                                          monkeypatch):
    import training.trainer

    # the smallest training budget reaches this small hall's goal: every plan is made with 2 nodes
    # instead (one planning process: in this one)
    real = training.trainer.plan
    monkeypatch.setattr(training.trainer, "plan", lambda *a, **k: real(*a, **{**k, "nodes": 2}))
    db = tmp_path / "g.db"
    rc = run(db, "train", "--method", "nn-rtirl", "--epochs", "2", "--runs", "1", "--nodes", "200",
             "--workers", "1", "--data", str(small_dataset))
    assert rc == 2
    err = capsys.readouterr().err
    assert "ganrrt train: run 1 failed: every plan of epoch 1 failed to reach its goal with 200 RRT* nodes" in err
    assert "give more --nodes" in err and "Traceback" not in err
    with Store(db) as s:
        assert s.run(1)["status"] == "failed" and "give more --nodes" in s.run(1)["error"]


def as_unprivileged(cmd: list[str]) -> list[str]:
    """``cmd`` run so that file permissions hold (root ignores them): root drops
    its capabilities to override them with util-linux's setpriv."""
    if os.geteuid() != 0:
        return cmd
    if not shutil.which("setpriv"):
        pytest.skip("running as root without setpriv: read-only files cannot be made")
    caps = "-dac_override,-dac_read_search"
    return ["setpriv", f"--inh-caps={caps}", f"--bounding-set={caps}", *cmd]


def test_a_read_only_database_is_read_and_refused_for_writes_before_any_planning(tmp_path, small_dataset):
    db = tmp_path / "ro.db"
    assert run(db, "import", str(small_dataset)) == 0
    db.chmod(0o444)
    ganrrt = [sys.executable, "-m", "app.cli", "--db", str(db), "--bare"]
    cwd = Path(__file__).resolve().parents[1]
    listed = subprocess.run(as_unprivileged([*ganrrt, "scenarios"]), capture_output=True, text=True, cwd=cwd)
    assert listed.returncode == 0 and "1 scenario(s)" in listed.stdout
    ev = subprocess.run(as_unprivileged([*ganrrt, "eval", "--planners", "rrt", "--split", "train", "--runs", "1"]),
                        capture_output=True, text=True, cwd=cwd)
    assert ev.returncode == 2
    assert f"--db: {db}: cannot be written (attempt to write a readonly database" in ev.stderr
    assert "planning" not in ev.stderr and "Traceback" not in ev.stderr


def test_a_database_made_writable_again_names_the_read_only_files_sqlite_left_beside_it(tmp_path, small_dataset):
    """A reader of a read-only database leaves its -shm (and -wal) read-only; made writable again,
    the database went on refusing writes with "the file or its folder is read-only", neither true."""
    db = tmp_path / "ro.db"
    assert run(db, "import", str(small_dataset)) == 0
    with Store(db) as s:
        s.save_model("rtirl", {}, b"w", [], [], {})
    db.chmod(0o444)
    ganrrt = [sys.executable, "-m", "app.cli", "--db", str(db), "--bare"]
    cwd = Path(__file__).resolve().parents[1]
    listed = subprocess.run(as_unprivileged([*ganrrt, "scenarios"]), capture_output=True, text=True, cwd=cwd)
    assert listed.returncode == 0, listed.stderr
    left = sorted(p.name for p in tmp_path.glob("ro.db-*"))
    assert "ro.db-shm" in left, left
    db.chmod(0o644)
    act = subprocess.run(as_unprivileged([*ganrrt, "models", "activate", "rtirl:1"]), capture_output=True,
                         text=True, cwd=cwd)
    assert act.returncode == 1
    assert "ro.db-shm" in act.stderr and "read-only: SQLite's own files" in act.stderr, act.stderr
    assert "the file or its folder is read-only" not in act.stderr
    for p in tmp_path.glob("ro.db-*"):
        p.chmod(0o644)
    assert subprocess.run(as_unprivileged([*ganrrt, "models", "activate", "rtirl:1"]), capture_output=True,
                          text=True, cwd=cwd).returncode == 0


def test_serve_refuses_a_database_it_cannot_write_and_names_the_file(tmp_path, small_dataset):
    """The app writes on every page (drives, drafts, answers); started on a database that takes
    no writes, a volunteer drove for minutes and lost the drive at Submit."""
    db = tmp_path / "ro.db"
    assert run(db, "import", str(small_dataset)) == 0
    db.chmod(0o444)
    serve = [sys.executable, "-m", "app.cli", "--db", str(db), "--bare", "serve", "--port", "0"]
    cwd = Path(__file__).resolve().parents[1]
    refused = subprocess.run(as_unprivileged(serve), capture_output=True, text=True, cwd=cwd, timeout=120)
    assert refused.returncode == 2, refused.stdout + refused.stderr
    assert f"ganrrt serve: --db: {db}: cannot be written" in refused.stderr
    assert "the file is read-only" in refused.stderr and "does not start" in refused.stderr
    assert "ganrrt: open" not in refused.stdout and "Traceback" not in refused.stderr
    # writable again, but the -shm a reader left behind still refuses writes: named too
    db.chmod(0o644)
    assert any(p.name == "ro.db-shm" for p in tmp_path.iterdir()), sorted(p.name for p in tmp_path.iterdir())
    stuck = subprocess.run(as_unprivileged(serve), capture_output=True, text=True, cwd=cwd, timeout=120)
    assert stuck.returncode == 2 and "ro.db-shm beside it is read-only" in stuck.stderr, stuck.stderr


@pytest.mark.parametrize("argv,words", [
    # the others' default: `plan` had 1, so its path at the defaults was not Compare's (a QA pass)
    (["plan"], "the RRT family's random seed, as in Compare, eval and train (0 to 4,294,967,295; default 0)"),
    (["plan"], "tree-node budget of the RRT family (2 to 1,000,000; default 5000)"),
    (["eval"], "plans per scenario and planner, A* once (default 5; 1 to 50)"),
    (["train"], "RRT* node budget while training (default 5000; 200 to 1,000,000)"),
    (["study", "create"], "(0 to 4,294,967,295; default 0)"),
    (["render"], "draw the scenario alone, without its demonstrations"),
])
def test_help_says_each_options_bounds_and_default(capsys, argv, words):
    """The pages' number fields said their bounds; `--help` said neither bounds nor most defaults
    (a QA pass)."""
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    assert words in " ".join(capsys.readouterr().out.split())


def test_render_draws_the_demonstrations_of_one_source_and_says_which_it_drew(tmp_path, small_dataset, capsys):
    """A volunteer's drive and a synthetic or imported one are drawn in one colour: the command says how many of
    each it drew, and --source draws one kind alone (a QA pass could not tell them apart)."""
    import cv2
    import numpy as np

    from planner.scenario import Demonstration
    from storage.formats import DEMO_SOURCES

    db = tmp_path / "g.db"
    assert run(db, "import", str(small_dataset)) == 0  # its demo: source "import"
    with Store(db) as s:
        o = demo_obj("v-drove")
        s.save_demo(Demonstration(scenario="hall_a", volunteer="v-drove", source="teleop",
                                  poses=np.array(o["poses"]) + [0, 0, 0.3, 0]))  # 0.3 m above the other
        assert {d.source for d in s.demos(scenario="hall_a")} == {"import", "teleop"}
    capsys.readouterr()
    both, teleop = tmp_path / "both.png", tmp_path / "teleop.png"
    assert run(db, "render", "hall_a", "--out", str(both)) == 0
    assert capsys.readouterr().out.strip().endswith("2 demonstration(s): 1 import, 1 teleop)")
    assert run(db, "render", "hall_a", "--out", str(teleop), "--source", "teleop") == 0
    assert capsys.readouterr().out.strip().endswith("1 demonstration(s): 1 teleop)")
    a, b = cv2.imread(str(both)), cv2.imread(str(teleop))
    assert a.shape == b.shape and (a != b).any()  # the imported line is gone
    assert run(db, "render", "hall_a", "--out", str(teleop), "--source", "teleop", "--no-demos") == 2
    assert "--source chooses which demonstrations to draw; --no-demos draws none" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        run(db, "render", "hall_a", "--out", str(teleop), "--source", "human")
    assert "invalid choice: 'human'" in capsys.readouterr().err
    # the parser's choices are the format's sources (written out there: storage.formats loads OpenCV)
    from app.cli import build_parser

    render = build_parser()._subparsers._group_actions[0].choices["render"]
    assert next(a for a in render._actions if a.dest == "source").choices == DEMO_SOURCES


def test_a_command_that_upgrades_an_older_database_says_so(tmp_path, capsys):
    """An older ganrrt's file was upgraded without a word (which an older ganrrt then refuses to open)."""
    import sqlite3

    from storage.schema import MIGRATIONS, _split_sql

    db = tmp_path / "old.db"
    with sqlite3.connect(db) as conn:
        for script in MIGRATIONS[:-1]:
            for stmt in _split_sql(script):
                conn.execute(stmt)
        conn.execute(f"PRAGMA user_version = {len(MIGRATIONS) - 1}")
    assert main(["--db", str(db), "--bare", "models"]) == 0
    assert (f"ganrrt: upgraded {db} from schema version {len(MIGRATIONS) - 1} to {len(MIGRATIONS)} (an older "
            "ganrrt cannot open it any more)") in capsys.readouterr().err
    assert main(["--db", str(db), "--bare", "models"]) == 0
    assert "upgraded" not in capsys.readouterr().err  # once


@pytest.mark.parametrize("argv,words", [
    (["serve", "--port", "70000"], "argument --port: must be 0 to 65535 (0 picks a free one), not 70000"),
    (["render", "hall_a", "--out", "x.png", "--scale", "100000"], "argument --scale: must be at most 40"),
])
def test_out_of_range_serve_and_render_options_are_refused_by_name(capsys, argv, words):
    """--port 70000 ended in a thread's traceback and a server that never exited; --scale 100000 in
    OpenCV's traceback for 2.5 PB (a QA pass)."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2 and words in capsys.readouterr().err


def test_serve_on_an_address_this_machine_does_not_have_says_so(tmp_path, capsys):
    """It waited without a word (viser takes a failed bind for a port in use and tries the next)."""
    assert main(["--db", str(tmp_path / "s.db"), "serve", "--host", "999.1.1.1", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "ganrrt serve: --host 999.1.1.1: cannot listen there (" in err
    assert not (tmp_path / "s.db").exists()  # refused before anything was made


def test_a_command_whose_database_is_upgraded_under_it_says_so_in_one_line(tmp_path, capsys, monkeypatch):
    """A newer ganrrt upgraded the file while `train` ran: two chained tracebacks (a QA pass)."""
    from storage.store import Store, StoreUpgradedError

    db = tmp_path / "u.db"
    assert main(["--db", str(db), "models"]) == 0  # (with the bundled models)

    def upgraded(*_a, **_k):
        raise StoreUpgradedError(f"{db} was upgraded to schema version 99 by a newer ganrrt while this one ...")

    monkeypatch.setattr(Store, "save_eval_run", upgraded)
    capsys.readouterr()
    assert main(["--db", str(db), "eval", "--planners", "astar", "--runs", "1", "--workers", "1",
                 "--out", str(tmp_path / "e")]) == 1
    err = capsys.readouterr().err
    assert "ganrrt eval: --db: " in err and "upgraded to schema version 99" in err
    assert "Traceback" not in err
