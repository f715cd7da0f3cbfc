"""The researcher page's "Editor" tab: new scenarios, drawn on the map.

A draft starts from a copy of a stored scenario, from a stored map, or from
a ROS map_server YAML and its image uploaded in the browser (parsed by
:func:`storage.formats.parse_map_yaml`, exactly as on import). Clicking the
map places a person, the start or the goal, or selects, moves or turns a
person (the ray from the camera through the click meets the ground, z = 0);
the panel turns people, groups them and sets headings, the goal tolerance,
the split and the new id.

Every change is checked at once by :func:`storage.checks.check_scenario`,
the import's own checks, and each problem is shown next to what it is
about: a person's problem in the people section, with the person ringed in
red and the message written beside them on the map; the start's and goal's
in theirs. Saving stores a *new* scenario (``Store.save_scenario`` refuses
an id already used), so a scenario that has demonstrations is never
changed: editing one saves a copy under a new id.

The unsaved draft is kept with the sign-in session (:meth:`app.researcher_auth.
ResumeTokens.keep`): a reload or a dropped connection gets it back; signing
out, the idle timeout and a server restart forget it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import PurePath

import numpy as np
import viser

from app.markdown_guard import text as markdown_text
from app.researcher_scene import HIGHLIGHT, ROOT, ring_segments
from app.scene_view import (
    COLORS,
    Z_MARK,
    circle_segments,
    draw_goal,
    draw_groups,
    draw_map,
    draw_people,
)
from app.wording import count_of, number_hint
from planner.scenario import GOAL_TOLERANCE, PEDESTRIAN_CLEARANCE, ROBOT_RADIUS, GridMap, Pedestrian, Pose, Scenario
from storage.checks import check_scenario
from storage.formats import ID_RE, FormatError, image_size, parse_map_yaml

CLICK_MODES = ("adds a person", "sets the start", "sets the goal", "selects a person", "moves the selected person",
               "turns the selected person toward it")
SPLITS = ("train", "test", "none")
PROBLEM_COLOUR = (230, 30, 30)
MAX_UPLOAD_BYTES = 20 * 1024 * 1024
MAX_MAP_PX = 4096
SELECT_RADIUS = 0.6
SAME_SPOT = 0.1
"""A click to add a person this close to someone (m) adds nobody: a double click, or a click on
them (two people must stand 0.3 m apart anyway)."""
Z_OVERLAY = 0.035
LABEL_PX = (6.0, 18.0)
"""A map label's size on the screen, about: pixels per character and its line's height (viser
draws labels as text at a fixed screen size, so their size in metres follows the zoom)."""
BASE = f"{ROOT}/editor"


KEEP_KEY = "editor"
"""Under this name the session keeps the unsaved draft for a reload (ResumeTokens.keep)."""


@dataclass(frozen=True)
class KeptDraft:
    """The editor's state a reload gets back: the draft and what the panel held beside it."""

    draft: Draft
    new_id: str
    selected: int | None
    mode: str
    saved_id: str | None = None
    saved_content: tuple | None = None


@dataclass
class Draft:
    map: GridMap
    start: Pose | None = None
    goal: Pose | None = None
    pedestrians: list[Pedestrian] = field(default_factory=list)
    split: str | None = "train"
    goal_tolerance: float = GOAL_TOLERANCE
    origin: str = ""
    """Where it came from, in words (shown in the panel)."""
    base_id: str = ""

    def content(self) -> tuple:
        """What a saved scenario would hold, the id aside: a draft equal to the one just saved
        would be stored a second time under the next id."""
        return (self.map.name, self.start, self.goal, tuple(self.pedestrians), self.split, self.goal_tolerance)

    def copy(self) -> Draft:
        """A copy whose people list is its own (people, poses and the map are immutable)."""
        return replace(self, pedestrians=list(self.pedestrians))

    def scenario(self, sid: str = "draft") -> Scenario | None:
        if self.start is None or self.goal is None:
            return None
        return Scenario(id=sid, map=self.map, start=self.start, goal=self.goal, pedestrians=tuple(self.pedestrians),
                        split=self.split, goal_tolerance=self.goal_tolerance)


def ground_point(event: viser.SceneClickEvent) -> tuple[float, float] | None:
    """Where the click's ray meets the ground plane z = 0."""
    o = np.asarray(event.ray_origin, dtype=np.float64)
    d = np.asarray(event.ray_direction, dtype=np.float64)
    if abs(d[2]) < 1e-9:
        return None
    t = -o[2] / d[2]
    if t <= 0:
        return None
    p = o + t * d
    return float(p[0]), float(p[1])


