"""CLI commands of the studies: ``study create|close|reopen|withdraw``, ``studies``, ``study-report``.

``app.cli`` finds this module and calls :func:`register`; the handlers import
the heavy modules (planning, statistics, matplotlib) only when they run.
"""

from __future__ import annotations

import sys
from pathlib import Path

from app.cli import int_at_least
from planner.limits import DEFAULT_NODES, MAX_NODES, MAX_SEED, MIN_STUDY_NODES


def register(sub) -> None:
    s = sub.add_parser("study", help="create a study (paths are planned once and frozen)")
    ssub = s.add_subparsers(dest="study_command", required=True, metavar="ACTION")
    c = ssub.add_parser("create", help="plan and freeze a study's paths; prints its join code")
    c.add_argument("--name", required=True)
    c.add_argument("--turing", metavar="IDS",
                   help="comma-separated scenarios of the Turing-like stage (default or empty: 10 of the test split; "
                        "none: no Turing stage)")
    c.add_argument("--likert", metavar="IDS",
                   help="comma-separated scenarios of the Likert stage (default or empty: 5 other test scenarios; "
                        "none: no Likert stage)")
    c.add_argument("--validity", metavar="ID",
                   help="scenario of the stage-2 validity question (default: another test scenario)")
    c.add_argument("--nn-model", metavar="REF", help="NN-RRT* model, id or kind:version (default: the active one)")
    c.add_argument("--gan-model", metavar="REF", help="GAN-RRT* model, id or kind:version (default: the active one)")
    c.add_argument("--demo-source", choices=["synthetic", "teleop"], default="synthetic",
                   help="which stored demonstrations are shown (default: synthetic)")
    c.add_argument("--seed", type=int_at_least(0, MAX_SEED), default=0,
                   help="seed of the scenario draw, the demos shown and the planners")
    c.add_argument("--nodes", type=int_at_least(MIN_STUDY_NODES, MAX_NODES), default=DEFAULT_NODES,
                   help=f"RRT node budget per path (default {DEFAULT_NODES})")
    c.set_defaults(func=cmd_study_create)
    for action, helptext in (("close", "take no new participants (those who started may finish)"),
                             ("reopen", "take new participants again")):
        c = ssub.add_parser(action, help=helptext)
        c.add_argument("study", metavar="STUDY", help="join code or id")
        c.set_defaults(func=cmd_study_close, close=action == "close")

    c = ssub.add_parser("withdraw", help="delete one participant's answers (they withdrew)")
    c.add_argument("study", metavar="STUDY", help="join code or id")
    c.add_argument("who", metavar="WHO", help="the participant's id (p-...) or completion code")
    c.set_defaults(func=cmd_study_withdraw)

    s = sub.add_parser("studies", help="list studies with participants started and finished")
    s.set_defaults(func=cmd_studies)

    s = sub.add_parser("study-report", help="a study's results: tables, charts (PNG) and a CSV of every answer")
    s.add_argument("study", metavar="STUDY", help="join code or id")
    s.add_argument("--out", default=None,
                   help="output folder (default: study-<code> in NAME-studies/ beside the database NAME.db)")
    s.set_defaults(func=cmd_study_report)


def _study(store, ref: str) -> dict:
    """The stored study ``ref`` (join code or id) names, or a CliError saying there is none."""
    from app.cli import CliError

    rec = store.study(ref)
    if rec is None:
        raise CliError(f"no study {ref!r} (see `ganrrt studies`)")
    return rec


