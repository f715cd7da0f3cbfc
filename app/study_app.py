"""The participant role: take part in a study (paper Section IV-B and its Appendix).

One :class:`StudyApp` serves every participant. Each connected browser has
a :class:`Session` in ``StudyApp._sessions`` (a :class:`SessionRegistry`,
locked on its own) and each session's state behind its own ``Session.lock``.
GUI callbacks (viser's thread pool) and the animation thread go through that
lock, and every callback checks the session's own state before it acts:
viser's ``disabled`` is only enforced in the browser, so a forged click on a
hidden or disabled control, or on a control of an earlier step, does
nothing.

The flow, one :class:`Phase` at a time::

    JOIN (type the study code) -> STEP (one step of the participant's plan
    after another: consent, questions 1-3, the stage-2 pick, the Turing
    picks, the Likert ratings) -> FINISHED (the completion code)

What a participant sees and answers is :func:`app.studies.participant_plan`
for their anonymous id (kept in the browser's localStorage, with the code
of the study they joined): the same steps, orders and paths every time, so
a reload or a dropped connection resumes at the first unanswered step
(:func:`app.studies.next_step`), without showing again the step's paths
already shown to the end, and with the answers chosen there and not yet
confirmed with Next (kept in memory while the server runs). Each answer goes to
:func:`app.studies.answer_step` the moment it is given, with the server's
time of showing the step as ``shown_at`` (a step shown again after a
reconnect is timed from then); the store adds when it was answered.

In a path step the robot drives each path of the step in the plan's order,
labelled only "the first", "the second", ...: every path, the person's
demonstration included, with the same timing (:func:`path_trajectory`: a
turn on the spot, gentle acceleration to a walking pace, braking at the
end). The studies compare the *shape* of paths; a demonstration replayed in
its recorded timing (hesitations, slowing in curves) while planned paths
run at an even pace would give the answer away. The path is drawn as it is driven. The answer
controls open once every path has been shown; any path can be watched
again. Nothing on screen or in the scene names a planner, and nothing of
other participants is ever sent.

Database writes go through one writer thread, in order.
"""

from __future__ import annotations

import enum
import re
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import viser

from app.accessible_names import focus_header, set_pressed
from app.announcer import Announcer, spoken
from app.attempt_limits import FailureWindow, JoinLimits, client_key, wait_in_words
from app.browser_ids import stored_id, stored_value
from app.scene_view import PathDrawing, RobotMarker, draw_scenario, fit_camera, needs_refit
from app.session_registry import SessionRegistry
from app.session_ticker import run_ticks
from app.studies import (
    Step,
    Study,
    StudyError,
    answer_step,
    complete,
    next_step,
    participant_plan,
    progress,
    step_paths,
)
from app.study_timing import PAUSE, Trajectory, path_trajectory
from app.wording import count_of
from planner.scenario import Scenario
from storage.store import ParticipantWithdrawnError, Store, StoreError, StudyClosedError

KEPT_STEPS = 10_000
"""How many unanswered steps' progress (paths watched, answers chosen) the server keeps for
participants who left in the middle of a step; the least recently touched goes first. Each is
well under 1 KB: bounded, a study running for weeks does not grow the server without end."""

PARTICIPANT_KEY = "ganrrt.participant"
"""localStorage key of the browser's anonymous participant id."""
STUDY_KEY = "ganrrt.study"
"""localStorage key of the code of the study this browser joined last."""
PARTICIPANT_ID_RE = re.compile(r"^p-[0-9a-f]{12}$")

ANIM_HZ = 25.0
"""Robot updates per second while a path is shown."""
ROOT = "/study"
NOT_ANSWERED = "\u2014"
"""The first entry of every answer dropdown, and the value of every answer button row: nothing chosen yet."""
CHOSEN_MARK = " \u2713"
"""Appended to the chosen button of a row: the one-tap rows show their choice on the button itself."""
COUNT_WORDS = {1: "one", 2: "two", 3: "three", 4: "four"}
PART_SUFFIX = {"stage1": ": about you"}
"""A part's title after "Part k of n" (the consent is before the parts)."""

CLOSED_TEXT = ("**This study is closed:** it takes no new participants. "
               "Thank you for your interest; you may close this page.")

WITHDRAWN_TEXT = ("**You withdrew from this study:** your answers were deleted, and nothing more is stored "
                  "from this browser's anonymous id in it. Thank you; you may close this page.")

LEFT_WORDS = {CLOSED_TEXT: "This study is closed to new participants.",
              WITHDRAWN_TEXT: "You have withdrawn; your answers are deleted."}
"""What a screen reader is told on leaving a study with such a message (app/announcer.py)."""

JOIN_TEXT = ("### Take part in a study\n\n"
             "Type the **study code** you were given (six letters and digits), then press *Join*.")

WELCOME_BACK = "**Welcome back.** You continue where you stopped; your earlier answers are kept."


# ====================================================================== sessions


class Phase(enum.Enum):
    LOADING = "loading"
    JOIN = "join"
    STEP = "step"
    FINISHED = "finished"


@dataclass
class Playback:
    """What the robot is showing: ``current`` now (started at ``start_at``), then ``queue``."""

    current: int
    queue: list[int]
    start_at: float
    """App-clock time the robot sets off (after the pause at the start)."""
    speed: float
    """Playback speed of this path (the app's ``speed`` when it was queued)."""
    replay: bool = False
    drawn: int = 0
    """Trajectory samples already added to the drawn path."""
    begun: bool = False


