"""The volunteer role: drive a virtual robot to the goal; the drive is recorded.

One :class:`TeleopApp` serves every volunteer. Each connected browser has a
:class:`Session` in ``TeleopApp._sessions`` (a :class:`SessionRegistry`,
locked on its own) and each session's state behind its own ``Session.lock``,
so volunteers never wait for each other. GUI callbacks (viser's thread pool
and event loop) and the 20 Hz tick thread all go through that lock, and
every callback checks the session's phase itself: viser's ``disabled`` is
only enforced in the browser.

The flow, one :class:`Phase` at a time::

    LOADING -> READY (on the start) -> RECORDING (first motion)
            -> ARRIVED (within the goal tolerance) -> SUBMITTED -> READY (next)
    with OFFER_DRAFT first when an unfinished drive was saved, REPLAYING
    from ARRIVED, ALL_DONE when nothing is left to drive, and MOVED when
    the same volunteer continued in another window.

Database writes (drafts every second, the submitted demo) go through one
writer thread, in order, so a draft queued just before a submit can never
resurrect the draft that the submit deleted.
"""

from __future__ import annotations

import enum
import math
import re
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from fnmatch import fnmatchcase

import numpy as np
import viser

from app.announcer import Announcer
from app.browser_ids import stored_id, stored_value
from app.markdown_guard import text as markdown_text
from app.palette import DANGER_COLOUR
from app.robot import (
    HOLD_TIMEOUT,
    KEY_FIRST_TIMEOUT,
    KEY_REPEAT_TIMEOUT,
    TICK_HZ,
    FreeSpace,
    Robot,
)
from app.scene_view import PathDrawing, RobotMarker, draw_scenario, fit_camera, needs_refit
from app.session_registry import SessionRegistry
from app.session_ticker import run_ticks
from app.wording import count_of
from planner.poses import pose_at
from planner.scenario import PEDESTRIAN_CLEARANCE, Demonstration, Scenario
from storage.formats import FormatError
from storage.store import Store, StoreError, StoreUpgradedError


def scenarios_matching(ids: Sequence[str], patterns: Sequence[str]) -> list[str]:
    """The ids that match any of ``patterns`` (ids or shell-style patterns, ``lab_*``; letter case counts)."""
    return [sid for sid in ids if any(fnmatchcase(sid, p) for p in patterns)]


VOLUNTEER_KEY = "ganrrt.volunteer"
"""localStorage key of the browser's volunteer id."""
LETTER_KEYS_KEY = "ganrrt.letter_keys"
"""localStorage: "off" where the volunteer switched the letter keys off (kept over a reload)."""
VOLUNTEER_ID_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")

ID_CHANGES_PER_MINUTE = 5
"""Ids one window may change to in a minute: each new id is a person stored and a scenario handed
out, and a script changed 100 times in 14 s (a security review)."""

RECENT_DRIVE_S = 600.0
"""A volunteer's window that opens within this many seconds of their last stored drive says it is saved."""
DRAFT_EVERY = 1.0
"""Seconds between draft saves while recording: a dropped connection or a
server restart loses at most this much driving."""
BLOCK_FLASH = 0.6
"""How long the robot stays red after a blocked move (s)."""
CLICK_AFTER_HOLD_S = 0.5
"""A drive button's click this soon after one of its holds ends a pointer's press, not a key's."""
STATUS_EVERY = 0.5
"""The status line's timer is refreshed at most this often (s)."""
STORE_REFUSED_STATUS = ("**Nothing can be saved now:** the server's database was upgraded by a newer version of "
                        "the app while this server ran. Please tell the researcher: the server has to be "
                        "restarted. Your drive so far is not kept.")
ARRIVE_MARGIN = 0.005
"""Recording stops this far inside the goal tolerance (m), so the stored
last pose passes the store's own check however it rounds."""

MAX_DRIVE_S = 600.0
"""A drive that has not reached the goal after this long (s) is stopped and started over: no
scenario needs it (the bundled ones take under a minute), and a page left driving in circles
would grow its recording, and the draft rewritten every second, without end. On a large map
the limit is longer: ``DRIVE_LIMIT_FACTOR`` times the straight line at full speed."""
DRIVE_LIMIT_FACTOR = 10.0
DRIVE_LIMIT_WARNING = 60.0
"""The status line says when the drive will be stopped, this long before (s)."""

ROOT = "/teleop"

KEYS: dict[str, tuple[float, float, str]] = {
    # Like ROS teleop_twist_keyboard (u i o / j k l / m , .). Browser
    # hotkeys cannot bind ',' (viser allows A-Z, 0-9 and named keys), so
    # backwards is on M, the key beside it; the back arcs are left out.
    "I": (1.0, 0.0, "forward"),
    "U": (1.0, 1.0, "forward, curving left"),
    "O": (1.0, -1.0, "forward, curving right"),
    "J": (0.0, 1.0, "turn left on the spot"),
    "L": (0.0, -1.0, "turn right on the spot"),
    "M": (-0.5, 0.0, "backwards"),
}
STOP_KEY = "K"
HOLD_BUTTONS: list[tuple[str, str, float, float]] = [
    ("Forward", viser.Icon.ARROW_UP, 1.0, 0.0),
    ("Turn left", viser.Icon.ROTATE, 0.0, 1.0),
    ("Turn right", viser.Icon.ROTATE_CLOCKWISE, 0.0, -1.0),
    ("Back", viser.Icon.ARROW_DOWN, -0.5, 0.0),
]

INSTRUCTIONS = (
    "**Your task:** drive the blue robot from **Start** to the green **Goal**, "
    "the way you would walk there yourself among these people.\n\n"
    "Brown figures are people standing still, each pointed where it looks. "
    "A shaded patch joins people who are talking to each other. "
    f"The robot cannot come closer than {PEDESTRIAN_CLEARANCE:g} m to anyone (the thin red ring).\n\n"
    "Recording starts by itself when the robot first moves and stops when it reaches the goal."
)
CONTROLS_HELP = (
    "**Keys** (whenever the cursor is in no text field): **I** forward, **M** back, **J** / **L** turn, "
    "**U** / **O** curve left / right, **K** stop. Hold a key to keep driving "
    "(the switch above turns them off, e.g. for a screen reader's own letter keys).\n\n"
    "**Buttons:** press and hold one above (from the keyboard: Tab to it, then hold Enter).\n\n"
    "**Mouse:** drag the robot to where it should go; it drives there."
)


