"""CLI commands of the research loop: synthesize, eval, train, models and runs."""

from __future__ import annotations

import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from app.cli import int_at_least
from app.wording import count_of, demos_learnt_from, excluded_while_training, stopped_early
from planner.limits import DEFAULT_NODES, MAX_EPOCHS, MAX_NODES, MAX_RUNS, MIN_NODES, MIN_TRAIN_NODES
from training.budget import EARLY_STOP_PATIENCE, MAX_SEED, PRETRAIN_GEN_EPOCHS, RUN_DEFAULTS, whole_run_pretraining

RUN_OPTIONS = ("method", "epochs", "seed", "runs", "nodes", "data", "source", "volunteer", "margin", "pretrain_epochs",
               "no_early_stop")
"""What makes a run: fixed when it is created, so `--resume` refuses them."""


def register(sub) -> None:
    s = sub.add_parser("synthesize", help="write synthetic-volunteer demonstrations for a dataset folder")
    s.add_argument("--data", default=None, help="dataset folder (default: the bundled static_scenarios/)")
    s.add_argument("--seed", type=int_at_least(0, MAX_SEED), default=0, help="the synthetic volunteers' seed")
    s.add_argument("--force", action="store_true", help="replace existing synthetic demo files")
    s.set_defaults(func=cmd_synthesize)

    s = sub.add_parser("eval", help="the paper's comparison of planners on a split")
    s.add_argument("--planners", default=None,
                   help="comma-separated (default: rrt,astar,rrt*, plus every learned planner with a model)")
    s.add_argument("--split", default="test", choices=["train", "test", "all"],
                   help="which scenarios are planned (default test)")
    s.add_argument("--runs", type=int_at_least(1, MAX_RUNS), default=5, help="plans per scenario and planner, A* once (default 5)")
    s.add_argument("--nodes", type=int_at_least(MIN_NODES, MAX_NODES), default=DEFAULT_NODES,
                   help=f"RRT node budget per plan (default {DEFAULT_NODES})")
    s.add_argument("--seed", type=int_at_least(0, MAX_SEED), default=0,
                   help="planning seed (each scenario and run plans with its own, drawn from it)")
    s.add_argument("--data", default=None, help="evaluate a dataset folder instead of the stored scenarios")
    s.add_argument("--model", action="append", default=[], metavar="PLANNER=REF",
                   help="model for a learned planner, e.g. gan-rrt*=gan-rtirl:2 (default: the active one)")
    s.add_argument("--workers", type=int_at_least(1), default=None, help="planning processes (default: all cores)")
    s.add_argument("--out", default=None,
                   help="output folder (default: eval-<id> in NAME-evaluations/ beside the database NAME.db, "
                        "where the Evaluation tab writes too)")
    s.add_argument("--overlays", type=int_at_least(0), default=9,
                   help="scenarios on the overlay sheet (default 9; 0: no sheet)")
    s.set_defaults(func=cmd_eval)
    register_training(sub)