@dataclass
class StepGui:
    """The controls of the step on screen (all inside ``folder``)."""

    folder: viser.GuiFolderHandle
    code_text: viser.GuiTextHandle | None = None
    """The join screen's study code."""
    status_md: viser.GuiMarkdownHandle | None = None
    echo_md: viser.GuiMarkdownHandle | None = None
    answers: list[viser.GuiDropdownHandle | viser.GuiButtonGroupHandle] = field(default_factory=list)
    """A dropdown per question (its options may be long); a row of buttons per rating of a path
    (one tap each, even at the bottom of a phone's panel, where a dropdown's list would open
    below the screen). A pick has its own buttons (``pick_btns``) and no entry here."""
    options: list[list[str]] = field(default_factory=list)
    """Per answer: its options (after a dropdown's :data:`NOT_ANSWERED`), in order; a pick's at 0."""
    replay_btns: list[viser.GuiButtonHandle] = field(default_factory=list)
    pick_btns: list[viser.GuiButtonHandle] = field(default_factory=list)
    """A pick of paths (stage 2, the Turing test): one full-size button per path, a tap picks
    it (the button turns green with a check), greyed out until every path was shown."""
    next_btn: viser.GuiButtonHandle | None = None


@dataclass
class AppGui:
    """The handles that stay while the participant is in this role."""

    progress_bar: viser.GuiProgressBarHandle
    progress_md: viser.GuiMarkdownHandle
    message_md: viser.GuiMarkdownHandle
    reset_view_btn: viser.GuiButtonHandle
    leave_btn: viser.GuiButtonHandle
    id_md: viser.GuiMarkdownHandle
    """The participant's anonymous id, under every step: what they give the researcher to withdraw
    before the end (the join screen showed it once, before the consent said what it is for)."""
    announcer: Announcer
    all: list = field(default_factory=list)


@dataclass(frozen=True)
class KeptStep:
    """What the server keeps of a step not answered yet, for a reload or a dropped connection."""

    watched: frozenset[int] = frozenset()
    """The paths shown to the end."""
    chosen: dict[int, str] = field(default_factory=dict)
    """The answers chosen and not yet confirmed with Next."""
    on_map: int | None = None
    """The path on the map."""
    first_shown_at: float | None = None
    """When the step was first put on screen (its answer's ``shown_at`` is the last time)."""
    times_shown: int = 0
    """How often it was put on screen: more than once after a reload or a reconnect."""


@dataclass(repr=False)
class Session:
    """One connected participant. Every field is guarded by ``lock``."""

    client: viser.ClientHandle
    participant: str
    leave: Callable[[viser.ClientHandle], None]
    lock: threading.RLock = field(default_factory=threading.RLock)
    phase: Phase = Phase.LOADING
    closed: bool = False
    study: Study | None = None
    plan: list[Step] = field(default_factory=list)
    step: Step | None = None
    shown_at: float | None = None
    """Server time (epoch s) the step was put on screen: stored with its answer."""
    chosen: dict[int, str] = field(default_factory=dict)
    """Per answer control of the step: the option chosen (server-tracked)."""
    trajectories: list[Trajectory] = field(default_factory=list)
    watched: set[int] = field(default_factory=set)
    """Paths of this step shown to the end at least once."""
    on_map: int | None = None
    """The path drawn on the map now that nothing plays (the last one shown to its end)."""
    play: Playback | None = None
    completion_code: str | None = None
    scenario: Scenario | None = None
    fitted_aspect: float | None = None
    gui: AppGui | None = None
    step_gui: StepGui | None = None
    root: object | None = None
    marker: RobotMarker | None = None
    path: PathDrawing | None = None
    tick_failed: bool = False
    intro: str = ""
    """The new step's words for a screen reader, told with its first path's start."""

    @property
    def all_watched(self) -> bool:
        return len(self.watched) == len(self.trajectories)

    def __repr__(self) -> str:
        step = self.step.trial if self.step else None
        return f"Session(client={self.client.client_id}, participant={self.participant!r}, step={step!r})"


