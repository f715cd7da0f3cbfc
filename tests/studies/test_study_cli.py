"""``ganrrt study create|close|reopen``, ``ganrrt studies`` and ``ganrrt study-report``."""

from __future__ import annotations

import re

import pytest
from study_fixtures import TEST_NODES, copy_db, run_participant

from app.cli import main
from app.studies import load_study
from storage.store import ParticipantWithdrawnError, Store, StudyClosedError


def test_create_list_report(study_template, tmp_path, capsys):
    db = copy_db(study_template[0], tmp_path / "cli.db")
    with Store(db) as s:
        test_ids = s.scenario_ids("test")
    turing, likert = ",".join(test_ids[:2]), ",".join(test_ids[2:4])
    assert main(["--db", str(db), "study", "create", "--name", "Pilot", "--turing", turing, "--likert", likert,
                 "--nodes", str(TEST_NODES), "--seed", "2"]) == 0
    cap = capsys.readouterr()
    out = cap.out
    code = out.strip().splitlines()[-1]
    assert f"join code {code}" in out and "models: " in out
    # the default shows the synthetic volunteer's paths as "driven by a person": said to the researcher
    assert "note: the demonstrations shown are the synthetic volunteer's" in cap.err
    with Store(db) as s:
        study = load_study(s, code)
        assert study.turing_scenarios == test_ids[:2] and study.likert_scenarios == test_ids[2:4]
        assert study.seed == 2 and study.config["nodes"] == TEST_NODES
        run_participant(s, study, "p1", complete=True)
        run_participant(s, study, "p2", until="q3")

    assert main(["--db", str(db), "studies"]) == 0
    lines = capsys.readouterr().out.splitlines()
    row = [ln for ln in lines if code in ln][0].split()
    assert row[-5:] == ["2", "2", "2", "1", "open"]  # turing, likert, started, finished, status
    assert lines[-1] == "2 study(ies)"

    # Closed to new participants: p2, who started, may finish; p3 may not start. Reopened: p3 may.
    assert main(["--db", str(db), "study", "close", code]) == 0
    out = capsys.readouterr().out
    assert f"{code} 'Pilot': closed " in out and "1 who started and have not finished may still finish" in out
    assert main(["--db", str(db), "study", "close", code]) == 0
    assert "already closed since" in capsys.readouterr().out
    assert main(["--db", str(db), "studies"]) == 0
    assert [ln for ln in capsys.readouterr().out.splitlines() if code in ln][0].split()[-1] == "closed"
    with Store(db) as s:
        run_participant(s, study, "p2", complete=True)
        with pytest.raises(StudyClosedError):
            run_participant(s, study, "p3", until="q1")
        assert s.study_participant(study.id, "p3") is None
    # without --out: beside the database (it was out/ under whatever folder the command ran from)
    assert main(["--db", str(db), "study-report", code]) == 0
    out = capsys.readouterr().out
    assert re.search(r"Closed to new participants since 20\d\d-\d\d-\d\d \d\d:\d\d UTC\.", out), out
    beside = db.resolve().with_name(f"{db.stem}-studies") / f"study-{code}"
    assert f"wrote {beside / 'answers.csv'}" in out and (beside / "likert_by_scenario.png").is_file()
    assert main(["--db", str(db), "study", "reopen", code.lower()]) == 0
    assert "open to new participants" in capsys.readouterr().out
    with Store(db) as s:
        run_participant(s, study, "p3", until="q1")
    assert main(["--db", str(db), "study", "close", "NOPE22"]) == 2
    assert "no study 'NOPE22'" in capsys.readouterr().err

    out_dir = tmp_path / "rep"
    assert main(["--db", str(db), "study-report", code.lower(), "--out", str(out_dir)]) == 0
    out = capsys.readouterr().out
    assert "Likert (stage 4)" in out and "F_ac" in out and f"wrote {out_dir / 'answers.csv'}" in out
    assert (out_dir / "likert_by_scenario.png").is_file() and (out_dir / "turing_picks.png").is_file()


