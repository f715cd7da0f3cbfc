"""``ganrrt plan``: one planner on one scenario, as a picture or planned-path JSON."""

from __future__ import annotations

import sys
from pathlib import Path

from app.cli import int_at_least
from planner.limits import DEFAULT_NODES, MAX_NODES, MAX_SEED, MIN_NODES


def register(sub) -> None:
    s = sub.add_parser("plan", help="plan a scenario with one planner; write a PNG or planned-path JSON")
    s.add_argument("scenario", help="stored scenario id or a scenario .json file")
    s.add_argument("--planner", required=True, help="rrt | astar | rrt* | rtirl | nn-rrt* | gan-rrt*")
    s.add_argument("--model", default=None, help="stored model (id or kind:version); default: the active one")
    s.add_argument("--seed", type=int_at_least(0, MAX_SEED), default=0,
                   help="the RRT family's random seed, as in Compare, eval and train")
    s.add_argument("--nodes", type=int_at_least(MIN_NODES, MAX_NODES), default=DEFAULT_NODES,
                   help="tree-node budget of the RRT family")
    s.add_argument("--out", required=True, help="FILE.png (drawn on the scenario) or FILE.json")
    s.add_argument("--tree", action="store_true", help="draw the search tree in the PNG")
    s.add_argument("--demos", action="store_true", help="draw the scenario's stored demonstrations in the PNG")
    s.set_defaults(func=cmd_plan)


def cmd_plan(args) -> int:
    from app.cli import CliError, open_store, resolve_scenario
    from planner.planners import LEARNED_PLANNERS, PLANNERS, plan, planned_path_json

    name = args.planner.lower()
    if name not in PLANNERS:
        raise CliError(f"--planner: unknown planner {args.planner!r}; choose one of {', '.join(PLANNERS)}")
    out = Path(args.out)
    if out.suffix.lower() not in (".png", ".json"):
        raise CliError(f"--out: {args.out!r} must end in .png or .json")
    with open_store(args) as store:
        scn = resolve_scenario(store, args.scenario)
        model, model_ref = None, None
        if name in LEARNED_PLANNERS:
            from training.registry import ModelNotFound, resolve_model

            try:
                model, rec = resolve_model(store, name, args.model)
            except (ModelNotFound, ValueError) as e:
                raise CliError(str(e)) from None
            model_ref = rec["ref"]
        elif args.model:
            raise CliError(f"--model: planner {name!r} does not use a learned model")
        demos = store.demos(scenario=scn.id) if args.demos else []
    try:
        result = plan(scn, name, cost_model=model, seed=args.seed, nodes=args.nodes)
    except ValueError as e:
        raise CliError(str(e)) from None
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".json":
        out.write_text(planned_path_json(result, scn, name, model_ref, args.seed, args.nodes), encoding="utf-8")
    else:
        from app.palette import bgr
        from app.render import render_scenario, save_png

        label = name + (f" ({model_ref})" if model_ref else "")
        # the picture says what the command prints: the path's length and cost, or that there is none
        paths = [(f"{label}: {result.length:.2f} m, cost {result.cost:.3f}", result.path, bgr(name))] if result.ok else []
        missing = [] if result.ok else [(label, bgr(name))]
        tree = (result.tree_xy, result.tree_parent) if args.tree and len(result.tree_xy) else None
        save_png(render_scenario(scn, demos=demos, paths=paths, tree=tree, missing=missing), out)
    if result.warning:
        print(f"{scn.id}: {name}: {result.warning}", file=sys.stderr)
    if result.ok:
        # A* has no node budget (its JSON's "nodes" is null): what it counts is the cells it expanded
        searched = f"{result.nodes} cells expanded" if name == "astar" else f"{result.nodes} nodes"
        print(f"{scn.id}: {name} found a path of {result.length:.2f} m, cost {result.cost:.3f}, "
              f"{searched}, {1000 * result.time_s:.1f} ms -> {out}")
        return 0
    print(f"{scn.id}: {name} found no path ({result.error}) -> {out}")
    return 1