def register_training(sub) -> None:
    s = sub.add_parser("train", help="learn a cost from demonstrations (RTIRL, NN-RTIRL, GAN-RTIRL)")
    # The options that make a run (None here: given or not, a --resume refuses them) ...
    s.add_argument("--method", choices=["rtirl", "nn-rtirl", "gan-rtirl"])
    d = RUN_DEFAULTS
    s.add_argument("--epochs", type=int_at_least(1, MAX_EPOCHS), default=None, help=f"at most this many epochs (default {d['epochs']})")
    s.add_argument("--seed", type=int_at_least(0, MAX_SEED), default=None, help=f"(default {d['seed']})")
    s.add_argument("--runs", type=int_at_least(1, MAX_RUNS), default=None,
                   help=f"plans per training scenario per epoch (R, default {d['runs']})")
    s.add_argument("--nodes", type=int_at_least(MIN_TRAIN_NODES, MAX_NODES), default=None,
                   help=f"RRT* node budget while training (default {d['nodes']})")
    s.add_argument("--data", default=None,
                   help="learn from a dataset folder instead of the stored demos (its excluded.csv is honoured)")
    s.add_argument("--source", default=None, choices=["all", "teleop", "synthetic", "import"],
                   help="which demonstrations (default: all that are not excluded)")
    s.add_argument("--volunteer", default=None, help="only this volunteer's demonstrations")
    s.add_argument("--margin", type=float, default=None,
                   help="loss-augmented planning of the training scenarios: cells away from the demonstrations "
                        "cost up to this share less while training (training/margin.py; default 0, the plain cost)")
    s.add_argument("--pretrain-epochs", type=int_at_least(0, MAX_EPOCHS), default=None,
                   help=f"GAN-RTIRL: epochs in which G learns by NN-RTIRL's signal before D's judgement moves it "
                        f"(default {PRETRAIN_GEN_EPOCHS}; 0: from the flat cost, D from the first epoch)")
    s.add_argument("--no-early-stop", action="store_true", help="train every epoch even when paths stop changing")
    # ... and those a resume may give anew (training.runner.RESUME_CHOICES)
    s.add_argument("--activate", action="store_true", help="make the new model the one the app uses")
    s.add_argument("--workers", type=int_at_least(1), default=None, help="planning processes (default: all cores)")
    s.add_argument("--resume", type=int_at_least(1), default=None, metavar="RUN",
                   help="continue an interrupted run as it was started (only --activate and --workers may be given)")
    s.set_defaults(func=cmd_train)

    s = sub.add_parser("models", help="list stored model versions, or make one the app's model")
    s.add_argument("activate", nargs="?", choices=["activate"], help="mark REF as the model the app uses")
    s.add_argument("ref", nargs="?", help="model id or kind:version (with 'activate')")
    s.set_defaults(func=cmd_models)

    s = sub.add_parser("runs", help="list training runs")
    s.set_defaults(func=cmd_runs)