def test_cli_errors_name_the_problem(study_template, tmp_path, capsys):
    db = copy_db(study_template[0], tmp_path / "cli.db")
    with Store(db) as s:
        before = s.counts()
    assert main(["--db", str(db), "study", "create", "--name", "x", "--turing", "nowhere",
                 "--nodes", str(TEST_NODES)]) == 2
    # named by the option given, not create_study's argument ("turing_scenarios: ..."; a QA pass)
    assert "ganrrt study: --turing: unknown scenario 'nowhere'" in capsys.readouterr().err
    assert main(["--db", str(db), "study", "create", "--name", "x", "--gan-model", "gan-rtirl:9",
                 "--nodes", str(TEST_NODES)]) == 2
    assert "--gan-model: no stored model 'gan-rtirl:9'" in capsys.readouterr().err
    assert main(["--db", str(db), "study-report", "NOPE22"]) == 2
    assert "no study 'NOPE22'" in capsys.readouterr().err
    with Store(db) as s:
        assert s.counts() == before


def test_a_participant_who_withdraws_leaves_nothing_in_the_study(study_template, tmp_path, capsys):
    """``ganrrt study withdraw``: by the participant's id or completion code, one transaction
    deletes their answers and their start; the others' stay, and the report leaves them out."""
    path, code = study_template
    db = copy_db(path, tmp_path / "cli.db")
    with Store(db) as s:
        study = load_study(s, code)
        finished = run_participant(s, study, "p-0000000000a1", complete=True)
        run_participant(s, study, "p-0000000000a2", until="q3")
        s.note_showing(study.id, "p-0000000000a2", "stage1", "q3", 1.0)  # a step on their screen, not answered
        run_participant(s, study, "p-0000000000a3", complete=True)
        kept = s.answers(study.id, "p-0000000000a3")
        completion = s.study_participant(study.id, "p-0000000000a1")["completion_code"]
    assert finished is not None and completion
    # by the completion code the end screen showed, typed as people type codes
    assert main(["--db", str(db), "study", "withdraw", code, f"{completion[:4].lower()}-{completion[4:]}"]) == 0
    out = capsys.readouterr().out
    assert "participant p-0000000000a1 withdrawn" in out and "answer(s) deleted" in out
    # by the id shown on the study's first screen, before finishing
    assert main(["--db", str(db), "study", "withdraw", code, "p-0000000000a2"]) == 0
    with Store(db) as s:
        for gone in ("p-0000000000a1", "p-0000000000a2"):
            assert s.answers(study.id, gone) == [] and s.study_participant(study.id, gone) is None
        assert s._read("SELECT * FROM study_showings") == []  # when they saw a step goes too
        assert s.answers(study.id, "p-0000000000a3") == kept
        assert [p["participant"] for p in s.study_participants(study.id)] == ["p-0000000000a3"]
    # a page of theirs still open gives the study nothing more, not even a fresh start
    with Store(db) as s:
        with pytest.raises(ParticipantWithdrawnError, match="p-0000000000a2.* withdrew"):
            run_participant(s, study, "p-0000000000a2", complete=True)
        assert s.answers(study.id, "p-0000000000a2") == [] and s.withdrawal(study.id, "p-0000000000a2")
        assert s.withdrawal(study.id, "p-0000000000a3") is None
    # twice, or nobody by that name: said, nothing deleted
    assert main(["--db", str(db), "study", "withdraw", code, "p-0000000000a2"]) == 2
    assert f"'p-0000000000a2' withdrew from study {code} already" in capsys.readouterr().err
    # by the completion code again (a participant who asks twice): it said "no participant", as
    # for a typo; the code itself is not kept, its SHA-256 is
    assert main(["--db", str(db), "study", "withdraw", code, completion.lower()]) == 2
    assert f"participant {completion.lower()!r} withdrew from study {code} already" in capsys.readouterr().err
    with Store(db) as s:
        assert s.withdrawal(study.id, completion) is not None
        assert completion not in str([tuple(r) for r in s._read("SELECT * FROM study_withdrawals")])
    assert main(["--db", str(db), "study", "withdraw", code, "p-00000000fff0"]) == 2
    assert f"study {code} has no participant with the id or completion code 'p-00000000fff0'" \
        in capsys.readouterr().err
    with Store(db) as s:
        assert s.answers(study.id, "p-0000000000a3") == kept
    assert main(["--db", str(db), "study-report", code, "--out", str(tmp_path / "rep")]) == 0
    counts = {ln.split()[0]: ln.split()[-1] for ln in capsys.readouterr().out.splitlines()
              if ln.split()[:1] in (["started"], ["finished"], ["withdrew"])}
    assert counts == {"started": "1", "finished": "1", "withdrew": "2"}, counts
