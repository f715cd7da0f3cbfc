"""The researcher page's "Compare" tab: every planner on one scenario.

"Show and plan" draws the scenario with its demonstrations and plans it with
RRT, A*, RRT*, RTIRL, NN-RRT* and GAN-RRT* on the worker pool (the learned
planners with the models the app uses; one without a model is skipped with
a note). Each planner's path is a layer that can be switched off; a chosen
model's learned cost can be laid over the map as a heat map; the robot can
be animated along any of the paths; and a table compares every path with the
scenario's demonstrations (the paper's metrics and the social extras).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import viser

from app.markdown_guard import text as markdown_text
from app.palette import COLOUR_NAMES, PLANNER_COLOURS
from app.researcher_scene import (
    PLANNER_LABELS,
    Animation,
    ScenarioView,
    heat_legend,
    heat_map,
    timed_path,
)
from app.wording import number_hint
from planner.limits import DEFAULT_NODES, MAX_NODES, MAX_SEED, MIN_NODES
from planner.planners import LEARNED_PLANNERS, PLANNERS
from training.curves import METHOD_LABELS

PLANNER_ORDER = PLANNERS
LINE_STYLES = {"demo": (0.09, 0.020), "rrt": (0.05, 0.022), "astar": (0.05, 0.022), "rrt*": (0.05, 0.022),
               "rtirl": (0.05, 0.022), "nn-rrt*": (0.09, 0.024), "gan-rrt*": (0.05, 0.026)}
"""(width m, height m) of each path on the map: the demonstrations wide and lowest, GAN-RRT* on top
of a wider NN-RRT*, so that where the two plan the same path (the ablation: they often do)
the green shows round the pink instead of lying under it; all under the people (0.03 m)."""


@dataclass
class Planned:
    planner: str
    ok: bool
    path: np.ndarray | None
    note: str
    time_s: float = 0.0
    model_ref: str | None = None


def plan_all(store, scn, seed: int, nodes: int) -> dict[str, Planned]:
    """Plan ``scn`` with every planner (learned ones with the app's models)."""
    from planner.planners import plan
    from training.registry import ModelNotFound, resolve_model

    out: dict[str, Planned] = {}
    for name in PLANNER_ORDER:
        model = ref = None
        if name in LEARNED_PLANNERS:
            try:
                model, rec = resolve_model(store, name)
                ref = rec["ref"]
            except (ModelNotFound, ValueError) as e:
                out[name] = Planned(name, False, None, f"skipped: {e}")
                continue
        res = plan(scn, name, cost_model=model, seed=int(seed), nodes=int(nodes))
        if res.ok:
            out[name] = Planned(name, True, np.asarray(res.path, dtype=np.float64), "", res.time_s, ref)
        else:
            out[name] = Planned(name, False, None, f"no path: {res.error or res.status}", res.time_s, ref)
    return out


def plan_ms(seconds: float) -> str:
    """A plan's time in ms, with a decimal under 10 ms: RRT's 0.4 ms read "0" (a QA pass)."""
    ms = 1000 * seconds
    return f"{ms:.1f}" if ms < 10 else f"{ms:.0f}"


def metrics_table(scn, planned: dict[str, Planned], demos) -> str:
    """Every planned path against the scenario's demonstrations, as markdown."""
    from planner.metrics import dissimilarity, feature_abs_difference, feature_counts, same_homotopy, social_metrics
    from planner.planners import features_for

    fg = features_for(scn)
    demo_xy = [d.xy for d in demos]
    demo_counts = [feature_counts(xy, fg) for xy in demo_xy]
    # Two tables of a few columns each: the ten columns in one were wider than the panel, the
    # people's and the time's cut off at its edge with no scrollbar to be seen (a QA pass).
    paper = ["| path | same class as demos | dissim. | F_fd | mean sep. (m) |", "|---|---|---|---|---|"]
    people = ["| path | length (m) | closest person (m) | intimate | personal | time (ms) |", "|---|---|---|---|---|---|"]

    def social(xy):
        sm = social_metrics(xy, scn)
        dmin = f"{sm.min_pedestrian_distance:.2f}" if math.isfinite(sm.min_pedestrian_distance) else "-"
        return sm, dmin

    for name in PLANNER_ORDER:
        p = planned.get(name)
        label = PLANNER_LABELS[name] + (f" ({p.model_ref})" if p is not None and p.model_ref else "")
        if p is None or not p.ok:
            paper.append(f"| {label} | {p.note if p else '-'} | | | |")
            people.append(f"| {label} | | | | | |")
            continue
        sm, dmin = social(p.path)
        if demo_xy:
            same = sum(bool(same_homotopy(p.path, xy, scn)) for xy in demo_xy)
            dis = [dissimilarity(p.path, xy) for xy in demo_xy]
            fplan = feature_counts(p.path, fg)
            fd = feature_abs_difference(fplan, demo_counts) / 5
            paper.append(f"| {label} | {same} of {len(demo_xy)} | {np.mean([d.dissimilarity for d in dis]):.4f} "
                         f"| {fd:.3f} | {np.mean([d.mean_separation for d in dis]):.3f} |")
        else:
            paper.append(f"| {label} | no demos | - | - | - |")
        people.append(f"| {label} | {sm.length:.2f} | {dmin} | {sm.intimate_share:.0%} | {sm.personal_share:.0%} "
                      f"| {plan_ms(p.time_s)} |")
    for d in demos:
        sm, dmin = social(d.xy)
        people.append(f"| demo #{d.db_id} ({markdown_text(d.volunteer)}) | {sm.length:.2f} | {dmin} | {sm.intimate_share:.0%} "
                      f"| {sm.personal_share:.0%} | |")
    return ("\n".join(paper) + "\n\nSame class, dissimilarity, F_fd and mean separation are against the "
            "demonstrations (means over them).\n\n" + "\n".join(people)
            + "\n\nIntimate (< 0.45 m) and personal (0.45-1.2 m) are shares of the path's length.")


def heat_for(store, scn, model_id: int):
    from planner.planners import cost_grid_for
    from training.registry import cost_model_from_record

    rec = store.model(int(model_id))
    grid = cost_grid_for(scn, cost_model_from_record(rec))
    return rec, heat_map(grid.values, heat_cells(scn))


def heat_cells(scn) -> np.ndarray:
    """The cells the heat map colours: free cells that connect to the start's (8-connected, on
    the map's own obstacles). The unknown grey round a building, and rooms no door leads to, are
    free to map_server but no path goes there: coloured, they spread the colour scale over costs
    no planner meets (and covered what the map shows of them)."""
    import cv2

    free = (~scn.map.occupied).astype(np.uint8)
    cell = scn.map.nearest_cell(scn.start.xy)
    if cell is None or not free[cell[1], cell[0]]:
        return free.astype(bool)
    _, labels = cv2.connectedComponents(free, connectivity=8)
    return labels == labels[cell[1], cell[0]]


KEEP_KEY = "compare"
"""Under this name the session keeps the tab's choices for a reload (ResumeTokens.keep)."""


class CompareTab:
    def __init__(self, app, s):
        self.app, self.s = app, s
        gui = s.client.gui
        self.scenario = gui.add_dropdown("Scenario", ("-",))
        self.seed = gui.add_number("Seed", 0, min=0, max=MAX_SEED, step=1, hint=number_hint(0, MAX_SEED, whole=True))
        self.nodes = gui.add_number("RRT nodes", DEFAULT_NODES, min=MIN_NODES, max=MAX_NODES, step=100,
                                    hint=number_hint(MIN_NODES, MAX_NODES, whole=True))
        self.plan_btn = gui.add_button("Show and plan", icon=viser.Icon.ROUTE)
        self.status_md = gui.add_markdown("Pick a scenario, then **Show and plan**.")
        with gui.add_folder("Paths shown"):
            self.toggles = {key: gui.add_checkbox(f"{PLANNER_LABELS[key]} ({COLOUR_NAMES[key]})", True)
                            for key in ("demo",) + PLANNER_ORDER}
        with gui.add_folder("Learned cost"):
            self.heat = gui.add_dropdown("Heat map", ("off",))
            self.heat_md = gui.add_markdown("")
            self.heat_bar = gui.add_image(np.full((44, 360, 3), 255, np.uint8), label="Cost colours", format="png",
                                          visible=False)
        with gui.add_folder("Robot"):
            self.follow = gui.add_dropdown("Follow", ("-",))
            self.animate_btn = gui.add_button("Animate the robot", icon=viser.Icon.ROBOT)
        with gui.add_folder("Metrics"):
            self.metrics_md = gui.add_markdown("")
        self.view: ScenarioView | None = None
        self.planned: dict[str, Planned] = {}
        self.demos = []
        self.request = 0
        self.heat_ids: dict[str, int] = {}
        self.follow_paths: dict[str, object] = {}
        self.shown_heat = None
        """The heat map drawn now (for checks against a screenshot)."""

        app.bind(self.plan_btn, self.show_and_plan)
        app.bind(self.scenario, self.picked, "Scenario")  # a researcher's pick; the editor's select() does not draw
        for key, box in self.toggles.items():
            app.bind(box, lambda k=key: self._toggle(k), f"show {key}")
        app.bind(self.heat, self.show_heat)
        app.bind(self.animate_btn, self.animate)
        self.refresh("scenarios")
        self.refresh("models")
        self._restore()

    # ------------------------------------------------------------ kept over a reload

    def _keep(self) -> None:
        """The session keeps what was chosen (not the plans: planning again takes seconds)."""
        self.app.tokens.keep(self.s.token, KEEP_KEY, {
            "scenario": self.scenario.value, "seed": int(self.seed.value), "nodes": int(self.nodes.value),
            "shown": {k: bool(b.value) for k, b in self.toggles.items()}, "heat": self.heat.value})

    def _restore(self) -> None:
        kept = self.app.tokens.kept(self.s.token, KEEP_KEY)
        if kept is None or kept["scenario"] not in self.scenario.options:
            return
        self.scenario.value = kept["scenario"]
        self.seed.value, self.nodes.value = kept["seed"], kept["nodes"]
        for k, shown in kept["shown"].items():
            if k in self.toggles:
                self.toggles[k].value = shown
        if kept["heat"] in self.heat.options:
            self.heat.value = kept["heat"]
        self.status_md.content = (f"Your choices are back (scenario **{kept['scenario']}**, seed {kept['seed']}); "
                                  "**Show and plan** plans it again.")

    def refresh(self, what: str) -> None:
        store = self.app.store
        if what == "scenarios":
            ids = store.scenario_ids()
            keep = self.scenario.value
            self.scenario.options = tuple(ids) or ("-",)
            if keep in ids:
                self.scenario.value = keep
        elif what == "models":
            labels = {"off": -1}
            for m in store.models():
                labels[f"{METHOD_LABELS.get(m['kind'], m['kind'])} {m['ref']}" + (" (the app's)" if m["active"] else "")] \
                    = m["id"]
            keep = self.heat_ids.get(self.heat.value)
            self.heat_ids = labels
            self.heat.options = tuple(labels)
            back = next((k for k, v in labels.items() if v == keep), "off")
            if self.heat.value != back:
                self.heat.value = back

    def select(self, scenario_id: str) -> None:
        """Choose a scenario (the editor's "Compare planners on it")."""
        self.refresh("scenarios")
        if scenario_id in self.scenario.options:
            self.scenario.value = scenario_id

    # ------------------------------------------------------------ planning

    def picked(self) -> None:
        """The Scenario dropdown changed: show the pick. A Show and plan clicked right behind the
        pick can run first (viser runs callbacks on a pool) and already shows it, planning or
        planned: showing it again would drop that plan, so it is left alone."""
        if self.view is not None and self.view.scenario.id == self.scenario.value \
                and (self.planned or self.plan_btn.disabled):
            return
        self.show()

    def show(self):
        """Draw the chosen scenario with its demonstrations and no plans yet; returns it
        (None, with a message, when there is none). A plan still running for the
        scenario shown before is not drawn when it arrives."""
        store = self.app.store
        scn = store.scenario(self.scenario.value)
        if scn is None:
            self.status_md.content = "**Choose a scenario.**"
            return None
        self._keep()
        self.app.take_scene(self.s, "compare", f"scenario **{scn.id}** with its demonstrations and plans")
        self.app.animate(self.s, None)
        if self.view is None or self.view.scenario.id != scn.id:
            self.release_scene()
            self.view = ScenarioView(self.s.client, "compare", scn)
            self.app.fit(self.s, scn.map.bounds)
        self.demos = store.demos(scenario=scn.id)
        width, z = LINE_STYLES["demo"]
        self.view.set_layer("demo", [d.xy for d in self.demos], PLANNER_COLOURS["demo"], thickness=width, z=z,
                            visible=self.toggles["demo"].value)
        for key in PLANNER_ORDER:
            self.view.remove_layer(key)
        self.planned = {}
        self.metrics_md.content = ""
        self._update_follow()
        self.request += 1
        self.status_md.content = f"**{scn.id}**: {len(self.demos)} demonstration(s). **Show and plan** plans it."
        if self.heat_ids.get(self.heat.value, -1) != -1:
            self.show_heat()
        return scn

    def show_and_plan(self) -> None:
        store = self.app.store
        scn = self.show()
        if scn is None:
            return
        req = self.request
        seed, nodes = int(self.seed.value), int(self.nodes.value)
        self.status_md.content = (f"**{scn.id}**: {len(self.demos)} demonstration(s). Planning with "
                                  f"{', '.join(PLANNER_LABELS[p] for p in PLANNER_ORDER)}...")
        self.plan_btn.disabled = True

        def work():
            planned = plan_all(store, scn, seed, nodes)
            return planned, metrics_table(scn, planned, self.demos)

        def done(res):
            self.plan_btn.disabled = False
            if req != self.request or self.view is None:
                return
            self.planned, table = res
            for key, p in self.planned.items():
                if p.ok:
                    width, z = LINE_STYLES[key]
                    self.view.set_layer(key, [p.path], PLANNER_COLOURS[key], thickness=width, z=z,
                                        visible=self.toggles[key].value)
            notes = [f"{PLANNER_LABELS[k]}: {p.note}" for k, p in self.planned.items() if not p.ok]
            self.status_md.content = (f"**{scn.id}**: {len(self.demos)} demonstration(s), "
                                      f"{sum(p.ok for p in self.planned.values())} planned path(s) "
                                      f"(seed {seed}, {nodes} nodes)." + ("\n\n" + "\n\n".join(notes) if notes else ""))
            self.metrics_md.content = table
            self._update_follow()
            if self.heat_ids.get(self.heat.value, -1) != -1:
                self.show_heat()

        def failed(e):
            self.plan_btn.disabled = False
            self.status_md.content = f"**Planning failed:** {e}"

        # on the daemon pool: a plan (minutes at a large budget) stores nothing, and a stopping server
        # waited for it past its 15 s limit on the page's worker pool (a QA pass)
        self.app.background(self.s, work, done, failed, long=True)

    def _toggle(self, key: str) -> None:
        if self.view is not None:
            self.view.show_layer(key, bool(self.toggles[key].value))
        self._keep()

    # ------------------------------------------------------------ heat map

    def show_heat(self) -> None:
        self._keep()
        if self.view is None:
            self.heat_md.content = "Show a scenario first."
            return
        mid = self.heat_ids.get(self.heat.value, -1)
        if mid == -1:
            self.view.set_heat(None)
            self.shown_heat = None
            self.heat_md.content = ""
            self.heat_bar.visible = False
            return
        scn = self.view.scenario
        view = self.view
        self.heat_md.content = "Computing the learned cost..."
        self.heat_bar.visible = False  # the last scale is not this one's

        def done(res):
            rec, heat = res
            if self.view is not view:
                return
            view.set_heat(heat)
            self.heat_md.content = (f"Cost of **{rec['ref']}** where the robot can go from the start: dark purple is cheap "
                                    f"({heat.low:.4g}), yellow is costly ({heat.high:.4g} and above).")
            self.heat_bar.image = heat_legend(heat)
            self.heat_bar.visible = True
            self.shown_heat = heat

        self.app.background(self.s, lambda: heat_for(self.app.store, scn, mid), done,
                            lambda e: setattr(self.heat_md, "content", f"**No heat map:** {e}"), long=True)

    # ------------------------------------------------------------ robot

    def _update_follow(self) -> None:
        paths = {f"{PLANNER_LABELS[k]} path": p.path for k, p in self.planned.items() if p.ok}
        for d in self.demos:
            paths[f"demo #{d.db_id} ({d.volunteer})"] = d
        self.follow_paths = paths
        keep = self.follow.value
        self.follow.options = tuple(paths) or ("-",)
        if keep in paths:
            self.follow.value = keep
        self.animate_btn.disabled = not paths

    def animate(self) -> None:
        item = self.follow_paths.get(self.follow.value)
        if item is None or self.view is None:
            return
        if isinstance(item, np.ndarray):
            poses = timed_path(item)
        else:
            poses = np.asarray(item.poses, dtype=np.float64).copy()
            poses[:, 0] -= poses[0, 0]
        marker = self.view.robot_marker(tuple(poses[0, 1:4]))
        self.app.animate(self.s, Animation(marker, poses, self.app.clock(), label=self.follow.value))

    def release_scene(self) -> None:
        if self.view is not None:
            self.view.remove()
            self.view = None