def cmd_train(args) -> int:
    from tqdm import tqdm

    from app.cli import CliError, open_store
    from storage.formats import DatasetInvalid
    from training import runner
    from training.curves import runs_folder, write_curves_png
    from training.data import NoTrainingData
    from training.trainer import NoPlannedNodes

    with open_store(args, write=True) as store:
        if args.resume is not None:
            run = store.run(args.resume)
            if run is None:  # (first: a run that is not there has no options to keep)
                raise CliError(f"--resume: no training run {args.resume} (see `ganrrt runs`)")
            # None: left out (the parser's defaults are None, so that --seed 0 given counts as given)
            given = [f"--{o.replace('_', '-')}" for o in RUN_OPTIONS
                     if (v := getattr(args, o)) is not None and v is not False]
            if given:
                raise CliError(f"--resume {args.resume} continues the run as it was started, so {', '.join(given)} "
                               "cannot be given with it (only --activate and --workers); start a new run instead")
            if run["status"] == "finished":
                raise CliError(f"--resume: run {args.resume} has finished already "
                               f"(model {store.model_ref(run['model_id'])})")
            run_id = args.resume
        else:
            if not args.method:
                raise CliError("--method is required (rtirl, nn-rtirl or gan-rtirl), or --resume RUN")
            try:
                made = {k: v if (v := getattr(args, k)) is not None else default for k, default in RUN_DEFAULTS.items()}
                run_id = runner.create_run(
                    store, args.method, **made, volunteer=args.volunteer, data_dir=args.data,
                    patience=None if args.no_early_stop else EARLY_STOP_PATIENCE, activate=args.activate, workers=args.workers,
                    pid=os.getpid(), pretrain_epochs=args.pretrain_epochs,
                    **({} if args.margin is None else {"margin": args.margin}))
            except (runner.RunError, NoTrainingData, DatasetInvalid, ValueError) as e:
                raise CliError(str(e)) from None
            print(f"training run {run_id}: {args.method}; if it is interrupted, continue it with "
                  f"`ganrrt train --resume {run_id}`", file=sys.stderr)
            if note := whole_run_pretraining(args.method, made["epochs"], args.pretrain_epochs):
                print(f"note: {note}", file=sys.stderr)

        bars = []

        def started(run, data):  # the run is this process's now, its data read (a second resume is refused first)
            if args.resume is not None and run["epoch"] == 0:  # queued, say by the researcher page
                print(f"training run {run_id} ({run['method']}): {run['epochs']} epochs", file=sys.stderr)
            elif args.resume is not None:
                print(f"resuming run {run_id} ({run['method']}) after epoch {run['epoch']} of {run['epochs']}",
                      file=sys.stderr)
            print(f"learning from {data.source}: {data.summary()}", file=sys.stderr)
            bars.append(tqdm(total=run["epochs"], initial=run["epoch"], desc=run["method"], unit="epoch",
                             file=sys.stderr))

        def shown(v, fmt):
            """A value of the epoch's record; '-' where there is none yet (the first epoch has no plans
            before it to change from, and printed 'changed=nan')."""
            return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)

        def progress(rec, tr):
            post = {"train_h": shown(rec["train_homotopy"], ".2f"), "test_h": shown(rec.get("test_homotopy"), ".2f"),
                    "fd": shown(rec["train_fd"], ".3f"), "changed": shown(rec.get("class_change"), ".2f")}
            if "disc/acc" in rec:
                post["D_acc"] = f"{rec['disc/acc']:.2f}"
            bars[0].set_postfix(post)
            bars[0].update(1)

        try:
            model_id = runner.execute_run(store, run_id, progress=progress, started=started,
                                          **({"activate": True} if args.activate else {}), workers=args.workers)
        except (NoTrainingData, DatasetInvalid) as e:  # its data is gone or emptied: the run stays resumable
            raise CliError(f"run {run_id} cannot start: {e}") from None
        except runner.RunCancelled:
            raise CliError(f"run {run_id} was cancelled; `ganrrt train --resume {run_id}` continues it") from None
        except runner.RunError as e:  # e.g. another process trains this run already
            raise CliError(str(e)) from None
        except NoPlannedNodes as e:  # the run is stored as failed, with this message
            raise CliError(f"run {run_id} failed: {e}") from None
        except KeyboardInterrupt:
            print(f"\ninterrupted: `ganrrt train --resume {run_id}` continues after the last finished epoch",
                  file=sys.stderr)
            return 130
        finally:
            for bar in bars:
                bar.close()
        m = next(x for x in store.models(store.model(model_id)["kind"]) if x["id"] == model_id)
        ended = store.run_progress(run_id)
        try:
            curves = write_curves_png(ended, m["metrics"].get("best_epoch"),
                                      runs_folder(Path(store.path).resolve()) / f"run-{run_id}-curves.png")
        except OSError as e:  # the model is stored: a picture that cannot be written is not an error
            curves = None
            print(f"warning: the curves were not written: {e}", file=sys.stderr)
    _print_model(m, header=True)
    if curves is not None:
        print(f"curves: {curves}")
    if early := stopped_early(ended):
        print(f"run {run_id} {early}")
    if m["metrics"].get("best_epoch") == 1 and m["metrics"].get("epochs", 1) > 1:
        print("warning: the model registered is the one training started from (epoch 1 plans with the weights "
              "before any update, and no later epoch planned more of the demonstrations' classes on the training "
              "scenarios; ties go to the earlier epoch)", file=sys.stderr)
    if note := excluded_while_training(m["metrics"]):
        print(f"warning: {note}", file=sys.stderr)
    if m["kind"] == "gan-rtirl" and not m["metrics"].get("discriminator_learned", True):
        print("warning: the discriminator stayed at chance (accuracy under 55%, loss within 0.02 of ln 2) in every "
              "epoch: the GAN did not learn", file=sys.stderr)
    return 0