class Phase(enum.Enum):
    LOADING = "loading"
    OFFER_DRAFT = "offer_draft"
    READY = "ready"
    RECORDING = "recording"
    ARRIVED = "arrived"
    REPLAYING = "replaying"
    SUBMITTED = "submitted"
    ALL_DONE = "all_done"
    MOVED = "moved"


DRIVING = (Phase.READY, Phase.RECORDING)
UNSUBMITTED = (Phase.RECORDING, Phase.ARRIVED, Phase.REPLAYING)
MAY_CHANGE_ID = (Phase.READY, Phase.OFFER_DRAFT, Phase.SUBMITTED, Phase.ALL_DONE)


@dataclass
class TeleopGui:
    """The handles of one volunteer's panel."""

    scenario_md: viser.GuiMarkdownHandle
    status_md: viser.GuiMarkdownHandle
    """The status line while the Drive controls are hidden (arrived, saved, a draft offered...)."""
    drive_status_md: viser.GuiMarkdownHandle
    """The status line while driving, under the drive buttons: above them, a line that grew from
    "Recording" to "Blocked" moved them down under a held pointer."""
    draft_folder: viser.GuiFolderHandle
    draft_md: viser.GuiMarkdownHandle
    drive_folder: viser.GuiFolderHandle
    hold_buttons: list[viser.GuiButtonHandle]
    stop_btn: viser.GuiButtonHandle
    restart_btn: viser.GuiButtonHandle
    skip_btn: viser.GuiButtonHandle
    skip_confirm: viser.GuiFolderHandle
    """"Skip for good?", with its yes and no: a skip is not undone, so one tap does not make it."""
    result_folder: viser.GuiFolderHandle
    replay_btn: viser.GuiButtonHandle
    redo_btn: viser.GuiButtonHandle
    submit_btn: viser.GuiButtonHandle
    next_btn: viser.GuiButtonHandle
    reset_view_btn: viser.GuiButtonHandle
    id_folder: viser.GuiFolderHandle
    id_md: viser.GuiMarkdownHandle
    id_text: viser.GuiTextHandle
    id_btn: viser.GuiButtonHandle
    commands: list[viser.CommandHandle]
    letter_keys: viser.GuiCheckboxHandle
    """Whether the letter keys drive (WCAG 2.1.4: single-character shortcuts can be switched off)."""
    announcer: Announcer
    """The status line's news, for a screen reader (app/announcer.py)."""
    all: list = field(default_factory=list)
    """Top-level handles, removed when the volunteer leaves."""


@dataclass(repr=False)
class Session:
    """One connected volunteer. Every field is guarded by ``lock``."""

    client: viser.ClientHandle
    volunteer: str
    leave: Callable[[viser.ClientHandle], None]
    lock: threading.RLock = field(default_factory=threading.RLock)
    phase: Phase = Phase.LOADING
    closed: bool = False
    scenario: Scenario | None = None
    robot: Robot | None = None
    poses: list[tuple[float, float, float, float]] = field(default_factory=list)
    """The recording: (t, x, y, yaw), t from the first motion."""
    started_at: float | None = None
    """Wall-clock time of the first motion."""
    finished_at: float | None = None
    clock0: float = 0.0
    """App-clock time at t = 0 of the recording."""
    last_tick: float | None = None
    last_draft: float = -math.inf
    blocked_until: float = -math.inf
    blocked_by: str | None = None
    last_key: tuple[str, float] | None = None
    last_hold: float = -math.inf
    """When a drive button's last hold message came (the clock's time)."""
    drag_offset: tuple[float, float] = (0.0, 0.0)
    replay_t0: float = 0.0
    draft: dict | None = None
    confirm_skip: bool = False
    """The volunteer asked to skip and has not said yes or no yet (cleared on any phase change)."""
    message: str = ""
    """A one-off notice shown instead of the status (errors); cleared on the next phase."""
    status_text: str = ""
    status_sent: float = -math.inf
    fitted_aspect: float | None = None
    demo_id: int | None = None
    tick_failed: bool = False
    id_changes: list[float] = field(default_factory=list)
    """When this window changed its id (time.monotonic), for ``ID_CHANGES_PER_MINUTE``."""
    greeted: bool = False
    """Whether the window's first scenario was given (a drive saved just before is said then)."""
    gui: TeleopGui | None = None
    root: object | None = None
    marker: RobotMarker | None = None
    path: PathDrawing | None = None

    def __repr__(self) -> str:
        return f"Session(client={self.client.client_id}, volunteer={self.volunteer!r}, phase={self.phase.name})"


