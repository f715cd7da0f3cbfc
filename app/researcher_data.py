"""The researcher page's "Data" tab: demonstrations at a glance, the picked
one on the map (the page opens with it), replay, exclude and include, and
downloads (the dataset as a zip in the interchange format, a study's answers
as CSV)."""

from __future__ import annotations

import io
import tempfile
import time
import zipfile
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import viser

from app.markdown_guard import text as markdown_text
from app.palette import DANGER_COLOUR, PLANNER_COLOURS
from app.researcher_scene import Animation, ScenarioView
from app.wording import count_of, tally, when
from storage.store import StoreError

OTHER_DEMOS = (150, 185, 225)
DETOUR_FLAG = 2.0
"""A demo at least this many times as long as the shortest way is flagged for a look (the bundled
synthetic volunteers' go up to 1.8 times; a drive in circles is stored like any other)."""


def demo_label(d: dict, markdown: bool = False) -> str:
    """``#3 v07 (teleop)``: as plain text (a dropdown's option), or for markdown (the
    volunteer field escaped, the rest is the app's own)."""
    who = markdown_text(d["volunteer"]) if markdown else d["volunteer"]
    return f"#{d['id']} {who} ({d['source']})" + (", excluded" if d["excluded_at"] else "")


def overview(info: list[dict], scenarios: list[dict]) -> tuple[str, str]:
    """(summary with the per-volunteer table, per-scenario table) as markdown."""
    kept = [d for d in info if d["excluded_at"] is None]
    by_source = Counter(d["source"] for d in kept)
    excluded = len(info) - len(kept)
    lines = [f"**{len(kept)} demonstrations** in use on {len({d['scenario'] for d in kept})} of {len(scenarios)} "
             f"scenarios ({tally(by_source) or 'none'}); "
             f"{excluded} excluded."]
    per_vol: dict[str, dict] = defaultdict(lambda: {"n": 0, "scn": set(), "src": Counter(), "ex": 0, "last": 0.0})
    for d in info:
        v = per_vol[d["volunteer"]]
        if d["excluded_at"] is None:
            v["n"] += 1
            v["scn"].add(d["scenario"])
            v["src"][d["source"]] += 1
        else:
            v["ex"] += 1
        v["last"] = max(v["last"], d["created_at"] or 0.0)
    if per_vol:
        lines += ["", "| volunteer | demos | scenarios | sources | excluded | last |", "|---|---|---|---|---|---|"]
        for name, v in sorted(per_vol.items(), key=lambda kv: (-kv[1]["n"], kv[0])):
            src = tally(v["src"])
            lines.append(f"| {markdown_text(name)} | {v['n']} | {len(v['scn'])} | {src} | {v['ex']} | {when(v['last'])[:10]} |")
    ex_by_scn = Counter(d["scenario"] for d in info if d["excluded_at"] is not None)
    rows = ["| scenario | split | people | demos | teleop | excluded |", "|---|---|---|---|---|---|"]
    for r in scenarios:
        rows.append(f"| {r['id']} | {r['split'] or '-'} | {r['pedestrians']} | {r['demos']} | {r['teleop_demos']} "
                    f"| {ex_by_scn.get(r['id'], 0)} |")
    return "\n".join(lines), "\n".join(rows)


def dataset_zip(store, include_excluded: bool = False) -> tuple[bytes, int, int]:
    """The whole store as a dataset folder (maps/, scenarios/, demos/), zipped."""
    with tempfile.TemporaryDirectory(prefix="ganrrt-export-") as tmp:
        root = Path(tmp) / "ganrrt-dataset"
        n_s, n_d = store.export_folder(root, include_excluded=include_excluded)
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for f in sorted(root.rglob("*")):
                if f.is_file():
                    zf.write(f, f.relative_to(root.parent).as_posix())
    return buf.getvalue(), n_s, n_d


def study_csv(store, study_id: int) -> tuple[str, bytes]:
    from app.study_report import study_report

    rep = study_report(store, study_id)
    return f"study-{rep.study.code}-answers.csv", rep.csv_text().encode("utf-8")