def _print_model(m, header=False) -> None:
    if header:
        print(f"{'model':<14} {'id':>4} {'active':<6} {'epochs':>6} {'best':>4} {'train hom':>9} {'test hom':>8} "
              f"{'test F_fd':>9} {'test dissim':>11}  demos")
    mt = m["metrics"]

    def f(key, fmt):
        v = mt.get(key)
        return format(v, fmt) if isinstance(v, (int, float)) else "-"

    print(f"{m['ref']:<14} {m['id']:>4} {'yes' if m.get('active') else '':<6} {f('epochs', 'd'):>6} {f('best_epoch', 'd'):>4} "
          f"{f('train_homotopy', '.1%'):>9} {f('test_homotopy_rate', '.1%'):>8} {f('test_feature_difference', '.3f'):>9} "
          f"{f('test_dissimilarity', '.4f'):>11}  {demos_learnt_from(m)}"
          + ("  (D at chance throughout: the GAN did not learn)" if mt.get("discriminator_learned") is False else "")
          + (f"  ({note})" if (note := excluded_while_training(mt)) else ""))


def cmd_models(args) -> int:
    from app.cli import CliError, open_store
    from storage.store import StoreError

    with open_store(args) as store:
        if args.activate:
            if not args.ref:
                raise CliError("models activate: give a model id or kind:version")
            try:
                m = store.model(args.ref)
            except ValueError as e:
                raise CliError(str(e)) from None
            if m is None:
                raise CliError(f"no stored model {args.ref!r}")
            try:
                store.set_active_model(m["id"])
            except StoreError as e:
                raise CliError(str(e)) from None
            print(f"{m['ref']} is now the {m['kind']} model the app uses")
            return 0
        models = store.models()
    if not models:
        print("no models stored; train one with `ganrrt train --method gan-rtirl`")
        return 0
    for i, m in enumerate(models):
        _print_model(m, header=i == 0)
    from training.budget import FINAL_EVAL_RUNS

    # models registered before test_runs was stored were evaluated by the same runner
    runs = sorted({m["metrics"].get("test_runs", FINAL_EVAL_RUNS) for m in models
                   if "test_homotopy_rate" in m["metrics"]})
    if runs:
        print(f"\ntest columns: the test split planned {' or '.join(map(str, runs))} times per scenario when the "
              "model was registered, against the test demos of the kind it learnt from (demos column)\n"
              "(`ganrrt eval --split test --runs 5` gives the full comparison)")
    return 0


def cmd_runs(args) -> int:
    from app.cli import open_store
    from app.wording import run_status, stopped_early
    from storage.store import pid_alive

    with open_store(args) as store:
        runs = store.runs()
        refs = {m["id"]: m["ref"] for m in store.models()}  # as `ganrrt models` names them
    if not runs:
        print("no training runs yet (`ganrrt train --method gan-rtirl` starts one)")
        return 0
    print(f"{'run':>4} {'method':<10} {'status':<11} {'epoch':>9} {'model':<14} error")
    for r in runs:
        note = r["error"] or stopped_early(r) or ""
        status = run_status(r["status"], pid_alive(r.get("pid")))
        if status != r["status"]:  # killed (SIGTERM, kill -9, a crash, a power cut): nothing set its status
            gone = f"its process {r['pid']} is gone" if r.get("pid") else "no process trains it"
            note = f"{gone}; continue it with `ganrrt train --resume {r['id']}`"
        print(f"{r['id']:>4} {r['method']:<10} {status:<11} {r['epoch']:>4}/{r['epochs']:<4} "
              f"{refs.get(r['model_id'], '-'):<14} {note}".rstrip())
    return 0