class StudyApp:
    """Participants join a study by its code and answer its steps."""

    role = "participant"

    def __init__(self, store: Store, *, speed: float = 1.0, anim_hz: float = ANIM_HZ,
                 clock: Callable[[], float] = time.monotonic, join_limits: JoinLimits | None = None,
                 client_key: Callable[[viser.ClientHandle], str] = client_key):
        """``speed``: how much faster than real time paths are shown (tests use > 1); a
        change of the attribute applies from the next path shown on. ``join_limits``:
        how many wrong study codes a client may type before joining is locked, counted
        per ``client_key(client)`` (its address, :mod:`app.attempt_limits`)."""
        if not speed > 0:
            raise ValueError(f"speed must be positive, got {speed!r}")
        self.store = store
        self.speed = float(speed)
        self.anim_hz = anim_hz
        self.clock = clock
        self._join_failures = FailureWindow(join_limits)
        self.client_key = client_key
        """Wrong study codes per client (a code is guessed by typing it)."""
        self._lock = threading.Lock()
        """Guards ``_camera_hooked`` and ``_kept``."""
        self._sessions: SessionRegistry[Session] = SessionRegistry()
        self._camera_hooked: set[int] = set()
        self._kept: dict[tuple[int, str, int], KeptStep] = {}
        """Per (study id, participant, step index) not answered yet (:class:`KeptStep`). A reload
        or a dropped connection shows only the other paths again, the choices made, the same map
        (none of it after a server restart: this is memory; the store holds confirmed answers and,
        for the report, when each step was first shown and how often: ``Store.note_showing``)."""
        self._writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="study-writer")
        self._stop = threading.Event()
        self._animator = threading.Thread(target=self._run, name="study-anim", daemon=True)
        self._animator.start()

    # ================================================================ lifecycle

    def attach(self, client: viser.ClientHandle, leave: Callable[[viser.ClientHandle], None]) -> None:
        """Take over ``client``'s panel and scene for a participant.

        Blocks for localStorage round trips; call it from a thread-pool
        callback, never from the event loop.
        """
        participant = self._participant_id(client)
        code = stored_value(client, STUDY_KEY)
        s = Session(client=client, participant=participant, leave=leave)
        self._sessions.add(client.client_id, s)
        with s.lock, client.atomic():
            s.gui = self._build_gui(s)
            study, who = None, self.client_key(client)
            if code and self._join_failures.retry_after(who) == 0:
                study = _study_by_code(self.store, code)
                if study is None:  # a stored code is typed by no one, but it can be forged
                    self._join_failures.fail(who)
            if study is not None:
                self._enter_study(s, study)
            else:
                self._show_join(s)

    def detach(self, client: viser.ClientHandle) -> None:
        """The client disconnected. Every answer is stored already."""
        s = self.session(client.client_id)
        if s is not None:
            with s.lock:
                s.closed = True
                s.play = None
        self._sessions.pop(client.client_id)
        with self._lock:
            self._camera_hooked.discard(client.client_id)

    def close(self) -> None:
        self._stop.set()
        self._animator.join(timeout=2.0)
        for s in self._sessions.drain():
            with s.lock:
                s.closed = True
        self._writer.shutdown(wait=True)

    def session(self, client_id: int) -> Session | None:
        return self._sessions.get(client_id)

    def sessions(self) -> list[Session]:
        return self._sessions.all()

    # ================================================================ identity and joining

    def _participant_id(self, client: viser.ClientHandle) -> str:
        """The anonymous id kept in this browser's localStorage; a new one if none."""
        return stored_id(client, PARTICIPANT_KEY, PARTICIPANT_ID_RE, "p-", 6)

    def _join(self, s: Session) -> None:
        if s.phase is not Phase.JOIN or s.step_gui is None or s.step_gui.code_text is None:
            return
        typed = s.step_gui.code_text.value
        norm = Store.normalise_study_code(typed)
        shown = norm[:12]
        if not shown:
            self._say(s, "**Type the study code first.**", "No code was typed.")
            return
        if len(norm) != Store.STUDY_CODE_LENGTH:
            # no code of another length exists, so this is no guess and not counted towards the
            # lock; also what the page gets when Join is pressed before the browser sent the whole
            # code (typed or pasted and Enter at once: the server had 'Y' of a 6-letter code)
            self._say(s, f"**A study code has {Store.STUDY_CODE_LENGTH} characters;** {shown!r} has "
                         f"{count_of(len(norm), 'character')}. "
                         "Check the code you were given and type it again.",
                      f"That code is {count_of(len(norm), 'character')} long; codes have {Store.STUDY_CODE_LENGTH}.")
            return
        who = self.client_key(s.client)
        wait = self._join_failures.retry_after(who)
        if wait > 0:
            self._say(s, f"**Too many wrong study codes.** Joining is locked; try again in {wait_in_words(wait)}.",
                      f"Locked after many wrong codes; try again in {wait_in_words(wait)}.")
            return
        study = _study_by_code(self.store, typed)
        if study is None:
            failed = self._join_failures.fail(who)
            if failed.wait > 0:
                advice = f"Too many wrong study codes: joining is locked for {wait_in_words(failed.wait)}."
            else:
                advice = "Check the code you were given and type it again."
                left = failed.left
                if left <= 3:
                    advice += f" ({left} more tr{'ies' if left != 1 else 'y'} before joining is locked for a while.)"
            self._say(s, f"**No study has the code {shown!r}.** {advice}",
                      "That code was not found; check it and type it again."
                      + (f" Locked for {wait_in_words(failed.wait)}." if failed.wait > 0 else ""))
            return
        self._enter_study(s, study)

    def _enter_study(self, s: Session, study: Study) -> None:
        """Open ``study`` for the participant: at their next step, or their completion.

        A closed study lets in only those who had started it (they may finish)."""
        if self.store.withdrawal(study.id, s.participant) is not None:
            self._leave_study(s, WITHDRAWN_TEXT)  # (ganrrt study withdraw, or the Studies tab)
            return
        rec = self.store.study(study.id)
        if (rec is None or rec["closed_at"] is not None) \
                and self.store.study_participant(study.id, s.participant) is None:
            self._leave_study(s, CLOSED_TEXT)
            return
        s.study = study
        s.plan = participant_plan(study, s.participant)
        s.client.local_storage.set_item(STUDY_KEY, study.code)
        state = progress(self.store, study, s.participant)
        if state["completed"]:
            s.completion_code = state["completion_code"]
            self._show_finished(s, already=True)
            return
        step = next_step(self.store, study, s.participant)
        if step is None:  # every step answered, the completion itself never happened
            self._finish(s)
            return
        self._show_step(s, step, welcome=step.index > 0)
        if step.index > 0:
            self._say(s, WELCOME_BACK)  # (told with the step's words: two announcements, the second cut the first)

    def _leave_study(self, s: Session, message: str = "") -> None:
        """Back to the join screen, saying ``message``; a reload does not enter the study again."""
        s.client.local_storage.remove_item(STUDY_KEY)
        self._show_join(s)
        if message:
            self._say(s, message, LEFT_WORDS.get(message, "Back at the start screen."))

    def _decline(self, s: Session, index: int) -> None:
        if self._on_step(s, index, "consent"):
            self._leave_study(s, "You chose not to take part, so nothing was stored. Thank you; you may close "
                                 "this page.")

    def _join_another(self, s: Session) -> None:
        if s.phase is Phase.FINISHED:
            self._leave_study(s)

    # ================================================================ answering

    def _on_step(self, s: Session, index: int, *kinds: str) -> bool:
        """Whether a control built for step ``index`` may act now."""
        return (s.phase is Phase.STEP and s.step is not None and s.step.index == index
                and (not kinds or s.step.kind in kinds))

    def _consent(self, s: Session, index: int) -> None:
        if self._on_step(s, index, "consent"):
            self._store_answer(s, True)

    def _choose(self, s: Session, index: int, slot: int) -> None:
        """A question's dropdown or a rating row changed: keep the choice if it is one, else
        put the control back (a pick has its own buttons: :meth:`_pick`)."""
        if not self._on_step(s, index, "choice", "rate") or slot >= len(s.step_gui.answers):
            return
        handle, options = s.step_gui.answers[slot], s.step_gui.options[slot]
        value = handle.value
        row = isinstance(handle, viser.GuiButtonGroupHandle)
        if row and isinstance(value, str) and value.endswith(CHOSEN_MARK):
            value = value[:-len(CHOSEN_MARK)]  # the chosen button tapped again
        if value in options and (s.step.kind == "choice" or s.all_watched):
            s.chosen[slot] = value
        else:
            # Not offered (forged) or too early (the paths are still being
            # shown): undo it in the browser; the set fires no client callback.
            s.chosen.pop(slot, None)
            if not row:
                handle.value = NOT_ANSWERED
        if row:
            self._mark_row(s.step_gui, slot, s.chosen.get(slot))
            if slot in s.chosen:  # the row's ✓ is all that showed it (read as "check mark")
                s.gui.announcer.say(f"The {s.step.labels[slot]} rated {s.chosen[slot]}.")
        self._remember(s)
        self._show_choice(s)
        self._welcomed(s)

    def _pick(self, s: Session, index: int, k: int) -> None:
        """A pick button tapped: that path is the answer (until another is tapped)."""
        if not self._on_step(s, index, "pick") or not 0 <= k < len(s.step_gui.pick_btns):
            return
        if not s.all_watched:  # a forged tap: the buttons are greyed out until then
            return
        s.chosen[0] = s.step_gui.options[0][k]
        self._mark_pick(s.step_gui, k)
        self._tell_pressed(s)
        s.gui.announcer.say(f"Chosen: the {s.step.labels[k]}.")  # its green was all that showed it
        self._remember(s)
        self._show_choice(s)
        self._welcomed(s)

    def _welcomed(self, s: Session) -> None:
        """The welcome back goes with the first answer given after it (it stayed the whole step)."""
        if s.gui is not None and s.gui.message_md.content == WELCOME_BACK:
            self._say(s, "")

    @staticmethod
    def _tell_pressed(s: Session) -> None:
        """The pick buttons' state for a screen reader (``aria-pressed``; their green and check
        icon said nothing); none where the step has no pick."""
        g = s.step_gui
        options = g.options[0] if g is not None and g.pick_btns else []
        set_pressed(s.client, {o: s.chosen.get(0) == o for o in options})

    @staticmethod
    def _mark_pick(g: StepGui, k: int) -> None:
        for i, btn in enumerate(g.pick_btns):
            colour, icon = ("green", viser.Icon.CHECK) if i == k else (None, None)
            if btn.color != colour or btn.icon != icon:
                btn.color, btn.icon = colour, icon

    @staticmethod
    def _mark_row(g: StepGui, slot: int, chosen: str | None) -> None:
        # A row's value is the button last tapped: back to none, so the
        # server's state is what is chosen; the mark shows the choice.
        handle = g.answers[slot]
        handle.value = NOT_ANSWERED
        marked = tuple(o + CHOSEN_MARK if chosen == o else o for o in g.options[slot])
        if tuple(handle.options) != marked:
            handle.options = marked

    def _next(self, s: Session, index: int) -> None:
        if not self._on_step(s, index, "choice", "pick", "rate"):
            return
        answer = self._answer_value(s)
        if answer is None:
            first = s.step.kind == "choice" or s.all_watched
            self._say(s, "**Answer the question first.**" if first else "**Watch every way of moving first.**",
                      "An answer is needed before going on." if first else "Every path must be shown first.")
            return
        self._store_answer(s, answer)

    def _answer_value(self, s: Session):
        """The step's answer as :func:`app.studies.answer_step` takes it, or None while incomplete."""
        step, g = s.step, s.step_gui
        if step.kind != "choice" and not s.all_watched:
            return None
        picks = [s.chosen.get(k) for k in range(len(g.options))]
        if any(p is None for p in picks):
            return None
        if step.kind == "choice":
            return step.shown[g.options[0].index(picks[0])]
        if step.kind == "pick":
            return g.options[0].index(picks[0]) + 1
        return [g.options[k].index(p) + 1 for k, p in enumerate(picks)]

    def _kept_key(self, s: Session) -> tuple[int, str, int]:
        return s.study.id, s.participant, s.step.index

    def _remember(self, s: Session) -> None:
        """Keep what the step's page holds now: the paths watched, the choices, the map."""
        self._keep(s, lambda old: replace(old, watched=frozenset(s.watched), chosen=dict(s.chosen),
                                          on_map=s.on_map))

    def _keep(self, s: Session, change) -> KeptStep:
        key = self._kept_key(s)
        with self._lock:
            # to the end: the entries are kept in the order last touched
            kept = change(self._kept.pop(key, None) or KeptStep(first_shown_at=s.shown_at))
            self._kept[key] = kept
            while len(self._kept) > KEPT_STEPS:  # participants who left mid-step and never came back
                del self._kept[next(iter(self._kept))]
        return kept

    def _note_showing(self, study_id: int, participant: str, stage: str, trial: str, at: float) -> None:
        try:
            self.store.note_showing(study_id, participant, stage, trial, at)
        except StoreError:
            pass  # a server stopping (its store closed): the answer keeps what memory holds

    def _store_answer(self, s: Session, answer) -> None:
        step = s.step
        with self._lock:
            kept = self._kept.pop(self._kept_key(s), None)
        first, times = (kept.first_shown_at, kept.times_shown) if kept is not None else (s.shown_at, 1)
        fut = self._writer.submit(answer_step, self.store, s.study, s.participant, step.trial, answer,
                                  shown_at=s.shown_at, first_shown_at=first, times_shown=max(1, times))
        try:
            fut.result()
        except StudyClosedError:
            self._leave_study(s, CLOSED_TEXT)  # closed between showing the consent and agreeing to it
            return
        except (StudyError, StoreError) as e:
            if isinstance(e, ParticipantWithdrawnError) \
                    or self.store.withdrawal(s.study.id, s.participant) is not None:
                # also for a page open on a question then: their answers are gone, so it is "out of order" too
                self._leave_study(s, WITHDRAWN_TEXT)
                return
            # Answered meanwhile in another window, or the study was completed
            # there: go on from what is stored.
            state = progress(self.store, s.study, s.participant)
            if state["completed"]:
                s.completion_code = state["completion_code"]
                self._show_finished(s, already=True)
                return
            pending = next_step(self.store, s.study, s.participant)
            if pending is None:
                self._finish(s)
                return
            if pending.index != step.index:
                self._show_step(s, pending)
                self._say(s, "**That question was answered already** (perhaps in another window); "
                             "the answer given first stands. Here is the next one.",
                          "Answered before, in another window; on to the next question.")
            else:
                self._say(s, f"**Your answer could not be stored:** {e}", "Your answer was not saved.")
            return
        pending = next_step(self.store, s.study, s.participant)
        if pending is None:
            self._finish(s)
        else:
            self._show_step(s, pending)

    def _finish(self, s: Session) -> None:
        try:
            s.completion_code = self._writer.submit(complete, self.store, s.study, s.participant).result()
            already = False
        except (StudyError, StoreError):
            state = progress(self.store, s.study, s.participant)
            if not state["completed"]:
                raise
            s.completion_code, already = state["completion_code"], True
        self._show_finished(s, already=already)

    # ================================================================ screens

    def _clear_step(self, s: Session) -> None:
        s.play = None
        s.step = None
        s.chosen = {}
        s.trajectories = []
        s.watched = set()
        s.on_map = None
        if s.step_gui is not None:
            s.step_gui.folder.remove()
            s.step_gui = None
        self._say(s, "")

    def _show_join(self, s: Session) -> None:
        self._clear_step(s)
        self._clear_scene(s)
        s.study, s.plan, s.completion_code = None, [], None
        s.phase = Phase.JOIN
        self._show_progress(s)
        gui = s.client.gui
        with gui.add_folder("Join a study", order=10) as folder:
            gui.add_markdown(JOIN_TEXT)
            with gui.add_form(None) as form:  # Enter in the code's field joins (it did nothing)
                code = gui.add_text("Study code", "")
                join = gui.add_button("Join", icon=viser.Icon.LOGIN)
            gui.add_markdown(f"Your answers are stored under the anonymous id **{s.participant}**, which this "
                             "browser keeps so that you can continue later. Nothing else about you is recorded.")
        s.step_gui = StepGui(folder=folder, code_text=code)
        self._on(join, self._join)
        form.on_submit(lambda e: self._with_session(e.client_id, self._join))

    def _show_finished(self, s: Session, *, already: bool) -> None:
        self._clear_step(s)
        self._clear_scene(s)
        s.phase = Phase.FINISHED
        self._show_progress(s)
        gui = s.client.gui
        code = s.completion_code or ""
        if already:
            # also what a participant sees whose Finish the server stored just before it restarted
            # (a QA pass): "already" read as a second attempt of theirs
            text = (f"### You have completed this study\n\nYour completion code is:\n\n## {code}\n\n"
                    "Each participant takes part once, so no further answers are taken. You may close this page.")
        else:
            text = ("### Thank you!\n\nYou have completed the study. Your completion code is:\n\n"
                    f"## {code}\n\nWrite it down or copy it now, if you were asked for it. "
                    "You may close this page.")
        # told, letter by letter (as a word it is read as one), since the page's words change unannounced
        spelled = " ".join(code)
        s.gui.announcer.say(f"You have completed this study; it takes each participant once. The completion code: {spelled}."
                            if already else f"Study complete. The completion code: {spelled}.")
        with gui.add_folder("Done", order=10) as folder:
            gui.add_markdown(text)
            another = gui.add_button("Join another study", icon=viser.Icon.LOGIN)
        s.step_gui = StepGui(folder=folder)
        self._on(another, self._join_another)

    def _show_step(self, s: Session, step: Step, welcome: bool = False) -> None:
        self._clear_step(s)
        s.phase = Phase.STEP
        s.step = step
        s.shown_at = time.time()
        self._show_progress(s)
        # a new question is told with its words (the page's change was silent: a QA pass); a step
        # with paths tells it with its first path's start (_show_status), one announcement
        s.intro = ("Welcome back. " if welcome else "") + (
            "You have joined the study. Please read the consent below." if step.kind == "consent" else
            f"Next question, {step.index} of {len(s.plan) - 1}: {spoken(step.text)}")
        if step.kind not in ("pick", "rate"):
            s.gui.announcer.say(s.intro)
            s.intro = ""
        if step.kind in ("pick", "rate"):
            self._show_scenario(s, step)
        else:
            self._clear_scene(s)
        kept = self._keep(s, lambda old: replace(old, times_shown=old.times_shown + 1))
        # and in the store, where the answer finds them after a restart of the server (a QA pass)
        self._writer.submit(self._note_showing, s.study.id, s.participant, step.stage, step.trial, s.shown_at)
        watched, chosen, on_map = kept.watched, kept.chosen, kept.on_map
        if step.kind in ("pick", "rate"):
            s.watched = set(watched)
            if s.all_watched and on_map is not None:  # nothing plays: the map as it was left
                s.on_map = on_map
                poses = s.trajectories[on_map].poses
                s.path.set(poses[:, :2])
                s.marker.set_pose(s.client, poses[-1])
        gui = s.client.gui
        title = self._title(s, step)
        with gui.add_folder(title, order=10) as folder:
            g = StepGui(folder=folder)
            if step.kind == "consent":
                gui.add_markdown(step.text)
                agree = gui.add_button(step.labels[0], icon=viser.Icon.CHECK, color="green")
                decline = gui.add_button("No, I do not want to take part", icon=viser.Icon.X)
                self._on(agree, self._consent, step.index)
                self._on(decline, self._decline, step.index)
            elif step.kind == "choice":
                gui.add_markdown(f"**{step.text}**")
                self._add_answer(s, g, "Your answer", list(step.labels), step.index)
            else:
                self._build_path_step(s, g, step)
            if step.kind != "consent":
                g.echo_md = gui.add_markdown("")
                g.next_btn = gui.add_button("Finish" if step.index == len(s.plan) - 1 else "Next",
                                            icon=viser.Icon.ARROW_RIGHT, color="green", disabled=True)
                self._on(g.next_btn, self._next, step.index)
        s.step_gui = g
        for slot, value in chosen.items():  # chosen before a reload, not confirmed yet
            if slot < len(g.options) and value in g.options[slot]:
                s.chosen[slot] = value
                if g.pick_btns:
                    self._mark_pick(g, g.options[slot].index(value))
                elif isinstance(g.answers[slot], viser.GuiButtonGroupHandle):
                    self._mark_row(g, slot, value)
                else:
                    g.answers[slot].value = value
        self._tell_pressed(s)
        focus_header(s.client, title)  # the answered step's Next went with it: the keyboard goes on here
        if step.kind in ("pick", "rate"):
            unseen = [k for k in range(len(s.trajectories)) if k not in s.watched]
            if unseen:
                self._play(s, unseen, replay=False)
            else:
                self._show_status(s)
        self._show_choice(s)

    def _build_path_step(self, s: Session, g: StepGui, step: Step) -> None:
        gui = s.client.gui
        gui.add_markdown(f"**{step.text}**")
        if step.kind == "rate":
            scale = s.study.questions[step.question]["scale"]
            gui.add_markdown("  \n".join(f"{v}: {text}" for v, text in scale))
        g.status_md = gui.add_markdown("")
        for k, label in enumerate(step.labels):
            btn = gui.add_button(f"Watch the {label} again", icon=viser.Icon.PLAYER_PLAY, disabled=True)
            self._on(btn, self._replay, step.index, k)
            g.replay_btns.append(btn)
        if step.kind == "pick":
            gui.add_markdown("**Your answer:**")
            g.options.append([f"The {label}" for label in step.labels])
            for k, option in enumerate(g.options[0]):
                btn = gui.add_button(option, disabled=not s.all_watched)
                self._on(btn, self._pick, step.index, k)
                g.pick_btns.append(btn)
        else:
            scale = s.study.questions[step.question]["scale"]
            for label in step.labels:
                self._add_answer_row(s, g, f"The {label}", [str(v) for v, _text in scale], step.index)

    def _add_answer(self, s: Session, g: StepGui, label: str, options: list[str], index: int) -> None:
        """A dropdown (a question's answers, which can be long)."""
        slot = len(g.answers)
        dd = s.client.gui.add_dropdown(label, [NOT_ANSWERED, *options], initial_value=NOT_ANSWERED)
        dd.on_update(lambda e: self._with_session(e.client_id, self._choose, index, slot))
        g.answers.append(dd)
        g.options.append(options)

    def _add_answer_row(self, s: Session, g: StepGui, label: str, options: list[str], index: int) -> None:
        """A row of buttons, one tap per answer; shown once every path was (viser's button
        rows cannot be greyed out)."""
        slot = len(g.answers)
        row = s.client.gui.add_button_group(label, options, visible=s.all_watched)
        row.value = NOT_ANSWERED  # viser starts a row at its first option; nothing is tapped yet
        row.on_click(lambda e: self._with_session(e.client_id, self._choose, index, slot))
        g.answers.append(row)
        g.options.append(options)

    def _title(self, s: Session, step: Step) -> str:
        if step.stage == "consent":
            return "Before you start"
        # the parts this study has: one without a Turing or a Likert stage went from "Part 2 of 4"
        # to "Part 4 of 4"
        parts = list(dict.fromkeys(x.stage for x in s.plan if x.stage != "consent"))
        title = f"Part {parts.index(step.stage) + 1} of {len(parts)}{PART_SUFFIX.get(step.stage, '')}"
        if step.stage in ("stage3", "stage4"):
            same = [x for x in s.plan if x.stage == step.stage]
            k = next(i for i, x in enumerate(same) if x.index == step.index)
            title += f": room {k + 1} of {len(same)}"
        return title

    def _show_progress(self, s: Session) -> None:
        g = s.gui
        # The consent (step 0) is not a question: no progress on it, and the questions count from 1
        # after it, as the parts do ("Part 1 of 4").
        questions = len(s.plan) - 1
        on_question = s.phase is Phase.STEP and s.step is not None and s.step.kind != "consent"
        if on_question:
            g.progress_bar.value = 100.0 * (s.step.index - 1) / questions
            g.progress_md.content = f"Question {s.step.index} of {questions}"
        elif s.phase is Phase.FINISHED:
            g.progress_bar.value = 100.0
            g.progress_md.content = "Finished"
        g.progress_bar.visible = g.progress_md.visible = on_question or s.phase is Phase.FINISHED
        g.reset_view_btn.visible = s.phase is Phase.STEP and s.step is not None \
            and s.step.kind in ("pick", "rate")
        g.id_md.visible = s.phase is Phase.STEP

    def _show_choice(self, s: Session) -> None:
        """Echo the chosen answers in full, and open "Next" once the answer is complete."""
        g, step = s.step_gui, s.step
        if g is None or step is None or g.next_btn is None:
            return
        open_ = step.kind == "choice" or s.all_watched
        for h in [*g.replay_btns, *g.pick_btns]:
            if h.disabled != (not open_):
                h.disabled = not open_
        for h in g.answers:
            if isinstance(h, viser.GuiButtonGroupHandle) and h.visible != open_:
                h.visible = open_
        if step.kind == "rate":
            scale = dict(s.study.questions[step.question]["scale"])
            lines = [f"The {label}: **{s.chosen[k]}: {scale[int(s.chosen[k])]}**" if k in s.chosen
                     else f"The {label}: *not rated yet*" for k, label in enumerate(step.labels)]
            text = "  \n".join(lines) if open_ else ""
        elif 0 in s.chosen:
            text = f"Your answer: **{s.chosen[0]}**"
        else:
            text = "*Not answered yet.*" if open_ else ""
        if g.echo_md.content != text:
            g.echo_md.content = text
        ready = self._answer_value(s) is not None
        if g.next_btn.disabled == ready:
            g.next_btn.disabled = not ready

    def _say(self, s: Session, text: str, said: str = "") -> None:
        """Show ``text`` above the step; tell a screen reader ``said`` (short words of its own:
        app/announcer.py), where it is news to one (a wrong code was shown and not told: a QA pass)."""
        if s.gui is not None:
            s.gui.message_md.content = text
            s.gui.message_md.visible = bool(text)
            if said:
                s.gui.announcer.say(said)

    # ================================================================ scene and playback

    def _show_scenario(self, s: Session, step: Step) -> None:
        scn = self.store.scenario(step.scenario)
        if scn is None:
            raise StudyError(f"study {s.study.code}: scenario {step.scenario!r} is missing from the store")
        paths = step_paths(self.store, s.study, step)
        # one timing model for every path, so only the path's shape can tell them apart
        s.trajectories = [path_trajectory(p.xy, scn.start.yaw) for p in paths]
        if s.scenario is None or s.scenario.id != scn.id:
            self._clear_scene(s)
            scene = s.client.scene
            s.scenario = scn
            s.root = scene.add_frame(ROOT, show_axes=False)
            draw_scenario(scene, scn, ROOT)
            s.marker = RobotMarker(scene, f"{ROOT}/robot", (scn.start.x, scn.start.y, scn.start.yaw))
            s.path = PathDrawing(scene, f"{ROOT}/path", every=0.1)
            s.fitted_aspect = fit_camera(s.client, scn.map.bounds)
        else:
            s.path.clear()
            s.marker.set_pose(s.client, (scn.start.x, scn.start.y, scn.start.yaw))

    def _clear_scene(self, s: Session) -> None:
        if s.root is not None:
            s.root.remove()
        s.root = s.marker = s.path = s.scenario = None

    def _play(self, s: Session, order: list[int], *, replay: bool) -> None:
        s.play = Playback(current=order[0], queue=order[1:], start_at=self.clock() + PAUSE / self.speed,
                          speed=self.speed, replay=replay)
        self._to_start(s)
        self._show_status(s)

    def _replay(self, s: Session, index: int, k: int) -> None:
        if self._on_step(s, index, "pick", "rate") and s.all_watched and 0 <= k < len(s.trajectories):
            self._play(s, [k], replay=True)

    def _to_start(self, s: Session) -> None:
        scn = s.scenario
        s.path.clear()
        s.marker.set_pose(s.client, (scn.start.x, scn.start.y, scn.start.yaw))

    def _show_status(self, s: Session, ended: int | None = None) -> None:
        """The status line for the path playing (or none); ``ended``: the replay that just ended."""
        g, step = s.step_gui, s.step
        if g is None or g.status_md is None:
            return
        n = len(step.labels)
        p = s.play
        if p is None:
            both = "both" if n == 2 else f"all {COUNT_WORDS.get(n, n)}"
            text = f"You have seen {both} ways of moving. Watch any of them again, or answer below."
            if s.on_map is not None:
                text += f" The map shows **the {step.labels[s.on_map]}**."
        else:
            label = step.labels[p.current]
            if p.replay:
                text = f"Showing **the {label}** again."
            elif not p.begun:
                text = f"Get ready: **the {label}** of {COUNT_WORDS.get(n, n)} ways of moving starts now."
            else:
                text = f"Now showing: **the {label}** of {COUNT_WORDS.get(n, n)} ways of moving."
            if not s.all_watched and not p.replay:
                # why the answers and replays are greyed out until then
                text += " You can replay and answer once all of them have been shown."
        if g.status_md.content != text:
            g.status_md.content = text
        said = self._news(step, p, n, ended)
        if said:
            s.gui.announcer.say(f"{s.intro} {said}".strip())  # a path starting, answering open: told
            s.intro = ""

    @staticmethod
    def _news(step: Step, p, n: int, ended: int | None = None) -> str:
        """What a screen reader is told of the status line (app/announcer.py): a path starts, a
        replay ends, or all have been shown; not the line's own words, which stay on the page."""
        count = "both" if n == 2 else f"all {COUNT_WORDS.get(n, n)}"
        if p is None and ended is not None:  # (it was told as "all shown" again)
            return f"The {step.labels[ended]} has ended: watch any again, or answer."
        if p is None:
            return f"{count.capitalize()} shown: watch any again, or answer."
        label = step.labels[p.current]
        if p.replay:
            return f"The {label} again."
        return f"The {label} of {COUNT_WORDS.get(n, n)} starts." if not p.begun else ""

    def _run(self) -> None:
        run_ticks(self._stop, self.clock, self.anim_hz, self.sessions, self._tick, "study")

    def _tick(self, s: Session, now: float) -> None:
        p = s.play
        if p is None or now < p.start_at or s.marker is None:
            return
        if not p.begun:
            # Off it goes: from the start, the previous path wiped.
            p.begun = True
            self._to_start(s)
            self._show_status(s)
        traj = s.trajectories[p.current]
        t = (now - p.start_at) * p.speed
        k = traj.samples_until(t)
        for xy in traj.poses[p.drawn:k, :2]:
            s.path.add(xy)
        p.drawn = max(p.drawn, k)
        pose = traj.pose_at(t)
        s.path.add(pose[:2])
        s.marker.set_pose(s.client, pose)
        if t >= traj.duration:
            s.path.flush(force=True)
            s.watched.add(p.current)
            s.on_map = p.current
            self._remember(s)
            if p.queue:
                s.play = Playback(current=p.queue[0], queue=p.queue[1:], start_at=now + PAUSE / self.speed,
                                  speed=self.speed, replay=p.replay)
                # The finished path stays on screen through the pause.
            else:
                s.play = None
                self._show_choice(s)
            self._show_status(s, ended=p.current if p.replay and s.play is None else None)
        else:
            s.path.flush(now)
        s.client.flush()

    # ================================================================ GUI plumbing

    def _with_session(self, client_id: int | None, fn, *args) -> None:
        """Run ``fn(session, *args)`` under the session's lock, if it is still live."""
        s = self.session(client_id) if client_id is not None else None
        if s is None:
            return
        with s.lock:
            if not s.closed:
                # atomic: nothing reaches the browser before the callbacks of
                # the controls it shows are registered (a quick click would be lost).
                with s.client.atomic():
                    fn(s, *args)

    def _on(self, handle, fn, *args) -> None:
        handle.on_click(lambda e: self._with_session(e.client_id, fn, *args))

    def _build_gui(self, s: Session) -> AppGui:
        gui = s.client.gui
        bar = gui.add_progress_bar(0.0, visible=False, order=1)
        progress_md = gui.add_markdown("", visible=False, order=2)
        message_md = gui.add_markdown("", visible=False, order=5)
        reset_view = gui.add_button("Reset view", icon=viser.Icon.FOCUS_CENTERED, visible=False, order=90)
        id_md = gui.add_markdown(f"Your anonymous id: **{s.participant}** (to stop and have your answers deleted, "
                                 "give it to the researcher)", visible=False, order=95)
        leave = gui.add_button("Back to the start screen", icon=viser.Icon.LOGOUT, order=100,
                               hint="Your answers so far are kept; choose the study again to continue")
        g = AppGui(progress_bar=bar, progress_md=progress_md, message_md=message_md, reset_view_btn=reset_view,
                   leave_btn=leave, id_md=id_md, announcer=Announcer(s.client),
                   all=[bar, progress_md, message_md, reset_view, id_md, leave])
        self._on(reset_view, self._reset_view)
        self._on(leave, self._leave)
        cid = s.client.client_id
        with self._lock:
            # viser cannot unregister a camera callback: once per client.
            first = cid not in self._camera_hooked
            self._camera_hooked.add(cid)
        if first:
            s.client.camera.on_update(lambda _cam: self._with_session(cid, self._camera_moved))
        return g

    def _reset_view(self, s: Session) -> None:
        if s.scenario is not None:
            s.fitted_aspect = fit_camera(s.client, s.scenario.map.bounds)

    def _camera_moved(self, s: Session) -> None:
        if s.scenario is not None and needs_refit(s.client, s.fitted_aspect):
            self._reset_view(s)

    def _leave(self, s: Session) -> None:
        """Back to the start screen; the study code stays, so choosing the role again resumes."""
        s.closed = True
        s.play = None
        self._sessions.pop(s.client.client_id)
        self._clear_scene(s)
        if s.step_gui is not None:
            s.step_gui.folder.remove()
        for h in s.gui.all:
            h.remove()
        s.leave(s.client)


def _study_by_code(store: Store, code) -> Study | None:
    """The study whose join code is ``code`` (any case, dashes and spaces ignored).

    Only by code, never by id: ``Store.study`` also takes an id, and an id
    is guessable where a code is not. A code of digits only (possible, the
    alphabet has 2-9) would be read as an id there, so such a code is looked
    for among the studies' codes.
    """
    if not isinstance(code, str):
        return None
    norm = Store.normalise_study_code(code)
    if len(norm) != Store.STUDY_CODE_LENGTH or any(ch not in Store.STUDY_CODE_ALPHABET for ch in norm):
        return None
    if norm.isdigit():
        rec = next((r for r in store.studies() if r["code"] == norm), None)
    else:
        rec = store.study(norm)
    if rec is None or rec["code"] != norm:
        return None
    return Study.from_record(rec)