class TeleopApp:
    """Volunteers drive a robot among standing people; drives become demonstrations."""

    role = "volunteer"

    def __init__(self, store: Store, *, tick_hz: float = TICK_HZ, clock: Callable[[], float] = time.monotonic,
                 scenarios: Sequence[str] | None = None):
        """``scenarios``: ids or shell-style patterns (``lab_*``) of the scenarios volunteers are
        given (``ganrrt serve --volunteer-scenarios``); None: every stored one."""
        self.store = store
        self.store_refused: str | None = None
        """Why the store refuses every write (a newer ganrrt upgraded its file), once it has."""
        self.scenario_patterns = tuple(scenarios) if scenarios else None
        self.tick_hz = tick_hz
        self.clock = clock
        self._lock = threading.Lock()
        """Guards ``_camera_hooked``."""
        self._sessions: SessionRegistry[Session] = SessionRegistry()
        self._camera_hooked: set[int] = set()
        self._writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="teleop-writer")
        self._stop = threading.Event()
        self._ticker = threading.Thread(target=self._run, name="teleop-tick", daemon=True)
        self._ticker.start()

    # ================================================================ lifecycle

    def attach(self, client: viser.ClientHandle, leave: Callable[[viser.ClientHandle], None]) -> None:
        """Take over ``client``'s panel and scene for a volunteer.

        Blocks for a localStorage round trip; call it from a thread-pool
        callback, never from the event loop. ``leave(client)`` is called
        when the volunteer goes back to the start screen.
        """
        volunteer = self._volunteer_id(client)
        letter_keys = stored_value(client, LETTER_KEYS_KEY) != "off"
        s = Session(client=client, volunteer=volunteer, leave=leave)
        self._sessions.add(client.client_id, s)
        self._take_over(s)
        with s.lock:
            s.gui = self._build_gui(s, letter_keys)
            self._load_assignment(s)

    def detach(self, client: viser.ClientHandle) -> None:
        """The client disconnected: keep its unfinished drive as a draft. Idempotent (a
        client that left while its page was built is detached twice: app/server.py _gone)."""
        with self._lock:
            self._camera_hooked.discard(client.client_id)
        s = self.session(client.client_id)
        if s is None:
            return
        with s.lock:
            saved = self._save_draft(s) if s.phase in UNSUBMITTED else None
            s.closed = True
        if saved is not None:
            # Wait for it: a reconnect (or a reader of the store) right after
            # the drop must find this drive, not the one from a second ago.
            saved.result(timeout=30.0)
        self._sessions.pop(client.client_id)

    def close(self) -> None:
        """Stop the tick, save every unfinished drive, finish pending writes."""
        self._stop.set()
        self._ticker.join(timeout=2.0)
        for s in self._sessions.drain():
            with s.lock:
                if s.phase in UNSUBMITTED:
                    self._save_draft(s)
                s.closed = True
        self._writer.shutdown(wait=True)

    def session(self, client_id: int) -> Session | None:
        return self._sessions.get(client_id)

    def sessions(self) -> list[Session]:
        return self._sessions.all()

    # ================================================================ identity

    def _volunteer_id(self, client: viser.ClientHandle) -> str:
        """The id kept in this browser's localStorage; a new anonymous one if none."""
        vid = stored_id(client, VOLUNTEER_KEY, VOLUNTEER_ID_RE, "v-", 4)
        self.store.ensure_person(vid, "volunteer")
        return vid

    def _take_over(self, s: Session) -> None:
        """The same volunteer open in another window (or a connection that has
        not timed out yet) pauses there, so only one window records."""
        for other in self.sessions():
            if other is s or other.volunteer != s.volunteer:
                continue
            # A timeout instead of blocking: two windows taking over from
            # each other at once must not deadlock on each other's lock.
            if not other.lock.acquire(timeout=2.0):
                continue
            try:
                if other.closed:  # disconnecting: detach saves its draft
                    continue
                if other.phase in UNSUBMITTED:
                    self._save_draft(other)
                self._enter(other, Phase.MOVED)
                other.message = ("You continued in another window, so this one is paused. "
                                 "Reload this page to drive here instead.")
                self._update_status(other, force=True)
            finally:
                other.lock.release()

    def _change_id(self, s: Session) -> None:
        if s.phase not in MAY_CHANGE_ID:
            return
        new = s.gui.id_text.value.strip()
        if new == s.volunteer:  # (an id in use always matches VOLUNTEER_ID_RE)
            s.gui.id_md.content = self._id_text(s)
            return
        now = time.monotonic()
        s.id_changes = [at for at in s.id_changes if now - at < 60.0]
        problem = None
        if not VOLUNTEER_ID_RE.match(new):
            problem = "Type an id first." if not new else "An id may use letters, digits, '.', '_' and '-' (at most 64)."
        elif any(o is not s and o.volunteer == new and not o.closed and o.phase is not Phase.MOVED
                 for o in self.sessions()):
            # a typed id paused the window driving it (anyone's, the id guessed) and took over its drive
            # (a security review); a reload of one's own second tab still continues there (_take_over)
            problem = "That id is open in another window now: close it there first (one window drives an id)."
        elif len(s.id_changes) >= ID_CHANGES_PER_MINUTE:
            problem = "Too many id changes in a minute: try again in a minute."
        if problem is not None:
            s.message = problem
            self._update_status(s, force=True)
            # said beside the box too: the status line is at the top of the panel, out of view
            # once the panel is scrolled down to the id (a QA pass)
            s.gui.id_md.content = f"{self._id_text(s)}\n\n**Not changed:** {problem}"
            return
        s.id_changes.append(now)
        self.store.ensure_person(new, "volunteer")
        s.volunteer = new
        s.client.local_storage.set_item(VOLUNTEER_KEY, new)
        s.gui.id_md.content = (f"{self._id_text(s)}\n\n**Changed.** The scenario above is now this id's next "
                               "one, and its drives are stored under it.")
        self._take_over(s)
        self._load_assignment(s)

    @staticmethod
    def _id_text(s: Session) -> str:
        return (f"You are volunteer **{markdown_text(s.volunteer)}**. Your drives are stored under this id "
                "only; nothing else about you is recorded. If a researcher gave you an id, type it here.")

    # ================================================================ assignment

    def _load_assignment(self, s: Session) -> None:
        """Offer the volunteer's draft if there is one, else their next scenario."""
        self._writer.submit(lambda: None).result()  # pending draft writes land first
        s.message = ""
        # a drive submitted just before a server restart, or a reload, was stored unseen: the
        # window that sent it never showed "Saved" (a QA pass); said in a window's first load only,
        # a draft offered or not (after an offer, the window's own Submit said "Saved" already)
        first_load, s.greeted = not s.greeted, True
        draft = self.store.draft(s.volunteer)
        scn = self.store.scenario(draft["scenario"]) if draft else None
        if draft and scn is not None and len(draft["poses"]):
            self._show_scenario(s, scn)
            s.draft = draft
            poses = draft["poses"]
            s.robot.place(tuple(poses[-1, 1:4]))
            s.marker.set_pose(s.client, s.robot.pose)
            s.path.set(poses[:, 1:3])
            ago = max(0.0, time.time() - float(draft["updated_at"]))
            took = f"{poses[-1, 0] - poses[0, 0]:.0f} s"
            if _within_goal(scn, *poses[-1, 1:3]):  # reached the goal, then left before submitting
                s.gui.draft_md.content = (
                    f"Your drive here from {_ago(ago)} reached the goal ({took}) but was not submitted yet. "
                    "Continue to replay and submit it, or discard it and start again?")
            else:
                s.gui.draft_md.content = (
                    f"You have an unfinished drive here from {_ago(ago)} ({took} recorded). "
                    "Continue it, or discard it and start again?")
            self._enter(s, Phase.OFFER_DRAFT)
            return
        last = self.store.last_drive(s.volunteer) if first_load else None
        pool = self.volunteer_pool()
        sid = self.store.assign_scenario(s.volunteer, among=pool)
        scn = self.store.scenario(sid) if sid else None
        if scn is None:
            self._clear_scene(s)
            self._enter(s, Phase.ALL_DONE)
            total = len(self.store.scenario_ids() if pool is None else pool)
            driven = len({d.scenario for d in self.store.demos(volunteer=s.volunteer, include_excluded=True)
                          if pool is None or d.scenario in pool})
            if not total:
                s.message = ("**No scenarios are stored yet.** A researcher has to add some first "
                             "(`ganrrt import DATASET_FOLDER`).")
            elif driven < total:  # the rest were skipped, and a skip is for good
                s.message = (f"**No scenario is left for you.** You drove {driven} of the {total} scenarios "
                             "and skipped the others, which are not offered again. Thank you for your help!")
            if saved := _saved_just_now(last):
                s.message = f"{saved} " + (s.message or self._status(s, self.clock()))
            self._update_status(s, force=True)
            return
        self._show_scenario(s, scn)
        self._start_fresh(s)
        if saved := _saved_just_now(last):
            s.message = f"{saved} Here is your next scenario: recording begins with the first move."
            self._update_status(s, force=True)

    def volunteer_pool(self) -> list[str] | None:
        """The stored scenarios volunteers are given now (None: all): matched again at each
        assignment, so that a scenario imported later that matches joins the pool."""
        if self.scenario_patterns is None:
            return None
        return scenarios_matching(self.store.scenario_ids(), self.scenario_patterns)

    def _start_fresh(self, s: Session) -> None:
        scn = s.scenario
        s.robot.place((scn.start.x, scn.start.y, scn.start.yaw))
        s.marker.set_pose(s.client, s.robot.pose)
        s.poses = []
        s.started_at = s.finished_at = None
        s.draft = None
        s.path.clear()
        self._enter(s, Phase.READY)

    def _drop_drive(self, s: Session) -> None:
        """The drive so far and its draft dropped (queued behind earlier writes): back to the start."""
        self._writer.submit(self._write, self.store.delete_draft, s.volunteer)
        self._start_fresh(s)

    def _continue_draft(self, s: Session) -> None:
        if s.phase is not Phase.OFFER_DRAFT or s.draft is None:
            return
        poses = s.draft["poses"]
        s.poses = [tuple(map(float, row)) for row in poses]
        s.started_at = float(s.draft["started_at"])
        # Time goes on from the last saved pose, not across the gap while
        # the volunteer was away, so the demo's timing stays a drive's.
        s.clock0 = self.clock() - float(poses[-1, 0]) - 1.0 / self.tick_hz
        s.draft = None
        if self._at_goal(s):
            s.finished_at = s.started_at + float(poses[-1, 0])
            self._enter(s, Phase.ARRIVED)
        else:
            self._enter(s, Phase.RECORDING)

    def _discard_draft(self, s: Session) -> None:
        if s.phase is not Phase.OFFER_DRAFT:
            return
        self._drop_drive(s)

    def _ask_skip(self, s: Session, ask: bool) -> None:
        if s.phase is Phase.READY:
            s.confirm_skip = ask
            self._show_phase(s)

    def _skip(self, s: Session) -> None:
        if s.phase is not Phase.READY or not s.confirm_skip:
            return
        skipped = s.scenario.id
        self._writer.submit(self._write, self.store.skip_assignment, s.volunteer, skipped).result()
        self._load_assignment(s)
        if s.phase is Phase.READY:  # another one (the last skip ends with the end's own words)
            s.message = (f"**Skipped {skipped}**: it is not offered to you again. Here is another scenario; "
                         "start driving whenever you like.")
            self._update_status(s, force=True)

    def _next(self, s: Session) -> None:
        if s.phase is Phase.SUBMITTED:
            self._load_assignment(s)

    # ================================================================ driving

    def _hold(self, s: Session, speed: float, turn: float) -> None:
        s.last_hold = self.clock()
        if s.phase in DRIVING:
            s.robot.drive(speed, turn, s.last_hold, HOLD_TIMEOUT)

    def _pressed(self, s: Session, speed: float, turn: float) -> None:
        """A drive button's click with no hold just before it: pressed from the keyboard (Enter
        or Space on the focused button; viser sends holds only for a pointer, and a pointer's
        press ends with a click right after its holds). It drives as one key press does, and
        Enter held down repeats it as a held key does."""
        now = self.clock()
        if s.phase in DRIVING and now - s.last_hold > CLICK_AFTER_HOLD_S:
            s.robot.drive(speed, turn, now, KEY_FIRST_TIMEOUT)

    def _key(self, s: Session, key: str) -> None:
        if s.phase not in DRIVING or not s.gui.letter_keys.value:  # (disabled in the browser; a forged one)
            return
        now = self.clock()
        if key == STOP_KEY:
            s.robot.stop()
            return
        # The first press must last until the OS starts auto-repeating;
        # repeats only need to bridge the gap to the next one.
        repeat = s.last_key is not None and s.last_key[0] == key and now - s.last_key[1] < KEY_FIRST_TIMEOUT
        s.last_key = (key, now)
        speed, turn, _ = KEYS[key]
        s.robot.drive(speed, turn, now, KEY_REPEAT_TIMEOUT if repeat else KEY_FIRST_TIMEOUT)

    def _stop_robot(self, s: Session) -> None:
        if s.phase in DRIVING:
            s.robot.stop()

    def _drag(self, s: Session, phase: str, grab, pointer) -> None:
        if s.phase not in DRIVING:
            return
        if phase == "start":
            # Keep the point where the robot was grabbed under the pointer.
            s.drag_offset = (grab[0] - s.robot.x, grab[1] - s.robot.y)
        target = (pointer[0] - s.drag_offset[0], pointer[1] - s.drag_offset[1])
        # held while the button is down: a drag held into a wall stays blocked, and says so
        s.robot.goto(target, self.clock(), held=phase != "end")

    def _restart(self, s: Session) -> None:
        """Drive it again: back to the start, the recording and draft dropped."""
        if s.phase not in UNSUBMITTED:
            return
        self._drop_drive(s)

    def _replay(self, s: Session) -> None:
        if s.phase is Phase.ARRIVED and s.poses:
            s.replay_t0 = self.clock()
            self._enter(s, Phase.REPLAYING)

    def _submit(self, s: Session) -> None:
        if s.phase not in (Phase.ARRIVED, Phase.REPLAYING):
            return
        demo = Demonstration(scenario=s.scenario.id, volunteer=s.volunteer, source="teleop",
                             poses=np.array(s.poses, dtype=np.float64))
        fut = self._writer.submit(self.store.save_demo, demo, started_at=s.started_at,
                                  finished_at=s.finished_at)
        try:
            s.demo_id = fut.result()
        except StoreUpgradedError as e:
            self._note_store_refused(e)
            self._update_status(s, force=True)
            return
        except (FormatError, StoreError) as e:
            s.message = f"Your drive could not be saved: {e}. Please drive it again."
            self._update_status(s, force=True)
            return
        s.marker.set_pose(s.client, tuple(s.poses[-1][1:4]))
        s.poses = []
        self._enter(s, Phase.SUBMITTED)

    def _reset_view(self, s: Session) -> None:
        if s.scenario is not None:
            s.fitted_aspect = fit_camera(s.client, s.scenario.map.bounds)

    def _camera_moved(self, s: Session) -> None:
        if s.scenario is not None and needs_refit(s.client, s.fitted_aspect):
            self._reset_view(s)

    def _leave(self, s: Session) -> None:
        """Back to the start screen (the drive so far stays as a draft)."""
        if s.phase in UNSUBMITTED:
            self._save_draft(s)
        s.closed = True
        self._sessions.pop(s.client.client_id)
        self._clear_scene(s)
        for h in s.gui.commands:
            h.remove()
        for h in s.gui.all:
            h.remove()
        s.leave(s.client)

    # ================================================================ the tick

    def _run(self) -> None:
        run_ticks(self._stop, self.clock, self.tick_hz, self.sessions, self._tick, "teleop")

    def _tick(self, s: Session, now: float) -> None:
        dt = 0.0 if s.last_tick is None else min(max(now - s.last_tick, 0.0), 0.1)
        s.last_tick = now
        moved = False
        if s.phase in DRIVING:
            moved = self._drive_step(s, dt, now)
        elif s.phase is Phase.REPLAYING:
            self._replay_step(s, now)
            moved = True
        if s.marker is not None:
            s.marker.set_blocked(now < s.blocked_until)
        if s.path is not None:
            s.path.flush(now)
        self._update_status(s)
        if moved:
            # Send now: viser otherwise holds the first message after a
            # quiet spell for one batching window (1/60 s), which is most
            # of the delay between a command and the robot moving.
            s.client.flush()

    def _drive_step(self, s: Session, dt: float, now: float) -> bool:
        """One tick of driving; returns whether the robot moved."""
        res = s.robot.step(dt, now)
        if res.blocked:
            s.blocked_until = now + BLOCK_FLASH
            s.blocked_by = res.blocked
        if res.moved and s.phase is Phase.READY:
            self._start_recording(s, now, dt)
        if s.phase is Phase.RECORDING:
            # Every tick, standing still too, so the demo keeps its timing.
            s.poses.append((now - s.clock0, *s.robot.pose))
            if res.moved:
                s.path.add(s.robot.pose[:2])
        if res.moved:
            s.marker.set_pose(s.client, s.robot.pose)
        if s.phase is Phase.RECORDING and self._at_goal(s):
            self._arrive(s)
        elif s.phase is Phase.RECORDING and s.poses[-1][0] >= drive_limit_s(s.scenario, s.robot.limits.max_speed):
            self._too_long(s)
        elif s.phase is Phase.RECORDING and now - s.last_draft >= DRAFT_EVERY:
            self._save_draft(s)
        return res.moved

    def _too_long(self, s: Session) -> None:
        """The drive took longer than any scenario needs: back to the start, and say why."""
        limit = drive_limit_s(s.scenario, s.robot.limits.max_speed)
        self._drop_drive(s)
        s.message = (f"**This drive was stopped after {_minutes(limit)}** without reaching the goal, and not "
                     "kept. Drive it again from the start (the goal is the green area), or skip this scenario.")
        self._update_status(s, force=True)

    def _start_recording(self, s: Session, now: float, dt: float) -> None:
        scn = s.scenario
        s.clock0 = now - dt
        s.started_at = time.time() - dt
        s.poses = [(0.0, scn.start.x, scn.start.y, scn.start.yaw)]
        s.path.clear()
        s.path.add(scn.start.xy)
        s.last_draft = now
        self._enter(s, Phase.RECORDING)

    def _at_goal(self, s: Session) -> bool:
        x, y = s.poses[-1][1:3] if s.poses else s.robot.pose[:2]
        return _within_goal(s.scenario, x, y)

    def _arrive(self, s: Session) -> None:
        s.robot.halt()
        s.finished_at = time.time()
        s.path.flush(force=True)
        self._save_draft(s)  # arrived but not submitted yet: keep it across a reload
        self._enter(s, Phase.ARRIVED)

    def _replay_step(self, s: Session, now: float) -> None:
        poses = np.asarray(s.poses)
        t = now - s.replay_t0 + poses[0, 0]
        if t >= poses[-1, 0]:
            s.marker.set_pose(s.client, tuple(poses[-1, 1:4]))
            self._enter(s, Phase.ARRIVED)
            return
        s.marker.set_pose(s.client, pose_at(poses[:, 0], poses[:, 1:4], t))

    def _save_draft(self, s: Session):
        """Queue the recording as the volunteer's draft; returns the write's future."""
        if not s.poses or s.started_at is None:
            return None
        s.last_draft = self.clock()
        return self._writer.submit(self._write, self.store.save_draft, s.volunteer, s.scenario.id,
                                   np.array(s.poses, dtype=np.float64), s.started_at)

    def _note_store_refused(self, e: StoreUpgradedError) -> None:
        """Every later write is refused as well: said once in the log, and on every volunteer's page
        (a traceback a second per driving volunteer, and a page recording as if all were well)."""
        if self.store_refused is None:
            self.store_refused = str(e)
            print(f"teleop: drafts and drives are not saved from now on: {e}", file=sys.stderr)

    def _write(self, fn, *args):
        try:
            return fn(*args)
        except StoreUpgradedError as e:
            self._note_store_refused(e)
        except Exception:
            # A lost draft costs a second of driving; it must not take the
            # writer (and every later write) down with it.
            print("teleop: a background write failed:", file=sys.stderr)
            traceback.print_exc()

    # ================================================================ phases and status

    def _enter(self, s: Session, phase: Phase) -> None:
        s.phase = phase
        s.confirm_skip = False
        if phase is not Phase.MOVED:  # MOVED's notice is the message itself
            s.message = ""
        self._show_phase(s)
        self._update_status(s, force=True)

    def _letter_keys_switched(self, s: Session) -> None:
        """Kept in this browser, so a reload (or the next visit) keeps the volunteer's choice."""
        s.client.local_storage.set_item(LETTER_KEYS_KEY, "on" if s.gui.letter_keys.value else "off")
        self._show_phase(s)

    def _show_phase(self, s: Session) -> None:
        """Which controls the browser shows (the server checks again on use)."""
        g, p = s.gui, s.phase
        if g is None:
            return
        g.draft_folder.visible = p is Phase.OFFER_DRAFT
        g.drive_folder.visible = p in DRIVING
        g.status_md.visible = p not in DRIVING  # (the drive folder has its own, under its buttons)
        g.restart_btn.visible = p is Phase.RECORDING
        g.skip_btn.visible = p is Phase.READY and not s.confirm_skip
        g.skip_confirm.visible = p is Phase.READY and s.confirm_skip
        g.result_folder.visible = p in (Phase.ARRIVED, Phase.REPLAYING)
        g.replay_btn.disabled = p is not Phase.ARRIVED
        g.next_btn.visible = p is Phase.SUBMITTED
        g.reset_view_btn.visible = p not in (Phase.ALL_DONE, Phase.MOVED, Phase.LOADING)
        g.id_folder.visible = p in MAY_CHANGE_ID
        for c in g.commands:
            c.disabled = p not in DRIVING or not g.letter_keys.value
        if p is Phase.ALL_DONE:
            g.scenario_md.content = ""  # not the last scenario skipped, whose map is gone
        elif s.scenario is not None:
            g.scenario_md.content = (f"Scenario **{s.scenario.id}**, "
                                     f"{count_of(len(s.scenario.pedestrians), 'person', 'people')}.")

    def _status(self, s: Session, now: float) -> str:
        if self.store_refused is not None:
            return STORE_REFUSED_STATUS
        if s.message:
            return s.message
        p = s.phase
        if p in DRIVING and now < s.blocked_until:
            what = {FreeSpace.PERSON: f"too close to a person (keep {PEDESTRIAN_CLEARANCE:g} m away)",
                    FreeSpace.WALL: "a wall is in the way",
                    FreeSpace.OUTSIDE: "that is the edge of the map"}.get(s.blocked_by, "blocked")
            return f"**Blocked:** {what}. Turn or back away (dragging: pull the robot around it)."
        if p is Phase.READY:
            return "**Ready.** Start driving whenever you like; recording begins with the first move."
        if p is Phase.RECORDING:
            t = s.poses[-1][0] if s.poses else 0.0
            g = s.scenario.goal
            d = math.hypot(s.robot.x - g.x, s.robot.y - g.y)
            limit = drive_limit_s(s.scenario, s.robot.limits.max_speed)
            late = (f" The drive stops at {_minutes(limit)} if it has not reached the goal."
                    if t >= limit - DRIVE_LIMIT_WARNING else "")
            return f"**Recording:** {t:.0f} s, {d:.1f} m to the goal.{late}"
        if p is Phase.ARRIVED:
            t = s.poses[-1][0] if s.poses else 0.0
            return (f"**You reached the goal** in {t:.1f} s. Replay it, drive it again, "
                    "or submit it if it is how you would go.")
        if p is Phase.REPLAYING:
            return "**Replaying** your drive."
        if p is Phase.SUBMITTED:
            return "**Saved. Thank you!** Your drive is stored. Drive the next scenario whenever you are ready."
        if p is Phase.ALL_DONE:
            return "**You have driven every scenario. Thank you for your help!**"
        if p is Phase.OFFER_DRAFT:
            return "**Welcome back.**"
        return "Loading..."

    def _update_status(self, s: Session, force: bool = False) -> None:
        if s.gui is None:
            return
        now = self.clock()
        text = self._status(s, now)
        shown, other = ((s.gui.drive_status_md, s.gui.status_md) if s.phase in DRIVING
                        else (s.gui.status_md, s.gui.drive_status_md))
        moved = shown.content != s.status_text  # the same words, now in the other line
        if (text != s.status_text or moved) and (force or now - s.status_sent >= STATUS_EVERY):
            shown.content = text
            if other.content:
                other.content = ""
            s.status_text = text
            s.status_sent = now
        # a screen reader is told what changed (blocked, recording, at the goal), not the clock
        said = self._news(s, now)
        if said:
            s.gui.announcer.say(said)

    def _news(self, s: Session, now: float) -> str:
        """What a screen reader is told of the status line (app/announcer.py): short words of their
        own, once per change (the line itself ticks on with the seconds and stays on the page)."""
        p = s.phase
        if s.message:
            return ""  # a message answers what the volunteer just did; it stays on the page
        if p in DRIVING and now < s.blocked_until:
            return {FreeSpace.PERSON: "Blocked: too close to a person.", FreeSpace.WALL: "Blocked by a wall.",
                    FreeSpace.OUTSIDE: "Blocked: the edge of the map."}.get(s.blocked_by, "Blocked.")
        if p is Phase.ARRIVED:
            t = s.poses[-1][0] if s.poses else 0.0
            return f"At the goal, in {t:.0f} seconds."
        return {Phase.READY: "Ready to drive.", Phase.RECORDING: "Recording.", Phase.REPLAYING: "Replaying your drive.",
                Phase.SUBMITTED: "Saved.", Phase.ALL_DONE: "Every scenario is driven.",
                Phase.OFFER_DRAFT: "An unfinished drive of yours is here: continue it or discard it."}.get(p, "")

    # ================================================================ scene

    def _show_scenario(self, s: Session, scn: Scenario) -> None:
        self._clear_scene(s)
        scene = s.client.scene
        s.scenario = scn
        s.root = scene.add_frame(ROOT, show_axes=False)
        draw_scenario(scene, scn, ROOT)
        start = (scn.start.x, scn.start.y, scn.start.yaw)
        s.robot = Robot(FreeSpace(scn), start)
        s.marker = RobotMarker(scene, f"{ROOT}/robot", start)
        s.path = PathDrawing(scene, f"{ROOT}/path")
        s.blocked_until = -math.inf
        cid = s.client.client_id

        # async: runs on the event loop in arrival order, so "start" (which
        # sets the grab offset) always comes before its "update"s. A busy
        # session drops the update rather than stall every client; the
        # next one follows within 50 ms.
        @s.marker.body.on_drag("left")
        async def _(event: viser.SceneNodeDragEvent) -> None:
            self._with_session(cid, self._drag, event.phase, event.start_position, event.end_position,
                               wait=0.01)

        s.fitted_aspect = fit_camera(s.client, scn.map.bounds)

    def _clear_scene(self, s: Session) -> None:
        if s.root is not None:
            s.root.remove()
        s.root = s.marker = s.path = s.robot = s.scenario = None

    # ================================================================ GUI

    def _with_session(self, client_id: int | None, fn, *args, wait: float | None = None) -> None:
        """Run ``fn(session, *args)`` under the session's lock, if it is still live.

        ``wait``: give up after this many seconds instead of blocking (for
        callbacks on viser's event loop, which must never stall).
        """
        s = self.session(client_id) if client_id is not None else None
        if s is None:
            return
        if not s.lock.acquire(timeout=-1 if wait is None else wait):
            return
        try:
            if not s.closed:
                fn(s, *args)
        finally:
            s.lock.release()

    def _on(self, handle, fn, *args) -> None:
        handle.on_click(lambda e: self._with_session(e.client_id, fn, *args))

    def _build_gui(self, s: Session, letter_keys: bool = True) -> TeleopGui:
        gui = s.client.gui
        top = [gui.add_markdown("### Drive the robot to the goal")]
        with gui.add_folder("What to do", expand_by_default=True) as how:
            gui.add_markdown(INSTRUCTIONS)
        scenario_md = gui.add_markdown("")
        status_md = gui.add_markdown("Loading...")
        top += [how, scenario_md, status_md]
        draft_folder, draft_md, cont, disc = self._build_draft_offer(gui)
        drive = self._build_drive_controls(gui, letter_keys)
        result = self._build_result_controls(gui)
        next_btn = gui.add_button("Next scenario", icon=viser.Icon.PLAYER_TRACK_NEXT, color="green", visible=False)
        reset_view = gui.add_button("Reset view", icon=viser.Icon.FOCUS_CENTERED)
        id_folder, id_md, id_text, id_btn = self._build_identity(gui, s)
        leave = gui.add_button("Back to the start screen", icon=viser.Icon.LOGOUT)
        top += [draft_folder, drive[0], result[0], next_btn, reset_view, id_folder, leave]

        g = TeleopGui(
            scenario_md=scenario_md, status_md=status_md, drive_status_md=drive[7], draft_folder=draft_folder,
            draft_md=draft_md,
            drive_folder=drive[0], hold_buttons=drive[1], stop_btn=drive[2], restart_btn=drive[3],
            skip_btn=drive[4], skip_confirm=drive[5][0], result_folder=result[0], replay_btn=result[1], redo_btn=result[2],
            submit_btn=result[3], next_btn=next_btn, reset_view_btn=reset_view, id_folder=id_folder,
            id_md=id_md, id_text=id_text, id_btn=id_btn, commands=self._build_hotkeys(gui), letter_keys=drive[6],
            announcer=Announcer(s.client),
            all=top)

        self._on(cont, self._continue_draft)
        self._on(disc, self._discard_draft)
        for btn, (_, _, speed, turn) in zip(g.hold_buttons, HOLD_BUTTONS):
            # Each hold callback is "drive for HOLD_TIMEOUT"; release is
            # never reported, the request simply lapses.
            btn.on_hold(lambda e, v=speed, w=turn: self._with_session(e.client_id, self._hold, v, w),
                        callback_hz=self.tick_hz)
            btn.on_click(lambda e, v=speed, w=turn: self._with_session(e.client_id, self._pressed, v, w))
        self._on(g.stop_btn, self._stop_robot)
        g.letter_keys.on_update(lambda e: self._with_session(e.client_id, self._letter_keys_switched))
        self._on(g.restart_btn, self._restart)
        self._on(g.skip_btn, self._ask_skip, True)
        self._on(drive[5][1], self._skip)
        self._on(drive[5][2], self._ask_skip, False)
        self._on(g.replay_btn, self._replay)
        self._on(g.redo_btn, self._restart)
        self._on(g.submit_btn, self._submit)
        self._on(g.next_btn, self._next)
        self._on(g.reset_view_btn, self._reset_view)
        self._on(g.id_btn, self._change_id)
        self._on(leave, self._leave)
        cid = s.client.client_id
        with self._lock:
            # viser cannot unregister a camera callback: register once per
            # client, however often the volunteer leaves and comes back.
            first = cid not in self._camera_hooked
            self._camera_hooked.add(cid)
        if first:
            s.client.camera.on_update(lambda _cam: self._with_session(cid, self._camera_moved))
        return g

    @staticmethod
    def _build_draft_offer(gui):
        with gui.add_folder("Your last drive", visible=False) as folder:
            md = gui.add_markdown("")
            cont = gui.add_button("Continue", icon=viser.Icon.PLAYER_PLAY, color="green")
            disc = gui.add_button("Discard", icon=viser.Icon.TRASH)
        return folder, md, cont, disc

    @staticmethod
    def _build_drive_controls(gui, letter_keys: bool):
        with gui.add_folder("Drive", visible=False) as folder:
            holds = [gui.add_button(label, icon=icon, hint="Press and hold") for label, icon, _, _ in HOLD_BUTTONS]
            stop = gui.add_button("Stop", icon=viser.Icon.HAND_STOP, color=DANGER_COLOUR)
            status = gui.add_markdown("")
            # where it is seen without scrolling, above the help that names the keys
            letters = gui.add_checkbox("Letter keys drive the robot", letter_keys,
                                       hint=f"Off: {', '.join(sorted([*KEYS, STOP_KEY]))} do nothing here")
            gui.add_markdown(CONTROLS_HELP)
            restart = gui.add_button("Start again", icon=viser.Icon.ARROW_BACK_UP, visible=False,
                                     hint="Back to the start; this drive is thrown away")
            skip = gui.add_button("Skip this scenario", icon=viser.Icon.PLAYER_SKIP_FORWARD, visible=False)
            with gui.add_folder("Skip this scenario?", visible=False) as confirm:
                gui.add_markdown("It will not be offered to you again.")
                # the safe answer first, where it is in view without scrolling
                no = gui.add_button("No, keep it", icon=viser.Icon.X)
                yes = gui.add_button("Yes, skip it", icon=viser.Icon.PLAYER_SKIP_FORWARD, color=DANGER_COLOUR)
        return folder, holds, stop, restart, skip, (confirm, yes, no), letters, status

    @staticmethod
    def _build_result_controls(gui):
        with gui.add_folder("Your drive", visible=False) as folder:
            replay = gui.add_button("Replay", icon=viser.Icon.PLAYER_PLAY)
            redo = gui.add_button("Drive it again", icon=viser.Icon.REFRESH)
            submit = gui.add_button("Submit", icon=viser.Icon.SEND, color="green")
        return folder, replay, redo, submit

    def _build_identity(self, gui, s: Session):
        with gui.add_folder("Your id", expand_by_default=False) as folder:
            md = gui.add_markdown(self._id_text(s))
            text = gui.add_text("Volunteer id", s.volunteer)
            btn = gui.add_button("Use this id", icon=viser.Icon.USER)
        return folder, md, text, btn

    def _build_hotkeys(self, gui) -> list[viser.CommandHandle]:
        out = []
        for key, (_, _, what) in KEYS.items():
            cmd = gui.add_command(f"Drive {what}", hotkey=key, disabled=True)
            cmd.on_trigger(lambda e, k=key: self._with_session(e.client_id, self._key, k))
            out.append(cmd)
        stop = gui.add_command("Stop the robot", hotkey=STOP_KEY, disabled=True)
        stop.on_trigger(lambda e: self._with_session(e.client_id, self._key, STOP_KEY))
        out.append(stop)
        return out