def cmd_study_create(args) -> int:
    from app.cli import CliError, open_store
    from app.studies import CREATE_OPTIONS, StudyError, create_study, creation_notes, in_words_of, scenario_list

    with open_store(args, write=True) as store:
        def progress(done, total, label):
            print(f"\rplanning {done}/{total}: {label}".ljust(70), end="", file=sys.stderr, flush=True)

        try:
            study = create_study(
                store, name=args.name, turing_scenarios=scenario_list(args.turing),
                likert_scenarios=scenario_list(args.likert),
                validity_scenario=args.validity, models={"nn-rrt*": args.nn_model, "gan-rrt*": args.gan_model},
                demo_source=args.demo_source, seed=args.seed, nodes=args.nodes, progress=progress)
        except StudyError as e:
            raise CliError(in_words_of(str(e), CREATE_OPTIONS)) from None
        finally:
            print(file=sys.stderr)
        notes = creation_notes(store, study)
    cfg = study.config
    print(f"study {study.id} {study.name!r}: join code {study.code}")
    print(f"  turing: {', '.join(cfg['turing_scenarios']) or '-'}")
    print(f"  likert: {', '.join(cfg['likert_scenarios']) or '-'}")
    print(f"  validity: {cfg['validity_scenario']}; demonstrations: {cfg['demo_source']}")
    models = ", ".join(f"{p} = {m['ref']}" for p, m in cfg["models"].items() if m) or "none"
    print(f"  models: {models}")
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    print(study.code)
    return 0


def cmd_study_close(args) -> int:
    from app.cli import open_store
    from app.wording import when

    with open_store(args, write=True) as store:
        rec = _study(store, args.study)
        was = rec["closed_at"]
        rec = store.set_study_closed(rec["id"], args.close)
        started = next(st for st in store.studies() if st["id"] == rec["id"])
    unfinished = started["participants_started"] - started["participants_finished"]
    if args.close:
        since = when(rec['closed_at'])
        print(f"study {rec['id']} {rec['code']} {rec['name']!r}: {'already closed since' if was else 'closed'} "
              f"{since}: no new participants; {unfinished} who started and have not finished may still finish")
    else:
        print(f"study {rec['id']} {rec['code']} {rec['name']!r}: open to new participants"
              + ("" if was is not None else " (it was not closed)"))
    return 0


def cmd_study_withdraw(args) -> int:
    from app.cli import CliError, open_store
    from storage.store import StoreError

    with open_store(args, write=True) as store:
        rec = _study(store, args.study)
        try:
            participant, n = store.withdraw_participant(rec["id"], args.who)
        except StoreError as e:
            raise CliError(str(e)) from None
    print(f"study {rec['id']} {rec['code']} {rec['name']!r}: participant {participant} withdrawn, "
          f"{n} answer(s) deleted; the report leaves them out")
    return 0


def cmd_studies(args) -> int:
    from app.cli import open_store

    with open_store(args) as store:
        rows = store.studies()
    print(f"{'id':>4} {'code':<8} {'name':<30} {'turing':>6} {'likert':>6} {'started':>7} {'finished':>8}  status")
    for r in rows:
        cfg = r["config"]
        print(f"{r['id']:>4} {r['code']:<8} {r['name'][:30]:<30} {len(cfg['turing_scenarios']):>6}"
              f" {len(cfg['likert_scenarios']):>6} {r['participants_started']:>7} {r['participants_finished']:>8}"
              f"  {'closed' if r['closed_at'] is not None else 'open'}")
    print(f"{len(rows)} study(ies)")
    return 0


def cmd_study_report(args) -> int:
    from app.cli import CliError, open_store
    from app.studies import StudyError
    from app.study_report import study_report
    from storage.store import folder_beside

    with open_store(args) as store:
        rec = _study(store, args.study)
        # beside the database by default, as ganrrt eval's and ganrrt train's files: under whatever
        # folder the command ran from, two reports of one study could lie anywhere
        out = (Path(args.out) if args.out
               else folder_beside(Path(args.db).resolve(), "studies") / f"study-{rec['code']}")
        try:
            rep = study_report(store, args.study, out_dir=out)
        except StudyError as e:
            raise CliError(str(e)) from None
    print(rep.text)
    for f in rep.files:
        print(f"wrote {f}")
    return 0
