"""The researcher CLI: import (all or nothing, --partial), export, scenarios."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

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
    assert "hall_a" in out and "1 scenario(s), 1 demonstration(s)" in out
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
    out = capsys.readouterr().out
    assert "100 scenario(s)" in out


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