def _saved_just_now(last: dict | None) -> str:
    """Words saying the volunteer's last drive (``Store.last_drive``) is saved, if it was stored in
    the last ``RECENT_DRIVE_S`` s; else empty."""
    ago = time.time() - last["created_at"] if last else math.inf
    if ago > RECENT_DRIVE_S:
        return ""
    return f"**Your drive on scenario {last['scenario']} is saved** ({_ago(ago)})."


def _ago(seconds: float) -> str:
    if seconds < 90:
        return "a moment ago"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} minutes ago"
    if seconds < 36 * 3600:
        return f"{seconds / 3600:.0f} hours ago"
    return f"{seconds / 86400:.0f} days ago"


def drive_limit_s(scn: Scenario, max_speed: float) -> float:
    """How long a drive of ``scn`` may record before it is stopped (see ``MAX_DRIVE_S``)."""
    line = math.hypot(scn.goal.x - scn.start.x, scn.goal.y - scn.start.y)
    return max(MAX_DRIVE_S, DRIVE_LIMIT_FACTOR * line / max_speed)


def _minutes(seconds: float) -> str:
    m, sec = divmod(int(round(seconds)), 60)
    return f"{m} min" if sec == 0 else (f"{m} min {sec} s" if m else f"{sec} s")


def _within_goal(scn: Scenario, x: float, y: float) -> bool:
    """Where a drive arrives: inside the goal's tolerance, less the margin that
    keeps a stored demonstration's last pose inside it."""
    return math.hypot(x - scn.goal.x, y - scn.goal.y) <= scn.goal_tolerance - ARRIVE_MARGIN
