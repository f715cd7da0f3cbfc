"""The researcher role: data, retraining, evaluation, planner comparison, scenario editor, studies.

One :class:`ResearcherApp` serves every researcher's browser. Choosing
"Researcher" on the first screen shows only a sign-in form; the page itself
(six tabs) is built for that browser after the passphrase is accepted and
removed again when the session ends, so volunteers and participants are
never sent a researcher control or anyone's data.

Access control lives on the server, not in the browser:

* the passphrase is checked against the store's salted scrypt hash by
  :class:`app.researcher_auth.SignInGate`, with per-client and overall rate
  limits and every attempt logged;
* every researcher action goes through :meth:`ResearcherApp._act`, which
  runs it only for a client whose session is signed in and has not been idle
  for ``idle_timeout`` seconds; anything else is refused, counted in
  :attr:`ResearcherApp.refused` and, if the client still shows the page, the
  page is taken down;
* a housekeeping thread ends idle sessions (the page is replaced by the
  sign-in form with a note) within about a second;
* a reload, or a second tab of the same browser, continues a session that is
  still good without the passphrase (:class:`app.researcher_auth.ResumeTokens`:
  a random token in localStorage, dropped at sign-out, when idle, at a server
  restart and when the passphrase is set again).

Each connected browser has a :class:`Session` in ``_sessions`` (a
:class:`SessionRegistry`, locked on its own); a session's own state is behind
``Session.lock``. Work that
takes time (planning, exporting, creating a study, rendering charts) runs on
a small worker pool, never on viser's callback threads; training and evaluation run in a
process of their own (:mod:`app.researcher_training`, :mod:`app.researcher_evaluation`). One thread animates
robots at 20 Hz and does the housekeeping once a second.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import viser

from app.attempt_limits import client_key
from app.browser_ids import stored_value
from app.daemon_pool import DaemonPool
from app.markdown_guard import text as markdown_text
from app.researcher_auth import ResumeTokens, SignInGate, SignInLimits
from app.researcher_scene import ROOT, Animation, fit_view
from app.scene_view import needs_refit
from app.session_registry import SessionRegistry
from app.study_creations import StudyCreations
from storage.store import Store, StoreError

IDLE_TIMEOUT = 15 * 60.0
"""A researcher session ends after this many seconds without a researcher action."""
TICK_HZ = 20.0
HOUSEKEEPING_EVERY = 1.0
NAME_MAX = 64
TAB_LABELS = {"data": "Data", "training": "Retraining", "evaluation": "Evaluation", "compare": "Compare",
              "editor": "Editor", "studies": "Studies"}
TOKEN_KEY = "ganrrt.researcher"
"""localStorage key of the browser's resume token (app.researcher_auth.ResumeTokens)."""

# The sign-in form's passphrase field: viser has no password input, so the
# field's <input> is masked in the browser (cosmetic: the check itself is on
# the server). The script waits for React to render the field; React drops
# an attribute it does not manage when it re-renders the input, so a
# MutationObserver puts type=password back, and the text is also hidden by
# CSS where type is briefly lost.
_MASK_JS = """
(function () {
  const uuid = %r;
  let tries = 0;
  function mask(input) {
    if (input.type !== 'password') input.type = 'password';
    input.autocomplete = 'off';
    input.style.setProperty('-webkit-text-security', 'disc');
  }
  const timer = setInterval(function () {
    tries += 1;
    const label = document.querySelector('label[for="' + uuid + '"]');
    if (label) {
      let el = label;
      for (let k = 0; k < 6 && el; k++, el = el.parentElement) {
        const input = el.querySelector('input');
        if (input) {
          mask(input);
          new MutationObserver(function () { mask(input); })
            .observe(input, {attributes: true, attributeFilter: ['type', 'style']});
          clearInterval(timer);
          return;
        }
      }
    }
    if (tries > 100) clearInterval(timer);
  }, 100);
})();
"""


@dataclass
class SignInGui:
    status_md: viser.GuiMarkdownHandle
    name: viser.GuiTextHandle
    passphrase: viser.GuiTextHandle
    sign_in: viser.GuiButtonHandle
    all: list


@dataclass
class Page:
    header_md: viser.GuiMarkdownHandle
    map_md: viser.GuiMarkdownHandle
    """What the map shows, and which tab drew it: viser does not tell the server when a tab is
    switched (and a tab can be dragged out beside another), so the map keeps what the tab used last
    drew, and this line says so."""
    tab_group: viser.GuiTabGroupHandle
    all: list
    tabs: dict = field(default_factory=dict)