def cmd_synthesize(args) -> int:
    from tqdm import tqdm

    from app.cli import CliError
    from storage.formats import DatasetInvalid, demo_json, read_dataset
    from storage.store import BUNDLED_DIR
    from training.volunteer import demonstrations_for

    root = Path(args.data) if args.data else BUNDLED_DIR
    try:
        ds = read_dataset(root, refused="gets no synthetic demonstrations")
    except DatasetInvalid as e:
        raise CliError(f"--data: {e}") from None
    out = root / "demos"
    out.mkdir(exist_ok=True)
    existing = sorted(out.glob("*__sim-*.json"))
    if existing and not args.force:
        raise CliError(f"{out} already has {len(existing)} synthetic demos; pass --force to replace them")
    for p in existing:
        p.unlink()
    n = 0
    for sid in tqdm(sorted(ds.scenarios), desc="synthetic volunteer", unit="scenario", file=sys.stderr):
        for demo in demonstrations_for(ds.scenarios[sid], seed=args.seed):
            (out / f"{demo.id}.json").write_text(demo_json(demo), encoding="utf-8")
            n += 1
    print(f"wrote {n} synthetic demonstrations for {len(ds.scenarios)} scenarios to {out}")
    return 0


def _load_eval_data(args, store):
    """(scenarios, demos by scenario, the ids of the split's scenarios left out for having no
    demonstration) from --data or the store."""
    from app.cli import CliError
    from storage.formats import DatasetInvalid, read_dataset

    if args.data:
        try:
            ds = read_dataset(args.data, refused="is not evaluated on")
        except DatasetInvalid as e:
            raise CliError(str(e)) from None
        if not ds.scenarios:  # (named: "no test scenario has a demonstration" did not say which folder)
            raise CliError(f"--data: the folder {args.data} holds no scenarios to evaluate on (no scenario file in "
                           "its scenarios/)")
        scenarios = [s for _, s in sorted(ds.scenarios.items())]
        demos = {}
        for d in ds.included_demos:  # as the store's: excluded ones are not measured against
            demos.setdefault(d.scenario, []).append(d)
    else:
        scenarios = store.scenarios()
        demos = {}
        for d in store.demos():
            demos.setdefault(d.scenario, []).append(d)
    if args.split != "all":
        scenarios = [s for s in scenarios if s.split == args.split]
    missing = [s.id for s in scenarios if not demos.get(s.id)]
    if missing:
        print(f"note: {len(missing)} scenario(s) without demonstrations are left out: {', '.join(missing[:5])}"
              + (" ..." if len(missing) > 5 else ""), file=sys.stderr)
    scenarios = [s for s in scenarios if demos.get(s.id)]
    if not scenarios:
        raise CliError(f"no {args.split} scenario has a demonstration")
    return scenarios, demos, missing