class DataTab:
    def __init__(self, app, s):
        self.app, self.s = app, s
        self.shortest: dict[str, float | None] = {}
        self.shown: tuple[str, int | None] | None = None
        """(scenario, demonstration id or None) the map draws, for its line above the tabs."""
        gui = s.client.gui
        self.summary_md = gui.add_markdown("")
        with gui.add_folder("Per scenario", expand_by_default=False):
            self.scenarios_md = gui.add_markdown("")
        with gui.add_folder("Replay, exclude, include"):
            self.scenario = gui.add_dropdown("Scenario", ("-",))
            self.demo = gui.add_dropdown("Demo", ("-",))
            self.demo_md = gui.add_markdown("")
            self.replay_btn = gui.add_button("Replay on the map", icon=viser.Icon.PLAYER_PLAY)
            self.reason = gui.add_text("Reason", "", hint="Why this demo is left out (kept with your name)")
            self.exclude_btn = gui.add_button("Exclude this demo", icon=viser.Icon.TRASH, color=DANGER_COLOUR)
            self.include_btn = gui.add_button("Include it again", icon=viser.Icon.ARROW_BACK_UP, visible=False)
        with gui.add_folder("Download"):
            self.with_excluded = gui.add_checkbox("With excluded demos", False)
            self.zip_btn = gui.add_button("Download the dataset (zip)", icon=viser.Icon.FILE_ZIP)
            self.study = gui.add_dropdown("Study", ("-",))
            self.csv_btn = gui.add_button("Download study results (CSV)", icon=viser.Icon.DOWNLOAD)
            self.download_md = gui.add_markdown("")
        self.info: list[dict] = []
        self.scenario_ids: dict[str, str] = {}
        self.demo_ids: dict[str, int] = {}
        self.study_ids: dict[str, int] = {}
        self.view: ScenarioView | None = None

        # a researcher's pick shows it on the map; a list refreshed by the server does not take the map
        app.bind(self.scenario, lambda: (self._scenario_changed(), self.show_selected()), "Scenario")
        app.bind(self.demo, lambda: (self._demo_changed(), self.show_selected()), "Demo")
        app.bind(self.replay_btn, self.replay)
        app.bind(self.exclude_btn, self.exclude)
        app.bind(self.include_btn, self.include)
        app.bind(self.zip_btn, self.download_dataset)
        app.bind(self.csv_btn, self.download_study)
        self.refresh("demos")
        self.refresh("studies")

    # ------------------------------------------------------------ lists

    def refresh(self, what: str) -> None:
        store = self.app.store
        if what in ("demos", "scenarios"):
            self.info = store.demo_info()
            summaries = store.scenario_summaries()
            self.summary_md.content, self.scenarios_md.content = overview(self.info, summaries)
            counts = Counter(d["scenario"] for d in self.info)
            out = Counter(d["scenario"] for d in self.info if d["excluded_at"] is not None)
            # "demos" in use, as the table beside it and `ganrrt scenarios` count them (it counted
            # every stored one here: "2 demos, 1 excluded" beside the table's 1, a QA pass)
            labels = {f"{r['id']} ({count_of(counts.get(r['id'], 0) - out.get(r['id'], 0), 'demo')}"
                      + (f" in use, {out[r['id']]} excluded" if out.get(r["id"]) else "") + ")": r["id"]
                      for r in summaries}
            keep = self.scenario_ids.get(self.scenario.value)
            self.scenario_ids = labels
            self.scenario.options = tuple(labels) or ("-",)
            back = next((k for k, v in labels.items() if v == keep), None)
            if back is None:
                back = next((k for k, v in labels.items() if counts.get(v)), self.scenario.options[0])
            self.scenario.value = back
            self._scenario_changed()
            if self.s.scene_owner == "data" and self.shown is not None and self.view is not None:
                # the map stays, its line follows: a demo excluded on another page read as included here
                sid, did = self.shown
                d = next((x for x in self.info if x["id"] == did), None) if did is not None else None
                self.app.take_scene(self.s, "data", _map_caption(sid, d))
        elif what == "studies":
            self.study_ids = {f"{st['code']}: {st['name']}": st["id"] for st in store.studies()}
            self.study.options = tuple(self.study_ids) or ("-",)

    def _scenario_changed(self) -> None:
        sid = self.scenario_ids.get(self.scenario.value)
        demos = [d for d in self.info if d["scenario"] == sid]
        keep = self.demo_ids.get(self.demo.value)
        self.demo_ids = {demo_label(d): d["id"] for d in demos}
        self.demo.options = tuple(self.demo_ids) or ("-",)
        back = next((k for k, v in self.demo_ids.items() if v == keep), self.demo.options[0])
        self.demo.value = back
        self._demo_changed()

    def _current(self) -> dict | None:
        did = self.demo_ids.get(self.demo.value)
        return next((d for d in self.info if d["id"] == did), None)

    def _demo_changed(self) -> None:
        d = self._current()
        has = d is not None
        self.replay_btn.disabled = not has
        if not has:
            self.demo_md.content = "This scenario has no demonstrations."
            self.exclude_btn.visible = self.include_btn.visible = False
            return
        demo = self.app.store.demo(d["id"])
        lines = [f"**{markdown_text(d['name'])}**: {d['source']} by **{markdown_text(d['volunteer'])}**, {demo.length:.1f} m in "
                 f"{demo.duration:.1f} s, {len(demo.poses)} poses, stored {when(d['created_at'])}."]
        shortest = self._shortest(demo.scenario)
        if shortest and demo.length >= DETOUR_FLAG * shortest:
            lines.append(f"**{demo.length / shortest:.1f} times as long as the shortest way** ({shortest:.1f} m): "
                         "a detour, or driving in circles? Replay it before training on it.")
        off = self._off_limits(demo)
        if off:
            lines.append(off)
        if d["excluded_at"]:
            lines.append(f"**Excluded** by {markdown_text(d['excluded_by'])} on {when(d['excluded_at'])}"
                         + (f": {markdown_text(d['exclude_reason'])}" if d["exclude_reason"] else "") + ". Training and evaluation leave it out.")
        self.demo_md.content = "\n\n".join(lines)
        self.exclude_btn.visible = not d["excluded_at"]
        self.reason.visible = not d["excluded_at"]
        self.include_btn.visible = bool(d["excluded_at"])

    def _off_limits(self, demo) -> str:
        """A line for a demo that runs where the robot may not be (nearer a person than the
        planners keep, or a wall than the robot's radius; an imported one: the page's robot
        cannot), or "" when it does not."""
        from app.robot import FreeSpace
        from planner.scenario import PEDESTRIAN_CLEARANCE, ROBOT_RADIUS

        scn = self.app.store.scenario(demo.scenario)
        if scn is None:
            return ""
        xy = np.asarray(demo.xy, dtype=np.float64)
        blocked = FreeSpace(scn).blockers(xy)
        seg = np.hypot(*np.diff(xy, axis=0).T)
        # a stretch counts when either end of it is somewhere the robot may not be
        off = (blocked[:-1] != "") | (blocked[1:] != "")
        if not off.any():
            return ""
        names = {FreeSpace.PERSON: f"nearer than {PEDESTRIAN_CLEARANCE:g} m to a person",
                 FreeSpace.WALL: f"nearer than {ROBOT_RADIUS:g} m to a wall", FreeSpace.OUTSIDE: "outside the map"}
        what = " and ".join(name for w, name in names.items() if (blocked == w).any())
        return (f"**{float(seg[off].sum()):.1f} m of it run where the robot may not be** ({what}): no planner "
                "can follow it there, so a planned path can match it only in which side of each person it takes.")

    def _shortest(self, sid: str) -> float | None:
        """The shortest way from start to goal (A*, the path-length cost), once per scenario
        (a stored scenario never changes)."""
        if sid not in self.shortest:
            from planner.planners import plan

            scn = self.app.store.scenario(sid)
            res = plan(scn, "astar") if scn is not None else None
            self.shortest[sid] = res.length if res is not None and res.ok else None
        return self.shortest[sid]

    # ------------------------------------------------------------ replay

    def show_selected(self):
        """Draw the selected scenario with its demonstrations, the selected one
        highlighted and the robot at its start (Replay drives it); returns the
        selected demonstration (None when there is none)."""
        store = self.app.store
        d = self._current()
        demo = store.demo(d["id"]) if d is not None else None
        sid = demo.scenario if demo is not None else self.scenario_ids.get(self.scenario.value)
        scn = store.scenario(sid) if sid else None
        if scn is None:
            return
        replaying = (demo is not None and self.s.anim is not None and self.view is not None
                     and self.view.scenario.id == scn.id and self.s.anim.label == d["name"])
        self.shown = (scn.id, d["id"] if demo is not None else None)
        self.app.take_scene(self.s, "data", _map_caption(scn.id, d if demo is not None else None))
        if not replaying:
            # a replay of the demonstration drawn again goes on: a pick of the same one (or a redraw)
            # handled after its Replay click stopped it at once, the robot left at its start (a CI run)
            self.app.animate(self.s, None)
        if self.view is None or self.view.scenario.id != scn.id:
            self.release_scene()
            self.view = ScenarioView(self.s.client, "data", scn)
            self.app.fit(self.s, scn.map.bounds)
        others = [o.xy for o in store.demos(scenario=scn.id) if demo is None or o.db_id != demo.db_id]
        self.view.set_layer("others", others, OTHER_DEMOS, thickness=0.03)
        self.view.set_layer("demo", [demo.xy] if demo is not None else [], PLANNER_COLOURS["demo"], thickness=0.06)
        if demo is None:
            self.view.remove_robot()
            return None
        if not replaying:
            self.view.robot_marker(tuple(np.asarray(demo.poses, dtype=np.float64)[0, 1:4]))
        return demo

    def replay(self) -> None:
        d = self._current()
        demo = self.show_selected() if d is not None else None
        if demo is None:
            return
        poses = np.asarray(demo.poses, dtype=np.float64).copy()
        poses[:, 0] -= poses[0, 0]
        self.app.animate(self.s, Animation(self.view.robot, poses, self.app.clock(), label=d["name"]))

    def release_scene(self) -> None:
        if self.view is not None:
            self.view.remove()
            self.view = None

    # ------------------------------------------------------------ exclude / include

    def exclude(self) -> None:
        d = self._current()
        if d is None or d["excluded_at"]:
            return
        try:
            self.app.store.exclude_demo(d["id"], by=self.s.researcher, reason=self.reason.value.strip())
        except StoreError as e:  # excluded meanwhile (another server on the database): theirs stands
            self.app.notify(self.s, "Not excluded", f"{e}.", color="yellow")
        else:
            self.reason.value = ""
        self.app.data_changed(self.s, "demos")
        self._redraw_if_shown()

    def include(self) -> None:
        d = self._current()
        if d is None or not d["excluded_at"]:
            return
        try:
            self.app.store.include_demo(d["id"])
        except StoreError as e:  # (no such demonstration: the page's list was older than the database)
            self.app.notify(self.s, "Not included", f"{e}.", color="yellow")
        self.app.data_changed(self.s, "demos")
        self._redraw_if_shown()

    def _redraw_if_shown(self) -> None:
        # the map's line names the demonstration as excluded or not; the other
        # demonstrations drawn are those training uses
        if self.s.scene_owner == "data":
            self.show_selected()

    # ------------------------------------------------------------ downloads

    def download_dataset(self) -> None:
        self.zip_btn.disabled = True
        self.download_md.content = "Exporting the dataset..."
        include = bool(self.with_excluded.value)

        def done(res):
            data, n_s, n_d = res
            self.zip_btn.disabled = False
            # the two downloads' names differ (they were one name, with and without the excluded demos)
            name = f"ganrrt-dataset-{'with-excluded-' if include else ''}{time.strftime('%Y%m%d-%H%M')}.zip"
            self.download_md.content = (f"**{name}**: {n_s} scenarios, {n_d} demonstrations"
                                        f"{' (excluded ones too, listed in excluded.csv)' if include else ''}, "
                                        f"{len(data) / 1e6:.1f} MB.")
            self.s.client.send_file_download(name, data, save_immediately=True)

        def failed(e):
            self.zip_btn.disabled = False
            self.download_md.content = f"**The export failed:** {e}"

        self.app.background(self.s, lambda: dataset_zip(self.app.store, include), done, failed)

    def download_study(self) -> None:
        sid = self.study_ids.get(self.study.value)
        if sid is None:
            self.download_md.content = "No study has been created yet."
            return

        def done(res):
            name, data = res
            rows = max(0, data.count(b"\n") - 1)
            self.download_md.content = f"**{name}**: {count_of(rows, 'answer row')} (one per step answered)."
            self.s.client.send_file_download(name, data, save_immediately=True)

        self.app.background(self.s, lambda: study_csv(self.app.store, sid), done,
                            lambda e: setattr(self.download_md, "content", f"**No CSV:** {e}"))


def _map_caption(sid: str, d: dict | None) -> str:
    """The line above the tabs for the Data tab's map: the scenario and the demonstration drawn."""
    return f"scenario **{sid}**" + (f", demonstration **{demo_label(d, markdown=True)}** highlighted" if d is not None
                                    else ", no demonstration")