def problems_of(draft: Draft, sid: str, store) -> list[tuple[str, str]]:
    """Everything wrong with the draft, as (field, message): the import's
    checks plus what saving needs (a start, a goal, a new valid id)."""
    out: list[tuple[str, str]] = []
    if draft.start is None:
        out.append(("start", "not set: choose 'sets the start' and click the map"))
    if draft.goal is None:
        out.append(("goal", "not set: choose 'sets the goal' and click the map"))
    if not ID_RE.match(sid):
        # "ASCII": 'ümlaut' was told it must be letters (a QA pass)
        out.append(("id", f"{sid!r} must be 1-64 ASCII letters (a-z, A-Z), digits, '_' or '-'"))
    elif store.scenario(sid) is not None:
        out.append(("id", f"{sid!r} is already used by a stored scenario; a saved scenario is never changed, "
                          f"choose a new id"))
    elif (twin := store.scenario_case_twin(sid)) is not None:
        # its file would be the other's on a disk that ignores case (macOS, Windows): an export
        # (ganrrt export) would write one over the other; the store refuses it on save too
        out.append(("id", f"{sid!r} differs from the stored {twin!r} only in letter case, and their files would be "
                          "one on macOS or Windows; choose a new id"))
    scn = draft.scenario(sid if ID_RE.match(sid) else "draft")
    if scn is not None:
        out += check_scenario(scn)
        if (base := _unchanged_copy(draft, store)) is not None:
            # an unchanged copy stored a second scene under a new id, in its original's split: a
            # test scene twice in the comparison, and offered to volunteers twice (a QA pass)
            out.append(("scene", f"the same as the stored {base} (map, start, goal and people): change "
                                 f"something, or use {base} itself"))
        return out
    # Without both a start and a goal the connectivity check cannot run; the rest can, at once
    # (a start placed in a wall was named only once a goal was set: a QA pass). The end not set
    # yet stands far off the map, and what is said about it is left out.
    far = Pose(-1e6, -1e6)
    missing = {name for name, pose in (("start", draft.start), ("goal", draft.goal)) if pose is None}
    probe = Scenario(id="draft", map=draft.map, start=draft.start or far, goal=draft.goal or far,
                     pedestrians=tuple(draft.pedestrians))
    out += [(f, m) for f, m in check_scenario(probe)
            if f not in missing and not any(f"from the {name}" in m for name in missing)]
    return out


def lone_group_notes(people: list[Pedestrian]) -> list[str]:
    """A note for each group with one member: valid (a file may say so), but a group is people
    talking to each other, drawn and kept clear from two members on, and a lone member was
    accepted without a word (a QA pass)."""
    members: dict[int, list[int]] = {}
    for i, p in enumerate(people):
        if p.group is not None and p.group > 0:
            members.setdefault(p.group, []).append(i)
    return [f"Note: person {m[0] + 1} is alone in group {g}; a group is two or more people talking to each other "
            "(its patch is drawn, and kept clear, from two members on)"
            for g, m in sorted(members.items()) if len(m) == 1]


def _unchanged_copy(draft: Draft, store) -> str | None:
    """The id of the stored scenario a copied draft still equals, the split aside, or None."""
    base = store.scenario(draft.base_id) if draft.base_id else None
    if base is None:
        return None
    # what a saved scenario would hold (Draft.content), the draft's own split kept
    stored = Draft(map=base.map, start=base.start, goal=base.goal, pedestrians=list(base.pedestrians),
                   split=draft.split, goal_tolerance=base.goal_tolerance)
    return base.id if stored.content() == draft.content() else None


def map_name_for(stem: str, gm: GridMap, store) -> str:
    """A free map name from the uploaded file's name (or the stored identical map's)."""
    base = re.sub(r"[^A-Za-z0-9_-]", "_", stem)[:40].strip("_") or "map"
    for k in range(1, 1000):
        name = base if k == 1 else f"{base}_{k}"
        old = store.map(name)
        if old is None:
            return name
        if (old.image.shape == gm.image.shape and np.array_equal(old.image, gm.image)
                and old.resolution == gm.resolution and tuple(old.origin) == tuple(gm.origin)
                and old.negate == gm.negate and old.occupied_thresh == gm.occupied_thresh
                and old.free_thresh == gm.free_thresh):
            return name
    raise ValueError(f"no free map name for {stem!r}")