@dataclass(repr=False)
class Session:
    """One browser on the researcher role. Every field is guarded by ``lock``."""

    client: viser.ClientHandle
    leave: Callable[[viser.ClientHandle], None]
    lock: threading.RLock = field(default_factory=threading.RLock)
    closed: bool = False
    researcher: str | None = None
    """The name given at sign-in, while signed in."""
    last_active: float = 0.0
    token: str | None = None
    """The digest of this session's resume token, while signed in."""
    sign_in: SignInGui | None = None
    page: Page | None = None
    scene_owner: str | None = None
    """Which tab draws the scene now ('data', 'compare', 'editor')."""
    anim: Animation | None = None
    click_cb: Callable | None = None
    generation: int = 0
    """Bumped whenever a session ends, so late background results are dropped."""
    fitted: tuple[tuple[float, float, float, float], float] | None = None
    """(map bounds, canvas aspect) the view was last framed for: refit when the canvas changes shape."""

    @property
    def signed_in(self) -> bool:
        return self.researcher is not None and self.page is not None

    def tab(self, name: str):
        return self.page.tabs.get(name) if self.page is not None else None

    def __repr__(self) -> str:
        return f"Session(client={self.client.client_id}, researcher={self.researcher!r})"


class ResearcherApp:
    """The researcher's page (see the module docstring)."""

    role = "researcher"

    def __init__(self, store: Store, *, idle_timeout: float = IDLE_TIMEOUT, limits: SignInLimits | None = None,
                 client_key: Callable[[viser.ClientHandle], str] = client_key, train_workers: int | None = None,
                 housekeeping_every: float = HOUSEKEEPING_EVERY, clock: Callable[[], float] = time.monotonic,
                 volunteer_scenarios: Sequence[str] | None = None):
        from app.researcher_evaluation import EvaluationMonitor
        from app.researcher_training import TrainingMonitor

        self.store = store
        self.volunteer_scenarios = list(volunteer_scenarios) if volunteer_scenarios else None
        """The patterns of the scenarios this server's volunteers drive (``--volunteer-scenarios``)."""
        self.idle_timeout = float(idle_timeout)
        self.gate = SignInGate(store, limits)
        self.tokens = ResumeTokens(store, idle_timeout, clock)
        self.client_key = client_key
        self.clock = clock
        self.housekeeping_every = float(housekeeping_every)
        self.refused = 0
        """Researcher messages refused because the client had no live session."""
        self._lock = threading.Lock()
        """Guards ``refused`` and ``_camera_hooked``."""
        self._camera_hooked: set[int] = set()
        self._sessions: SessionRegistry[Session] = SessionRegistry()
        self.work = ThreadPoolExecutor(max_workers=2, thread_name_prefix="researcher-work")
        # a study's creation plans for seconds to hours (the node budget): on the worker pool it held a
        # thread, two held both, and every page's reports, downloads and refreshes waited (a QA pass)
        # (its threads do not hold a stopping server open: app/daemon_pool.py)
        self.long_work = DaemonPool(2, "researcher-long")
        self.creations = StudyCreations()
        """The studies being created, for a page opened (or reloaded) meanwhile."""
        self.training = TrainingMonitor(store, workers=train_workers, render=self.work)
        self.evaluation = EvaluationMonitor(store, workers=train_workers)
        self._marks: dict[str, tuple] | None = None
        """The store's change marks as the pages last listed them (``_changed_lists``)."""
        self._stop = threading.Event()
        self._ticker = threading.Thread(target=self._run, name="researcher-tick", daemon=True)
        self._ticker.start()

    # ================================================================ lifecycle

    def attach(self, client: viser.ClientHandle, leave: Callable[[viser.ClientHandle], None]) -> None:
        """The sign-in form, or the page straight away for a browser whose
        session is still good (a reload; blocks for a localStorage round trip)."""
        token = stored_value(client, TOKEN_KEY)
        s = Session(client=client, leave=leave)
        self._sessions.add(client.client_id, s)
        cid = client.client_id
        with self._lock:
            # viser cannot unregister a camera callback: once per client, for every later session
            first = cid not in self._camera_hooked
            self._camera_hooked.add(cid)
        if first:
            client.camera.on_update(lambda _cam: self._with_session(cid, self._camera_moved))
        with s.lock:
            resumed = self.tokens.resume(token)
            if resumed is None:
                if token:
                    client.local_storage.remove_item(TOKEN_KEY)
                # why, in general: the server keeps no record of which (after a restart, the page
                # read like an idle timeout; a QA pass)
                n, unit = ((self.idle_timeout / 60, "minute") if self.idle_timeout >= 60
                           else (self.idle_timeout, "second"))
                idle = f"{n:g} idle {unit}{'' if n == 1 else 's'}"
                self._show_sign_in(s, "**Your researcher session has ended** (a session ends when you sign "
                                      f"out, after {idle}, when the server restarts or when the "
                                      "passphrase is set again). Sign in again to continue." if token else "")
                return
            s.researcher, s.token = resumed
            s.last_active = self.clock()
            # in the sign-in log too: who got the page, from where, when (no passphrase was checked)
            self.store.record_researcher_attempt(self.client_key(client), "resumed", s.researcher)
            self._open_page(s)

    def detach(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._camera_hooked.discard(client.client_id)
        s = self._sessions.pop(client.client_id)
        if s is None:
            return
        with s.lock:
            s.closed = True
            s.generation += 1
            s.anim = None
            self._close_tabs(s)

    def close(self) -> None:
        """Stop the threads. A training process started from the page keeps running."""
        self._stop.set()
        self._ticker.join(timeout=2.0)
        for s in self._sessions.drain():
            with s.lock:
                s.closed = True
                s.generation += 1
                self._close_tabs(s)
        self.work.shutdown(wait=True, cancel_futures=True)
        self.creations.close()  # each ends after the path it plans, or with the process
        self.long_work.shutdown()
        self.training.close()
        self.evaluation.close()

    def session(self, client_id: int | None) -> Session | None:
        return self._sessions.get(client_id)

    def sessions(self) -> list[Session]:
        return self._sessions.all()

    # ================================================================ the gate

    def _why_ended(self, s: Session, now: float | None = None) -> str | None:
        """None while signed in, not idle for longer than the timeout, and under the passphrase it
        signed in with; else why the session ended."""
        now = self.clock() if now is None else now
        if not s.signed_in:
            return "not signed in"
        if now - s.last_active > self.idle_timeout:
            return "session expired"
        if self.tokens.outdated(s.token):
            return "passphrase changed"
        return None

    def _end_for(self, s: Session, why: str) -> None:
        if why == "passphrase changed":
            self._end_session(s, note="**The researcher passphrase was set again**, which ends every "
                                      "session. Sign in with the new one to continue.")
        else:
            self._end_session(s, expired=True)

    def _act(self, client_id: int | None, fn: Callable[[Session], None], what: str = "") -> None:
        """Run a researcher action ``fn(session)`` for ``client_id``, if it may act.

        Refused (and counted) when the client has no session, is not signed
        in, or has been idle too long; an idle session is ended here too,
        whatever the housekeeping thread has done so far.
        """
        if client_id is None:
            return  # a value set by the server itself, not a message from a browser
        s = self.session(client_id)
        if s is None:
            self._refuse(client_id, what, "no researcher session")
            return
        with s.lock:
            if s.closed:
                return
            now = self.clock()
            why = self._why_ended(s, now)
            if why is not None:
                self._refuse(client_id, what, why)
                if s.signed_in:
                    self._end_for(s, why)
                return
            s.last_active = now
            self.tokens.touch(s.token)
            try:
                fn(s)
            except Exception as e:
                traceback.print_exc()
                self.notify(s, "Something went wrong", f"{type(e).__name__}: {e}", color="red")

    def _refuse(self, client_id: int, what: str, why: str) -> None:
        with self._lock:
            self.refused += 1
        print(f"researcher: refused {what or 'an action'} from client {client_id}: {why}", file=sys.stderr)

    def bind(self, handle, fn: Callable[[], None], what: str | None = None) -> None:
        """``fn()`` runs through the gate when ``handle`` is clicked (buttons), changed (inputs) or
        submitted (forms: Enter in one of its text fields)."""
        label = what or getattr(handle, "label", "") or fn.__name__

        def cb(event) -> None:
            self._act(event.client_id, lambda _s: fn(), label)

        if isinstance(handle, viser.GuiUploadButtonHandle):
            handle.on_upload(cb)
        elif isinstance(handle, viser.GuiFormHandle):
            handle.on_submit(cb)
        elif isinstance(handle, (viser.GuiButtonHandle, viser.GuiButtonGroupHandle)):
            handle.on_click(cb)
        else:
            handle.on_update(cb)

    def background(self, s: Session, work: Callable[[], object], done: Callable[[object], None],
                   failed: Callable[[BaseException], None] | None = None, long: bool = False) -> None:
        """Run ``work()`` on the worker pool (``long``: the pool of work that may take minutes); then
        ``done(result)`` (or ``failed(error)``) under the session's lock, if the same session is still
        signed in."""
        generation = s.generation

        def run() -> None:
            try:
                result, error = work(), None
            except Exception as e:  # reported to the researcher below
                result, error = None, e
            with s.lock:
                if s.closed or s.generation != generation or not s.signed_in:
                    return
                try:
                    if error is None:
                        done(result)
                    elif failed is not None:
                        failed(error)
                    else:
                        traceback.print_exception(error)
                        self.notify(s, "Something went wrong", f"{type(error).__name__}: {error}", color="red")
                except Exception as e:
                    traceback.print_exc()
                    self.notify(s, "Something went wrong", f"{type(e).__name__}: {e}", color="red")

        (self.long_work if long else self.work).submit(run)

    def notify(self, s: Session, title: str, body: str, color: str = "blue", seconds: float = 8.0) -> None:
        try:
            s.client.add_notification(title, body, color=color, auto_close_seconds=seconds)
        except Exception:
            pass  # a disconnected client

    # ================================================================ signing in and out

    def _show_sign_in(self, s: Session, note: str = "") -> None:
        # atomic: the browser gets the form only once its callbacks are
        # registered, so an immediate click is never lost.
        with s.client.atomic():
            self._build_sign_in(s, note)

    def _build_sign_in(self, s: Session, note: str) -> None:
        gui = s.client.gui
        handles = [gui.add_markdown("### Researcher sign-in")]
        if not self.store.researcher_passphrase_set():
            note = ("**No researcher passphrase is set yet.** On the server, run "
                    "`ganrrt researcher set-passphrase`, then sign in here.")
        status = gui.add_markdown(note or "The researcher's tools need the researcher passphrase.")
        # a form: Enter in either field signs in, as a sign-in form does (it did nothing)
        with gui.add_form(None) as form:
            name = gui.add_text("Your name", "", hint="Recorded with what you change (e.g. who excluded a demo)")
            passphrase = gui.add_text("Passphrase", "")
            sign_in = gui.add_button("Sign in", icon=viser.Icon.LOGIN)
        back = gui.add_button("Back to the start screen", icon=viser.Icon.LOGOUT)
        handles += [status, name, passphrase, sign_in, form, back]
        s.sign_in = SignInGui(status, name, passphrase, sign_in, handles)
        # Not through the gate: these are what a client without a session may do.
        sign_in.on_click(lambda e: self._with_session(e.client_id, self._try_sign_in))
        form.on_submit(lambda e: self._with_session(e.client_id, self._try_sign_in))
        back.on_click(lambda e: self._with_session(e.client_id, self._leave))
        self._mask(s.client, passphrase)

    @staticmethod
    def _mask(client: viser.ClientHandle, text: viser.GuiTextHandle) -> None:
        try:
            from viser import _messages  # private: pinned viser==1.1.1

            client._websock_connection.queue_message(  # noqa: SLF001
                _messages.RunJavascriptMessage(source=_MASK_JS % text._impl.uuid))  # noqa: SLF001
        except Exception:
            pass  # the field then shows what is typed; the check is unaffected

    def _with_session(self, client_id: int | None, fn: Callable[[Session], None]) -> None:
        s = self.session(client_id)
        if s is None:
            return
        with s.lock:
            if not s.closed:
                fn(s)

    def _try_sign_in(self, s: Session) -> None:
        g = s.sign_in
        if g is None or s.signed_in:
            return
        name = g.name.value.strip()
        if not name or len(name) > NAME_MAX:
            # nothing was checked: what was typed as the passphrase stays in its field
            g.status_md.content = f"**Please give your name** (1-{NAME_MAX} characters); it is recorded with your changes."
            return
        passphrase = g.passphrase.value
        g.passphrase.value = ""  # not kept on the server longer than the check
        try:
            result = self.gate.attempt(self.client_key(s.client), name, passphrase)
        except StoreError as e:  # the attempt could not be recorded (a newer ganrrt upgraded the file)
            g.status_md.content = f"**You cannot sign in now:** {markdown_text(str(e))}"
            return
        if not result.ok:
            g.status_md.content = f"**{result.message}**"
            return
        for h in g.all:
            h.remove()
        s.sign_in = None
        s.researcher = name
        s.last_active = self.clock()
        token, s.token = self.tokens.issue(name)
        s.client.local_storage.set_item(TOKEN_KEY, token)
        self._open_page(s)

    def _leave(self, s: Session) -> None:
        if s.sign_in is not None:
            for h in s.sign_in.all:
                h.remove()
            s.sign_in = None
        s.leave(s.client)

    def _end_session(self, s: Session, expired: bool = False, note: str = "") -> None:
        """Take the page down and show the sign-in form again; a reload no longer resumes."""
        s.researcher = None
        self.tokens.revoke(s.token)
        s.token = None
        s.client.local_storage.remove_item(TOKEN_KEY)
        s.generation += 1
        s.anim = None
        self._close_tabs(s)
        if s.page is not None:
            for h in s.page.all:
                h.remove()
            s.page = None
        if s.click_cb is not None:
            s.client.scene.remove_click_callback(s.click_cb)
            s.click_cb = None
        s.client.scene.remove_by_name(ROOT)
        s.scene_owner = None
        if expired:
            minutes = self.idle_timeout / 60
            note = (f"**Your researcher session ended** after {minutes:g} minute{'s' if minutes != 1 else ''} "
                    "without activity. Sign in again to continue.")
        self._show_sign_in(s, note)

    @staticmethod
    def _close_tabs(s: Session) -> None:
        if s.page is None:
            return
        for tab in s.page.tabs.values():
            try:
                if hasattr(tab, "close"):
                    tab.close()
            except Exception:
                traceback.print_exc()

    # ================================================================ the page

    def _open_page(self, s: Session) -> None:
        with s.client.atomic():  # as for the sign-in form: controls arrive with their callbacks
            self._build_page(s)
        s.last_active = self.clock()  # idle time counts from when the page is there, however long it took

    def _build_page(self, s: Session) -> None:
        from app.researcher_compare import CompareTab
        from app.researcher_data import DataTab
        from app.researcher_editor import EditorTab
        from app.researcher_evaluation import EvaluationTab
        from app.researcher_studies import StudiesTab
        from app.researcher_training import TrainingTab

        gui = s.client.gui
        minutes = self.idle_timeout / 60
        header = gui.add_markdown(f"Signed in as **{markdown_text(s.researcher)}**. The session ends after "
                                  f"{minutes:g} minute{'s' if minutes != 1 else ''} without activity.")
        sign_out = gui.add_button("Sign out", icon=viser.Icon.LOGOUT)
        map_md = gui.add_markdown("The map is empty.")
        tabs = gui.add_tab_group()
        page = Page(header_md=header, map_md=map_md, tab_group=tabs, all=[header, sign_out, map_md, tabs])
        s.page = page
        for key, icon, cls in (("data", viser.Icon.DATABASE, DataTab),
                               ("training", viser.Icon.BRAIN, TrainingTab),
                               ("evaluation", viser.Icon.CHART_BAR, EvaluationTab),
                               ("compare", viser.Icon.ROUTE, CompareTab),
                               ("editor", viser.Icon.PENCIL, EditorTab),
                               ("studies", viser.Icon.USERS, StudiesTab)):
            with tabs.add_tab(TAB_LABELS[key], icon):
                page.tabs[key] = cls(self, s)
        page.tabs["data"].show_selected()  # the page opens on the Data tab: its demonstration is on the map
        self.bind(sign_out, lambda: self._end_session(s, note="Signed out."), "Sign out")

        def on_click(event: viser.SceneClickEvent) -> None:
            self._act(event.client_id, lambda ss: self._scene_click(ss, event), "a click on the map")

        s.click_cb = on_click
        s.client.scene.on_click()(on_click)

    def _scene_click(self, s: Session, event: viser.SceneClickEvent) -> None:
        tab = s.tab(s.scene_owner) if s.scene_owner else None
        if tab is not None and hasattr(tab, "scene_click"):
            tab.scene_click(event)

    def fit(self, s: Session, bounds) -> None:
        """Frame ``bounds`` top-down; framed again whenever the browser's canvas changes shape."""
        s.fitted = (tuple(bounds), fit_view(s.client, bounds))

    def _camera_moved(self, s: Session) -> None:
        if s.fitted is not None and not s.closed and needs_refit(s.client, s.fitted[1]):
            self.fit(s, s.fitted[0])

    def take_scene(self, s: Session, owner: str, shows: str) -> None:
        """Tab ``owner`` draws the scene from now on: the others clear theirs. ``shows``: what it
        draws, in words (markdown), for the line above the tabs."""
        s.page.map_md.content = f"**Map** ({TAB_LABELS[owner]} tab): {shows}"
        if s.scene_owner == owner:
            return
        s.anim = None
        for key, tab in s.page.tabs.items():
            if key != owner and hasattr(tab, "release_scene"):
                tab.release_scene()
        s.scene_owner = owner

    def animate(self, s: Session, anim: Animation | None) -> None:
        s.anim = anim

    def data_changed(self, s: Session | None, what: str) -> None:
        """Something this researcher changed that tabs list ('scenarios', 'demos', 'models', 'studies'):
        this page's tabs refresh now, other researchers' pages on the worker pool (never
        holding two sessions' locks at once). ``s`` None: no page's own change (every page refreshes
        on the pool)."""
        if s is not None:
            self._refresh_tabs(s, what)
        for other in self.sessions():
            if other is not s:
                self.work.submit(self._refresh_other, other, what)

    @staticmethod
    def _refresh_tabs(s: Session, what: str) -> None:
        if s.page is None:
            return
        for tab in s.page.tabs.values():
            if hasattr(tab, "refresh"):
                tab.refresh(what)

    def _refresh_other(self, s: Session, what: str) -> None:
        with s.lock:
            if s.closed or not s.signed_in:
                return
            try:
                self._refresh_tabs(s, what)
            except Exception:
                traceback.print_exc()

    # ================================================================ ticker

    def _run(self) -> None:
        period = 1.0 / TICK_HZ
        next_house = 0.0
        while not self._stop.wait(period):
            now = self.clock()
            for s in self.sessions():
                if s.anim is not None:
                    self._step_animation(s, now)
            if now >= next_house:
                next_house = now + self.housekeeping_every
                try:
                    self._housekeeping(now)
                except Exception:
                    traceback.print_exc()

    def _step_animation(self, s: Session, now: float) -> None:
        if not s.lock.acquire(timeout=0.02):
            return
        try:
            anim = s.anim
            if anim is None or s.closed:
                return
            pose, done = anim.pose_at(now)
            anim.marker.set_pose(s.client, pose)
            if done:
                s.anim = None
            s.client.flush()
        except Exception:
            s.anim = None
            traceback.print_exc()
        finally:
            s.lock.release()

    def _changed_lists(self) -> list[str]:
        """The lists ('scenarios', 'demos', 'models', 'studies') whose rows changed since the last
        look, by anyone: a volunteer's new drive, a terminal's import, training or study. (Changes
        made on a page refresh every page at once, ``data_changed``; these were seen only after
        a reload: a study made in a terminal stayed off the Studies tab for good.)"""
        marks = self.store.change_marks()
        before, self._marks = self._marks, marks
        if before is None:
            return []
        return [what for what, mark in marks.items() if before.get(what) != mark]

    def _housekeeping(self, now: float) -> None:
        self.tokens.purge()
        sessions = self.sessions()
        signed_in = any(s.signed_in for s in sessions)
        snapshot = self.training.poll() if signed_in else None
        # looked at whether anyone is signed in: a baseline taken at the first look after a sign-in
        # missed a change made between the page being built and that look (it happened in CI)
        changed = self._changed_lists()
        for s in sessions:
            if not s.lock.acquire(timeout=0.5):
                continue
            try:
                if s.closed or not s.signed_in:
                    continue
                why = self._why_ended(s, now)
                if why is not None:
                    self._end_for(s, why)
                    continue
                for what in changed:
                    self._refresh_tabs(s, what)
                for tab in s.page.tabs.values():
                    if hasattr(tab, "tick"):
                        tab.tick(now, snapshot)
            except Exception:
                traceback.print_exc()
            finally:
                s.lock.release()