def cmd_eval(args) -> int:
    from tqdm import tqdm

    from app.cli import CliError, open_store
    from training import eval_report as report
    from training import evaluate as ev
    from training.registry import KIND_FOR_PLANNER, ModelNotFound, resolve_model

    if args.out and Path(args.out).exists() and not Path(args.out).is_dir():
        # before the planning, which can take long, not after it
        raise CliError(f"--out: {args.out} is a file; give a folder for the table and charts")
    with open_store(args, write=True) as store:
        scenarios, demos, missing = _load_eval_data(args, store)
        explicit = {}
        for item in args.model:
            planner, eq, ref = item.partition("=")
            if not eq or planner not in KIND_FOR_PLANNER:
                raise CliError(f"--model {item!r}: expected PLANNER=REF with PLANNER one of {', '.join(KIND_FOR_PLANNER)}")
            explicit[planner] = ref
        if args.planners:
            planners = [p.strip() for p in args.planners.split(",") if p.strip()]
            unknown = [p for p in planners if p not in ev.ALL_PLANNERS]
            if unknown:
                raise CliError(f"--planners: unknown {', '.join(unknown)}; choose from {', '.join(ev.ALL_PLANNERS)}")
        else:
            planners = list(ev.ALL_PLANNERS)
        models, model_refs = {}, {}
        for p in list(planners):
            if p not in KIND_FOR_PLANNER:
                continue
            try:
                model, rec = resolve_model(store, p, explicit.get(p))
            except (ModelNotFound, ValueError) as e:
                if args.planners or p in explicit:
                    raise CliError(str(e)) from None
                print(f"note: {e}; leaving {p} out", file=sys.stderr)
                planners.remove(p)
                continue
            models[p], model_refs[p] = model, rec["ref"]

        total = sum(len(scenarios) * (1 if p == "astar" else args.runs) for p in planners)
        with tqdm(total=total, desc="planning", unit="plan", file=sys.stderr) as bar:
            res = ev.evaluate(scenarios, demos, planners, runs=args.runs, nodes=args.nodes, seed=args.seed,
                              models=models, workers=args.workers, progress=bar.update)
        res.params["models"] = model_refs
        res.params["split"] = args.split
        if missing:
            res.params["left_out"] = missing  # without demonstrations: nothing to measure against
        res.params["data"] = str(args.data) if args.data else "store"
        table = report.format_table(res)
        eval_id, out, names = _store_eval_with_files(store, res, scenarios, demos, args)
    which = (count_of(len(scenarios), "scenario") + " (all splits)" if args.split == "all"
             else count_of(len(scenarios), f"{args.split} scenario"))
    print(f"\n{which}, {res.params['demos']} demonstrations, "
          f"{count_of(args.runs, 'run')}, "
          f"{args.nodes} nodes, {res.params['wall_s']:.1f} s of planning\n")
    print(table)
    print(f"\n{report.spread_note(res)}")
    if warning := report.failure_warning(res):
        print(f"\nwarning: {warning}")
    print(f"\nstored as evaluation {eval_id}; wrote {out}/{', '.join(names)}")
    return 0


STAGING_PREFIX = ".eval-staging-"
STALE_STAGING_S = 3600.0
"""A staging folder lives for the seconds its files take to write; one this old was left by
an evaluation killed before it moved them (its stored evaluation has no files)."""


def _remove_stale_staging(parent: Path) -> None:
    now = time.time()
    for old in parent.glob(STAGING_PREFIX + "*"):
        try:
            if old.is_dir() and now - old.stat().st_mtime > STALE_STAGING_S:
                shutil.rmtree(old, ignore_errors=True)
        except OSError:
            pass  # gone meanwhile, or not ours to read: not this evaluation's business


def _store_eval_with_files(store, res, scenarios, demos, args) -> tuple[int, Path, list[str]]:
    """Store the evaluation and write its files, both or neither: the files are
    written into a staging folder first and moved into place once the evaluation
    is stored, so a full disk or a missing permission leaves no stored evaluation
    without its table and charts (and no files of an evaluation that was not stored).
    Returns (id, folder, the names of the files written there)."""
    from training import eval_report as report

    final = Path(args.out) if args.out else None
    parent = final.parent if final else report.evaluations_folder(args.db)
    parent.mkdir(parents=True, exist_ok=True)
    if final:
        final.mkdir(exist_ok=True)  # before the store: its failure must not leave a stored evaluation
    _remove_stale_staging(parent)
    staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=parent))
    try:
        names = report.write_tables_and_charts(res, staging)
        if args.overlays:
            names.append(report.overlay_sheet(res, scenarios, demos, staging / "overlays.png", limit=args.overlays).name)
        if final:  # where its files are, for the researcher page's ZIP (it looked beside the database only)
            res.params["folder"] = str(final.resolve())
        eval_id = store.save_eval_run(res.params, res.to_json())
        out = final or parent / f"eval-{eval_id}"
        out.mkdir(exist_ok=True)
        for name in names:  # same folder tree, so a rename: it does not fail half-way for want of space
            os.replace(staging / name, out / name)
        if "overlays.png" not in names:  # --overlays 0 into a folder an earlier evaluation wrote
            (out / "overlays.png").unlink(missing_ok=True)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return eval_id, out, names