def parse_upload(yaml_file, image_file, store) -> tuple[GridMap, str]:
    """(map, note) from uploaded map_server YAML and image files; FormatError naming the file and field."""
    if len(yaml_file.content) > MAX_UPLOAD_BYTES or len(image_file.content) > MAX_UPLOAD_BYTES:
        raise FormatError(yaml_file.name, None, f"a file is larger than {MAX_UPLOAD_BYTES // 2**20} MB")
    try:
        text = yaml_file.content.decode("utf-8")
    except UnicodeDecodeError as e:
        raise FormatError(yaml_file.name, None, f"not UTF-8 text: {e}") from None
    note = []

    def loader(ref: str):
        fmt = PurePath(image_file.name).suffix.lower().lstrip(".")
        if fmt not in ("png", "pgm"):
            raise FormatError(image_file.name, "image", f"the image must be PNG or PGM, got {image_file.name!r}")
        if PurePath(ref).name != PurePath(image_file.name).name:
            note.append(f"the YAML names the image {ref!r}; using the uploaded {image_file.name!r}")
        size = image_size(image_file.content)  # before decoding: a small PNG can declare a huge image
        if size is not None and max(size) > MAX_MAP_PX:
            raise too_large(*size)
        return image_file.content, fmt, PurePath(image_file.name).name

    def too_large(w: int, h: int) -> FormatError:
        return FormatError(image_file.name, "image", f"{w} x {h} px is larger than {MAX_MAP_PX} px on a side")

    gm, _ = parse_map_yaml(text, yaml_file.name, "upload", loader)
    if max(gm.width, gm.height) > MAX_MAP_PX:  # a header image_size could not read
        raise too_large(gm.width, gm.height)
    name = map_name_for(PurePath(yaml_file.name).stem, gm, store)
    return replace(gm, name=name), "; ".join(note)


def in_editor_words(message: str, at: tuple[float, float] | None = None) -> str:
    """A check's message as the Editor names things: people by their number in the panel
    ("person 2"; the file's ``pedestrians[1]`` counts from 0), without the coordinates the
    panel already gives for ``at``."""
    message = re.sub(r"pedestrians\[(\d+)\]", lambda m: f"person {int(m.group(1)) + 1}", message)
    if at is not None:
        message = message.removeprefix(f"({at[0]:g}, {at[1]:g}) ")
    return message


def _short(message: str) -> str:
    """What goes beside a ring on the map: the message up to its explanation (the panel has it all)."""
    return re.split(r"[;:] ", message, maxsplit=1)[0]


def _field_of(f: str) -> str:
    return "person" if f.startswith("pedestrians[") else f


def _person_index(f: str) -> int | None:
    m = re.match(r"pedestrians\[(\d+)\]", f)
    return int(m.group(1)) if m else None


class EditorTab:
    def __init__(self, app, s):
        self.app, self.s = app, s
        gui = s.client.gui
        gui.add_markdown("Draw a new scenario on a map. A stored scenario is never changed: editing one saves a "
                         "copy under a new id.")
        with gui.add_folder("Start from"):
            self.from_scenario = gui.add_dropdown("Scenario", ("-",))
            self.copy_btn = gui.add_button("Edit a copy of it", icon=viser.Icon.PENCIL)
            self.from_map = gui.add_dropdown("Map", ("-",))
            self.new_btn = gui.add_button("New scenario on this map", icon=viser.Icon.PLUS)
            self.yaml_up = gui.add_upload_button("Upload map YAML", icon=viser.Icon.UPLOAD,
                                                 mime_type=".yaml,.yml,text/yaml,application/x-yaml")
            self.image_up = gui.add_upload_button("Upload map image", icon=viser.Icon.UPLOAD,
                                                  mime_type="image/png,.pgm,image/x-portable-graymap")
            self.upload_md = gui.add_markdown("A ROS map_server map: its YAML and its PNG or PGM image.")
            self.upload_btn = gui.add_button("New scenario on the uploaded map", icon=viser.Icon.MAP, disabled=True)
        self.draft_md = gui.add_markdown("No draft yet: start from a scenario, a map or an upload.")
        self.show_btn = gui.add_button("Show the draft on the map", icon=viser.Icon.EYE, visible=False)
        self.mode = gui.add_dropdown("Clicking the map", CLICK_MODES, initial_value=CLICK_MODES[0])
        with gui.add_folder("People"):
            self.person = gui.add_dropdown("Person", ("-",))
            self.facing = gui.add_slider("Facing (deg)", min=-180, max=180, step=5, initial_value=-90)
            self.group = gui.add_number("Group", 0, min=0, max=99, step=1, hint=number_hint(0, 99, (
                "People with the same group number talk to each other (a shaded patch under them; the synthetic "
                "volunteer walks round it); 0: not in a group"), whole=True))
            self.remove_btn = gui.add_button("Remove this person", icon=viser.Icon.TRASH)
            self.person_md = gui.add_markdown("")
        with gui.add_folder("Start and goal"):
            self.start_heading = gui.add_slider("Start heading (deg)", min=-180, max=180, step=5, initial_value=0)
            self.tolerance = gui.add_number("Goal tolerance (m)", GOAL_TOLERANCE, min=0.05, max=2.0, step=0.05,
                                            hint=number_hint(0.05, 2.0, "How near the goal a drive arrives"))
            self.marks_md = gui.add_markdown("")
        with gui.add_folder("Save"):
            self.new_id = gui.add_text("New scenario id", "")
            self.split = gui.add_dropdown("Split", SPLITS, initial_value="train")
            self.problems_md = gui.add_markdown("")
            self.save_btn = gui.add_button("Save as a new scenario", icon=viser.Icon.DEVICE_FLOPPY, color="green")
            self.saved_md = gui.add_markdown("")
            self.compare_btn = gui.add_button("Compare planners on it", icon=viser.Icon.ROUTE, visible=False)

        self.draft: Draft | None = None
        self.selected: int | None = None
        self.problems: list[tuple[str, str]] = []
        self.uploaded_map: GridMap | None = None
        self.saved_id: str | None = None
        self.saved_content: tuple | None = None
        """The content of the scenario saved last from this draft (Save waits for a change)."""
        self.map_node = None
        self.overlay = None
        self.message = ""
        self.drawn_people: list[Pedestrian] = []
        """The people as drawn now: a change redraws only whom it changed (redrawing every person on
        every click took seconds with 70 people in a software-rendered browser, which lost clicks)."""

        app.bind(self.copy_btn, self.edit_copy)
        app.bind(self.new_btn, self.new_on_map)
        app.bind(self.yaml_up, self._uploaded)
        app.bind(self.image_up, self._uploaded)
        app.bind(self.upload_btn, self.new_on_upload)
        app.bind(self.show_btn, self.show)
        app.bind(self.mode, self._mode_changed, "Clicking the map")
        app.bind(self.person, self._person_chosen)
        app.bind(self.facing, self._facing_changed)
        app.bind(self.group, self._group_changed)
        app.bind(self.remove_btn, self.remove_person)
        app.bind(self.start_heading, self._heading_changed)
        app.bind(self.tolerance, self._tolerance_changed)
        app.bind(self.new_id, self._changed)
        app.bind(self.split, self._split_changed)
        app.bind(self.save_btn, self.save)
        app.bind(self.compare_btn, self.compare)
        self.refresh("scenarios")
        self._restore()
        self._update_panel()

    # ------------------------------------------------------------ kept over a reload

    def _keep(self) -> None:
        """The session keeps a copy of the draft: a reload, or the session's other tab, gets it back."""
        kept = None
        if self.draft is not None:
            kept = KeptDraft(self.draft.copy(), self.new_id.value, self.selected, self.mode.value,
                             self.saved_id, self.saved_content)
        self.app.tokens.keep(self.s.token, KEEP_KEY, kept)

    def _restore(self) -> None:
        """The draft the session kept (after a reload), back in the panel; the map is left to the
        Data tab the page opens on, and says how to show the draft."""
        kept = self.app.tokens.kept(self.s.token, KEEP_KEY)
        if kept is None:
            return
        self._open_panel(kept.draft.copy(), kept.new_id)
        self.saved_id, self.saved_content = kept.saved_id, kept.saved_content  # Save still waits for a change
        n = len(self.draft.pedestrians)
        self.selected = kept.selected if kept.selected is not None and kept.selected < n else None
        self.mode.value = kept.mode if kept.mode in CLICK_MODES else self.mode.value
        self._sync_person_controls()
        self.message = (f"Your draft is back (saved as {self.saved_id}, unchanged since)."
                        if self._unchanged_since_saved() else
                        "Your unsaved draft is back (kept for this session over the reload).")
        self.validate(keep_message=True)

    # ------------------------------------------------------------ lists

    def refresh(self, what: str) -> None:
        if what != "scenarios":
            return
        store = self.app.store
        keep = self.from_scenario.value
        ids = store.scenario_ids()
        self.from_scenario.options = tuple(ids) or ("-",)
        if keep in ids:
            self.from_scenario.value = keep
        keep = self.from_map.value
        maps = store.map_names()
        self.from_map.options = tuple(maps) or ("-",)
        if keep in maps:
            self.from_map.value = keep
        if self.draft is not None:
            self.validate()

    # ------------------------------------------------------------ starting a draft

    def _offered_to_volunteers(self, sid: str) -> str:
        """Whether this server's volunteers are given the new scenario: not where `ganrrt serve
        --volunteer-scenarios` names others only (it said they were: a QA pass)."""
        from app.teleop import scenarios_matching

        patterns = self.app.volunteer_scenarios
        if patterns and not scenarios_matching([sid], patterns):
            return (f"this server's volunteers are not offered it (they drive {', '.join(patterns)}, "
                    "as `ganrrt serve --volunteer-scenarios` was given)")
        return "volunteers are offered it from now on"

    def _free_id(self, base: str, sep: str) -> str:
        store = self.app.store
        base = base[:56]
        for k in range(1, 10000):
            sid = f"{base}{sep}{k}"
            if store.scenario(sid) is None:
                return sid
        return f"{base}{sep}new"

    def edit_copy(self) -> None:
        scn = self.app.store.scenario(self.from_scenario.value)
        if scn is None:
            return
        n = len(self.app.store.demos(scenario=scn.id))
        origin = (f"a copy of **{scn.id}**" + (f", which has {n} demonstration(s) and stays as it is" if n else ""))
        self._open(Draft(map=scn.map, start=scn.start, goal=scn.goal, pedestrians=list(scn.pedestrians),
                         split=scn.split, goal_tolerance=scn.goal_tolerance, origin=origin, base_id=scn.id),
                   self._free_id(scn.id, "_e"))

    def new_on_map(self) -> None:
        gm = self.app.store.map(self.from_map.value)
        if gm is None:
            return
        self._open(Draft(map=gm, origin=f"a new scenario on map **{gm.name}**"), self._free_id(gm.name, "_s"))

    def _uploaded(self) -> None:
        y, im = self.yaml_up.value, self.image_up.value
        self.uploaded_map = None
        self.upload_btn.disabled = True
        have = [f"YAML **{markdown_text(y.name)}**" if y.name else "no YAML yet",
                f"image **{markdown_text(im.name)}**" if im.name else "no image yet"]
        if not (y.name and im.name):
            self.upload_md.content = "Uploaded: " + ", ".join(have) + "."
            return
        try:
            gm, note = parse_upload(y, im, self.app.store)
        except FormatError as e:
            self.upload_md.content = f"**Not a usable map:** {markdown_text(e)}"
            return
        self.uploaded_map = gm
        self.upload_btn.disabled = False
        w, h = gm.size_m
        self.upload_md.content = (f"Map **{gm.name}**: {gm.width} x {gm.height} px at {gm.resolution:g} m "
                                  f"({w:.1f} x {h:.1f} m)." + (f" Note: {markdown_text(note)}." if note else ""))

    def new_on_upload(self) -> None:
        gm = self.uploaded_map
        if gm is None:
            return
        self._open(Draft(map=gm, origin=f"a new scenario on the uploaded map **{gm.name}**"),
                   self._free_id(gm.name, "_s"))

    def _open(self, draft: Draft, sid: str) -> None:
        self._open_panel(draft, sid)
        self.show()

    def _open_panel(self, draft: Draft, sid: str) -> None:
        self.draft = draft
        self.selected = None
        self.saved_id = None
        self.saved_content = None
        self.saved_md.content = ""
        self.compare_btn.visible = False
        self.new_id.value = sid
        self.split.value = draft.split or "none"
        self.tolerance.value = draft.goal_tolerance
        self.start_heading.value = int(round(math.degrees(draft.start.yaw) / 5) * 5) if draft.start else 0
        self.mode.value = CLICK_MODES[0] if draft.start is not None else CLICK_MODES[1]

    def show(self) -> None:
        if self.draft is None:
            return
        self.app.take_scene(self.s, "editor", (
            f"the draft copied from **{self.draft.base_id}**" if self.draft.base_id
            else f"the draft on map **{self.draft.map.name}**"))
        self.release_scene()
        scene = self.s.client.scene
        self.map_node = scene.add_frame(BASE, show_axes=False)
        draw_map(scene, self.draft.map, f"{BASE}/map")
        self.app.fit(self.s, self.draft.map.bounds)
        self.validate()

    def release_scene(self) -> None:
        if self.map_node is not None:
            self.map_node.remove()  # and everything under it: the people drawn too
        self.map_node = self.overlay = None
        self.drawn_people = []
        self._update_panel()

    @property
    def showing(self) -> bool:
        return self.map_node is not None and self.s.scene_owner == "editor"

    # ------------------------------------------------------------ clicks

    def scene_click(self, event: viser.SceneClickEvent) -> None:
        d = self.draft
        if d is None or not self.showing:
            return
        p = ground_point(event)
        if p is None:
            return
        x, y = round(p[0], 2), round(p[1], 2)  # centimetres: plenty for a map of 5 cm cells
        if not d.map.contains((x, y)):
            self.message = f"({x:g}, {y:g}) is outside the map."
            self._update_panel()
            return
        mode = self.mode.value
        self.message = ""
        if mode == "adds a person":
            there = next((i for i, p in enumerate(d.pedestrians) if math.hypot(p.x - x, p.y - y) < SAME_SPOT), None)
            if there is not None:
                # a double click's second click (however late the server reads it), or a click on
                # someone: one person stands there, not two in one place
                self.selected = there
                self.message = f"Person {there + 1} stands there already (selected)."
                self._sync_person_controls()
                self.validate(keep_message=True)
                return
            d.pedestrians.append(Pedestrian(x, y, math.radians(float(self.facing.value)), self._group_value()))
            self.selected = len(d.pedestrians) - 1
        elif mode == "sets the start":
            d.start = Pose(x, y, math.radians(float(self.start_heading.value)))
        elif mode == "sets the goal":
            d.goal = Pose(x, y, 0.0)
        elif mode == "selects a person":
            self.selected = self._nearest(x, y)
            if self.selected is None:
                self.message = f"Nobody stands within {SELECT_RADIUS:g} m of ({x:g}, {y:g})."
        elif self.selected is None:
            self.message = "Select a person first (or choose one in the People section)."
        elif mode == "moves the selected person":
            p0 = d.pedestrians[self.selected]
            d.pedestrians[self.selected] = replace(p0, x=x, y=y)
        elif mode == "turns the selected person toward it":
            p0 = d.pedestrians[self.selected]
            if math.hypot(x - p0.x, y - p0.y) > 1e-6:
                d.pedestrians[self.selected] = replace(p0, yaw=math.atan2(y - p0.y, x - p0.x))
        if mode in ("selects a person", "turns the selected person toward it"):
            self._sync_person_controls()
        self.validate(keep_message=True)

    def _sync_person_controls(self) -> None:
        """The facing and group inputs show the selected person (after a click or a choice;
        not after every change, which would overwrite an input whose callback is still queued)."""
        if self.draft is None or self.selected is None:
            return
        p = self.draft.pedestrians[self.selected]
        deg = int(round(math.degrees(p.yaw) / 5) * 5)
        deg = 180 if deg > 180 else (-180 if deg < -180 else deg)
        if self.facing.value != deg:
            self.facing.value = deg
        if int(self.group.value or 0) != (p.group or 0):
            self.group.value = p.group or 0

    def _nearest(self, x: float, y: float) -> int | None:
        best, best_d = None, SELECT_RADIUS
        for i, p in enumerate(self.draft.pedestrians):
            dd = math.hypot(p.x - x, p.y - y)
            if dd <= best_d:
                best, best_d = i, dd
        return best

    # ------------------------------------------------------------ panel controls

    def _group_value(self) -> int | None:
        g = int(self.group.value or 0)
        return g if g > 0 else None

    def _person_chosen(self) -> None:
        if self.draft is None:
            return
        v = self.person.value
        self.selected = int(v.split()[1]) - 1 if v.startswith("person ") else None
        self._sync_person_controls()
        self.validate()

    def _facing_changed(self) -> None:
        if self.draft is None or self.selected is None:
            return
        p0 = self.draft.pedestrians[self.selected]
        self.draft.pedestrians[self.selected] = replace(p0, yaw=math.radians(float(self.facing.value)))
        self.validate()

    def _group_changed(self) -> None:
        if self.draft is None or self.selected is None:
            return
        p0 = self.draft.pedestrians[self.selected]
        self.draft.pedestrians[self.selected] = replace(p0, group=self._group_value())
        self.validate()

    def remove_person(self) -> None:
        if self.draft is None or self.selected is None:
            return
        del self.draft.pedestrians[self.selected]
        self.selected = None
        self.validate()

    def _heading_changed(self) -> None:
        if self.draft is None or self.draft.start is None:
            return
        self.draft.start = replace(self.draft.start, yaw=math.radians(float(self.start_heading.value)))
        self.validate()

    def _tolerance_changed(self) -> None:
        if self.draft is None:
            return
        self.draft.goal_tolerance = float(self.tolerance.value)
        self.validate()

    def _split_changed(self) -> None:
        if self.draft is None:
            return
        self.draft.split = None if self.split.value == "none" else self.split.value
        self.validate()

    def _changed(self) -> None:
        if self.draft is not None:
            self.validate()

    def _mode_changed(self) -> None:
        self.message = ""  # about the last click
        self._update_panel()
        if self.draft is not None:
            self._keep()

    # ------------------------------------------------------------ checking and drawing

    def validate(self, keep_message: bool = False) -> None:
        """Check the draft and redraw it; the last click's message goes unless ``keep_message``
        (it is about that click, stale after anything else)."""
        if self.draft is None:
            return
        if not keep_message:
            self.message = ""
        self.problems = problems_of(self.draft, self.new_id.value.strip(), self.app.store)
        if self._unchanged_since_saved():  # the copy of what was just saved: the panel says "Saved as" instead
            self.problems = [(f, m) for f, m in self.problems if f != "scene"]
        self._draw()
        self._update_panel()
        self._keep()

    def _problems_for(self, key: str) -> list[tuple[str, str]]:
        return [(f, m) for f, m in self.problems if _field_of(f) == key]

    def _update_panel(self) -> None:
        d = self.draft
        self.show_btn.visible = d is not None and not self.showing
        if d is None:
            self.person_md.content = self.marks_md.content = self.problems_md.content = ""
            self.save_btn.disabled = True
            return
        w, h = d.map.size_m
        lines = [f"Editing {d.origin} ({w:.1f} x {h:.1f} m)."]
        if not self.showing:
            lines.append("The map shows another tab's view now: **Show the draft on the map** to go on editing.")
        else:
            lines.append(f"Clicking the map **{self.mode.value}**.")
        if self.message:
            lines.append(f"**{self.message}**")
        self.draft_md.content = "\n\n".join(lines)
        opts = ("-",) + tuple(f"person {i + 1}" for i in range(len(d.pedestrians)))
        if tuple(self.person.options) != opts:
            self.person.options = opts
        want = f"person {self.selected + 1}" if self.selected is not None else "-"
        if self.person.value != want:
            self.person.value = want
        people = []
        for f, m in self._problems_for("person"):
            i = _person_index(f)
            at = d.pedestrians[i].xy
            people.append(f"**Person {i + 1}** at ({at[0]:g}, {at[1]:g}): {in_editor_words(m, at)}")
        head = (f"{count_of(len(d.pedestrians), 'person', 'people')}; "
                + (f"person {self.selected + 1} selected." if self.selected is not None else "none selected."))
        self.person_md.content = head + "".join(f"\n\n{line}" for line in people + lone_group_notes(d.pedestrians))
        # named as the panel names the field ("Goal_tolerance" read as a typo: a QA pass)
        names = {"start": "Start", "goal": "Goal", "goal_tolerance": "Goal tolerance"}
        marks = [f"**{names[f]}:** {m}" for f, m in self.problems if f in names]
        pos = []
        if d.start is not None:
            pos.append(f"start ({d.start.x:g}, {d.start.y:g}), heading {math.degrees(d.start.yaw):.0f} deg")
        if d.goal is not None:
            pos.append(f"goal ({d.goal.x:g}, {d.goal.y:g})")
        self.marks_md.content = ("; ".join(pos).capitalize() + "." if pos else "") + \
            ("\n\n" + "\n\n".join(marks) if marks else "")
        unchanged = self._unchanged_since_saved()
        if self.problems:
            self.problems_md.content = "**Fix before saving:**\n\n" + "\n".join(
                f"- `{self._named(f)}`: {in_editor_words(m, self._where(f))}" for f, m in self.problems)
        elif unchanged:
            self.problems_md.content = (f"Saved as **{self.saved_id}**; change something to save another "
                                        "scenario.")
        else:
            self.problems_md.content = "Valid: passes the same checks as an import."
        self.save_btn.disabled = bool(self.problems) or unchanged
        self.remove_btn.disabled = self.selected is None  # it did nothing, enabled

    def _unchanged_since_saved(self) -> bool:
        return self.saved_content is not None and self.draft is not None and \
            self.draft.content() == self.saved_content

    def _draw(self) -> None:
        if not self.showing:
            return
        d = self.draft
        scene = self.s.client.scene
        if self.overlay is not None:
            self.overlay.remove()
        root = f"{BASE}/overlay"
        self.overlay = scene.add_frame(root, show_axes=False)
        probe = Scenario(id="draft", map=d.map, start=Pose(0, 0), goal=Pose(0, 0), pedestrians=tuple(d.pedestrians))
        draw_groups(scene, probe, f"{root}/groups")
        self._draw_people()
        if d.start is not None:
            st = d.start
            scene.add_line_segments(f"{root}/start", circle_segments(st.xy, ROBOT_RADIUS + 0.05, Z_MARK),
                                    colors=COLORS["start"], thickness=0.04)
            tip = (st.x + 0.45 * math.cos(st.yaw), st.y + 0.45 * math.sin(st.yaw))
            scene.add_line_segments(f"{root}/start_heading",
                                    np.array([[[st.x, st.y, Z_MARK], [tip[0], tip[1], Z_MARK]]], np.float32),
                                    colors=COLORS["start"], thickness=0.04)
            scene.add_label(f"{root}/start_label", "Start", position=(st.x, st.y - ROBOT_RADIUS - 0.1, 0.1),
                            anchor="top-center")
        if d.goal is not None:
            draw_goal(scene, d.goal.xy, d.goal_tolerance, root)
        if self.selected is not None:
            p = d.pedestrians[self.selected]
            scene.add_line_segments(f"{root}/selected", ring_segments(p.x, p.y, PEDESTRIAN_CLEARANCE + 0.08,
                                                                      Z_OVERLAY), colors=HIGHLIGHT, thickness=0.04)
        # Each thing with problems gets one red ring and one label beside it, its problems in
        # short (one label per problem overlapped where a person had two; the panel has them whole).
        marked: dict[str, list[str]] = {}
        for fld, msg in self.problems:
            if self._where(fld) is not None:
                marked.setdefault(fld, []).append(_short(in_editor_words(msg, self._where(fld))))
        xmin, _, xmax, _ = d.map.bounds
        m_per_px = self._metres_per_px()
        placed: list[tuple[float, float, float]] = []  # the labels drawn: x from, x to, y
        for k, (fld, msgs) in enumerate(marked.items()):
            where = self._where(fld)
            r = (PEDESTRIAN_CLEARANCE + 0.15 if fld.startswith("pedestrians[") else
                 ROBOT_RADIUS + 0.15 if fld == "start" else max(d.goal_tolerance, ROBOT_RADIUS) + 0.1)
            scene.add_line_segments(f"{root}/problems/{k}", ring_segments(where[0], where[1], r, Z_OVERLAY),
                                    colors=PROBLEM_COLOUR, thickness=0.05)
            # Beside the ring, on the side facing the middle of the map, so it stays on screen;
            # not over another label (people in a wall side by side wrote over each other's):
            # the ring alone then, the panel names them all.
            text = f"{self._named(fld)}: {'; '.join(msgs)}"
            left = where[0] > (xmin + xmax) / 2
            x = where[0] - r if left else where[0] + r
            width, height = LABEL_PX[0] * len(text) * m_per_px, LABEL_PX[1] * m_per_px
            x0, x1 = (x - width, x) if left else (x, x + width)
            if any(abs(where[1] - y) < height and x0 < b and a < x1 for a, b, y in placed):
                continue
            placed.append((x0, x1, where[1]))
            scene.add_label(f"{root}/problems/{k}_label", text, position=(x, where[1], 0.1),
                            anchor="center-right" if left else "center-left")

    def _metres_per_px(self) -> float:
        """How many metres a pixel of this browser's canvas shows (the camera looks straight
        down); 0.02 until the browser has said how big its canvas is."""
        cam = self.s.client.camera
        if cam.image_height <= 0 or cam.position[2] <= 0:
            return 0.02
        return 2.0 * cam.position[2] * math.tan(cam.fov / 2.0) / cam.image_height

    def _draw_people(self) -> None:
        """Bring the people on the map up to the draft (all of them in three scene nodes,
        :func:`draw_people`), when a change touched them."""
        people = list(self.draft.pedestrians)
        if people != self.drawn_people:
            draw_people(self.s.client.scene, people, f"{BASE}/people")
            self.drawn_people = people

    def _where(self, fld: str) -> tuple[float, float] | None:
        """Where on the map the problem of field ``fld`` is (None: not a place, as the id)."""
        d, i = self.draft, _person_index(fld)
        if i is not None and i < len(d.pedestrians):
            return d.pedestrians[i].xy
        if fld == "start" and d.start is not None:
            return d.start.xy
        if fld == "goal" and d.goal is not None:
            return d.goal.xy
        return None

    @staticmethod
    def _named(fld: str) -> str:
        i = _person_index(fld)
        return f"person {i + 1}" if i is not None else fld

    # ------------------------------------------------------------ saving

    def save(self) -> None:
        d = self.draft
        if d is None:
            return
        sid = self.new_id.value.strip()
        self.validate()
        if self._unchanged_since_saved():
            # a second click (or a double click) on Save: the draft is what was just stored, and
            # the panel says so already ("Saved as ...; change something to save another")
            return
        if self.problems:
            self.saved_md.content = "**Not saved:** fix the problems listed above first."
            return
        scn = d.scenario(sid)
        try:
            added = self.app.store.save_scenario(scn, origin="editor")
        except Exception as e:  # the store's own refusal (an id or map name taken meanwhile)
            self.saved_md.content = f"**Not saved:** {e}"
            self.validate()
            return
        if not added:
            self.saved_md.content = f"**Not saved:** an identical scenario {sid!r} is stored already."
            return
        self.saved_id = sid
        self.saved_content = d.content()
        people = count_of(len(d.pedestrians), "person", "people")
        self.saved_md.content = (f"**Saved as {sid}** ({people}, split {d.split or 'none'}); "
                                 f"{self._offered_to_volunteers(sid)}.")
        self.compare_btn.visible = True
        self.app.data_changed(self.s, "scenarios")
        # Further edits become another new scenario.
        self.new_id.value = self._free_id(d.base_id or sid, "_e")
        d.origin = f"a copy of **{sid}**"
        d.base_id = sid
        self.validate()

    def compare(self) -> None:
        if not self.saved_id:
            return
        tab = self.s.tab("compare")
        tab.select(self.saved_id)
        tab.show_and_plan()
        self.saved_md.content += "\n\nPlanned in the **Compare** tab."
