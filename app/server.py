"""``ganrrt serve``: one viser server for everyone who opens the address.

:class:`GanrrtServer` opens the store, loads the bundled scenarios, starts
viser and greets each browser with "who are you?". Each role is a
:class:`RoleApp` registered under its name; choosing one hands the client
over to it (``attach``) until the person goes back or disconnects
(``detach``). The chosen role is kept in the browser's localStorage so a
reload returns to it. Later roles (the study participant, the researcher)
plug in with :meth:`GanrrtServer.add_app`; until then their buttons say
when they open.

Heavy work (training, batch planning) never runs in this process: viser
serves every client from one event loop and one Python interpreter.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import sys
import threading
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Protocol

import viser

from app import markdown_guard, viser_wakeups
from app.accessible_names import install as install_accessible_names
from app.announcer import install as install_announcer
from app.browser_ids import ClientGone, client_gone
from app.connection_notice import install as install_connection_notice
from app.form_enter import install as install_form_enter
from app.number_fields import install as install_number_fields
from app.page_style import add_page_style
from app.palette import BRAND_COLOUR
from storage.formats import DatasetInvalid
from storage.store import Store, StoreError, upgrade_words

ROLE_KEY = "ganrrt.role"
"""localStorage key of the role this browser chose last."""
DEFAULT_PORT = 8080
DEFAULT_DB = "ganrrt.db"
PANEL_WIDTH = 380


class RoleApp(Protocol):
    """What a role implements to be offered on the first screen."""

    role: str

    def attach(self, client: viser.ClientHandle, leave: Callable[[viser.ClientHandle], None]) -> None:
        """Take over the client's GUI and scene (called on a pool thread)."""

    def detach(self, client: viser.ClientHandle) -> None:
        """The client disconnected."""

    def close(self) -> None:
        """The server stops: save what must survive."""


@dataclass(frozen=True)
class RoleChoice:
    role: str
    label: str
    about: str
    not_yet: str
    """Shown (with the button disabled) while no app serves this role."""


ROLE_CHOICES = (
    RoleChoice("volunteer", "Volunteer: drive the robot",
               "Drive a small robot through a room with people standing in it, the way you would walk "
               "there yourself. Your drives teach robots to move politely.", ""),
    RoleChoice("participant", "Participant: take part in a study",
               "Watch robots move among people and say what you think.",
               "Studies open here when a researcher has created one."),
    RoleChoice("researcher", "Researcher",
               "Scenarios, demonstrations, training and studies.",
               "The researcher's tools arrive in a later version."),
)


def default_roles(client_key: Callable[[viser.ClientHandle], str] | None = None,
                  volunteer_scenarios: Sequence[str] | None = None) -> list[Callable[[Store], RoleApp]]:
    """The role apps ``ganrrt serve`` offers; a later role adds its class here.

    ``client_key``: who a client is for the rate limits of the study join and
    the researcher sign-in (default: its network address,
    :func:`app.attempt_limits.client_key`). ``volunteer_scenarios``: the ids or
    patterns of the scenarios volunteers drive (default: all).
    """
    from app.attempt_limits import client_key as address_key
    from app.researcher import ResearcherApp
    from app.study_app import StudyApp
    from app.teleop import TeleopApp  # imported here so that role modules never import the server

    key = client_key or address_key
    return [partial(TeleopApp, scenarios=volunteer_scenarios), partial(StudyApp, client_key=key),
            partial(ResearcherApp, client_key=key, volunteer_scenarios=volunteer_scenarios)]


class NoSuchScenarios(ValueError):
    """A ``--volunteer-scenarios`` id or pattern that names no stored scenario."""


class GanrrtServer:
    """The web app: a store, a viser server, and the role apps."""

    def __init__(self, db: str | Path, *, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 bundled: str | Path | None = None, load_bundled: bool = True, verbose: bool = True,
                 roles: Sequence[Callable[[Store], RoleApp]] | None = None, trusted_proxies: Sequence[str] = (),
                 volunteer_scenarios: Sequence[str] | None = None):
        """``trusted_proxies``: addresses or networks of reverse proxies whose
        X-Forwarded-For header names the client (``--trusted-proxy``); checked
        before anything is opened. ``volunteer_scenarios``: ids or shell-style patterns of
        the scenarios volunteers drive (``--volunteer-scenarios``); one that matches no stored
        scenario is refused (:class:`NoSuchScenarios`) before the server listens."""
        from app.attempt_limits import ClientKeys

        client_keys = ClientKeys(trusted_proxies)  # a bad address fails here, before the store is touched
        markdown_guard.install()  # no HTML, image or link in any page's markdown, whoever wrote its text
        viser_wakeups.install()  # viser's message buffers woken on their loop's thread only
        self.store = Store(db)
        try:
            # Every page writes (a drive's draft and its Submit, a participant's answers):
            # on a database that takes no writes each of them would fail, after the work.
            self.store.check_writable()
        except StoreError as e:
            self.store.close()
            raise StoreError(f"{e}; the app records drives and answers in it, so it does not start "
                             "on a database it cannot write") from None
        self.load_message = self._load_bundled(bundled) if load_bundled else self._bare()
        if volunteer_scenarios:
            self._check_patterns(volunteer_scenarios)
        self.viser = viser.ViserServer(host=host, port=port, label="ganrrt", verbose=verbose)
        self.host = host
        self._harden()
        self._lock = threading.Lock()
        self._welcome: dict[int, list] = {}
        self.apps: dict[str, RoleApp] = {}
        for make in roles if roles is not None else default_roles(client_keys, volunteer_scenarios):
            self.add_app(make(self.store))
        self.viser.on_client_connect(self._on_connect)
        self.viser.on_client_disconnect(self._on_disconnect)

    # ------------------------------------------------------------ setup

    def _check_patterns(self, patterns: Sequence[str]) -> None:
        from app.teleop import scenarios_matching

        ids = self.store.scenario_ids()
        for p in patterns:
            if not scenarios_matching(ids, [p]):
                self.store.close()
                raise NoSuchScenarios(f"no stored scenario matches {p!r} (see `ganrrt scenarios`)")
        self.load_message += (f"; volunteers drive {len(scenarios_matching(ids, patterns))} of the {len(ids)} "
                              f"scenarios ({', '.join(patterns)})")

    def add_app(self, app: RoleApp) -> None:
        self.apps[app.role] = app

    def _bare(self) -> str:
        # made --bare (if it holds nothing yet): stays without the bundle
        if not self.store.make_bare():
            return f"--bare: this database {Store.BARE_TOO_LATE}"
        return "bundled data not loaded (--bare)"

    def _load_bundled(self, bundled) -> str:
        """The bundle into a database that holds nothing yet, or an update of the bundle into
        one that has it (its content hash changed); never into one with only data of its own."""
        if self.store.bundle_declined():
            return "bundled data not loaded: this database was made with --bare"
        if not self.store.bundle_loaded() and not self.store.holds_no_data():
            return ("bundled data not loaded: this database holds data of its own "
                    "(`ganrrt import static_scenarios` adds the bundled scenarios)")
        try:
            rep = self.store.load_bundled(Path(bundled) if bundled else None)
        except (DatasetInvalid, StoreError) as e:
            # The app still serves what is stored; the operator sees why
            # the bundled data did not load.
            return f"the bundled scenarios were not loaded: {e}"
        return f"bundled data: {rep.summary()}"

    def _harden(self) -> None:
        """No viser branding, no share button, and no share tunnel.

        Hiding the button is not enough: any client can still send a
        ShareUrlRequest, which makes the server open a public tunnel
        through viser's share service. The handler looks the method up
        on the instance, so replacing it there refuses every request.
        """
        self.viser.gui.configure_theme(show_logo=False, show_share_button=False, brand_color=BRAND_COLOUR)
        self.viser.request_share_url = lambda *a, **k: None  # type: ignore[method-assign]

    @property
    def port(self) -> int:
        return self.viser.get_port()

    @property
    def url(self) -> str:
        # Listening on every interface: this machine reaches it as localhost.
        host = "localhost" if self.host in ("0.0.0.0", "::") else self.host
        return f"http://{host}:{self.port}"

    def close(self) -> None:
        # Apps first, while the store is open, so unfinished drives are
        # saved; disconnects fired by viser.stop() then find nothing left.
        for app in self.apps.values():
            app.close()
        self.viser.stop()
        # A page's callback already running on viser's pool (a click just before the stop) finishes
        # with the store still open: closed under it, its next query raised StoreClosedError and
        # viser printed the traceback on every such stop (a QA pass). Bounded: a callback that hangs
        # does not hold the stop (its write, if any, is refused by the closed store, nothing half-made).
        drain_callbacks(self.viser, CALLBACK_DRAIN_S)
        self.store.close()

    # ------------------------------------------------------------ clients

    def _on_connect(self, client: viser.ClientHandle) -> None:
        try:
            # Docked, so the map is never hidden under the panel.
            client.gui.main_panel.dock_right()
            client.gui.main_panel.set_width(PANEL_WIDTH)
            add_page_style(client.gui)  # long words wrapped; finger-sized answer buttons on phones
            install_accessible_names(client)  # text inputs and answer buttons named for screen readers
            install_announcer(client)  # a live region: what changes (a path starts, the robot is blocked) is told
            install_form_enter(client)  # Enter submits a form once what was typed has gone out
            install_number_fields(client)  # an emptied number field shows again the value the server holds
            install_connection_notice(client)  # a lost connection is said in words until it is back
            try:
                role = client.local_storage.get_item(ROLE_KEY, timeout=5.0)
            except (TimeoutError, RuntimeError):
                if self._gone(client):
                    return
                role = None
            if role in self.apps:
                self._enter_role(client, role)
            else:
                self._show_welcome(client)
        except Exception:
            # viser swallows errors in connect callbacks; say it, and tell the person.
            traceback.print_exc()
            client.gui.add_markdown("**Something went wrong on the server.** Please reload the page.")

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._welcome.pop(client.client_id, None)
        for app in self.apps.values():  # each idempotent; a role left earlier for the start screen
            app.detach(client)          # keeps its camera hook until now

    def _show_welcome(self, client: viser.ClientHandle) -> None:
        gui = client.gui
        # Built under the lock: a role button's click runs _choose on viser's pool as soon as the
        # button is in the browser, and must find the whole screen registered (a click while the
        # later buttons were still being added found none and was lost: the page stayed here).
        with self._lock:
            handles = [gui.add_markdown("## Welcome\n\nThis is a study on how robots should move among people. "
                                        "**Who are you?**")]
            for choice in ROLE_CHOICES:
                available = choice.role in self.apps
                # shown only once its callback is registered: viser drops a click that arrives
                # before (a scripted client clicks within a millisecond of seeing the button, and on
                # a loaded machine the thread can pause between the two calls: a CI run's lost click)
                btn = gui.add_button(choice.label, disabled=not available, visible=False)
                btn.on_click(lambda e, r=choice.role: self._choose(e.client, r))
                btn.visible = True
                note = choice.about if available else f"{choice.about} *{choice.not_yet}*"
                handles += [btn, gui.add_markdown(note)]
            self._welcome[client.client_id] = handles
        if self._gone(client):  # it left while the screen was built: see _gone
            self._on_disconnect(client)

    def _choose(self, client: viser.ClientHandle | None, role: str) -> None:
        if client is None or role not in self.apps:
            return
        with self._lock:
            # Only from the first screen, once: a forged or repeated click
            # must not attach a second app to the same client.
            handles = self._welcome.pop(client.client_id, None)
        if handles is None:
            return
        for h in handles:
            h.remove()
        client.local_storage.set_item(ROLE_KEY, role)
        self._enter_role(client, role)

    def _enter_role(self, client: viser.ClientHandle, role: str) -> None:
        if self._gone(client):
            return
        try:
            self.apps[role].attach(client, self._back_to_welcome)
        except ClientGone:
            pass  # it left before the role registered anything of it
        if self._gone(client):  # it left while the page was built: see _gone
            self._on_disconnect(client)

    def _gone(self, client: viser.ClientHandle) -> bool:
        """Whether ``client`` has disconnected. viser runs the connect and disconnect
        callbacks side by side on its thread pool: a visitor who left while their page was
        being built (a reload, a phone losing signal, a quick bounce) was cleaned up before
        the build registered them, and what it then registered stayed for good (the welcome
        screen's handles; a volunteer's session in the 20 Hz tick). viser drops a client from
        its clients before the disconnect callbacks run, so a build that checks this after
        registering, and cleans up itself (:meth:`_on_disconnect` again, idempotent), leaves
        nothing whichever side ran last."""
        return client_gone(client)

    def _back_to_welcome(self, client: viser.ClientHandle) -> None:
        client.local_storage.remove_item(ROLE_KEY)
        self._show_welcome(client)


# ---------------------------------------------------------------- command line


def add_serve_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``ganrrt serve`` on the CLI's subparsers."""
    p = subparsers.add_parser("serve", help="start the web app (volunteers, studies) and print its address")
    _add_serve_args(p, db_default=argparse.SUPPRESS)
    p.set_defaults(func=run_serve)
    return p


register = add_serve_parser
"""The name app.cli looks for in each module that owns subcommands."""


def _port(text: str) -> int:
    """A TCP port, 0 to 65535 (70000 ended in a thread's traceback and a server that never started
    nor exited, a QA pass)."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a whole number from 0 to 65535, not {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"must be 0 to 65535 (0 picks a free one), not {port}")
    return port


def listen_problem(host: str) -> str | None:
    """Why this machine cannot listen on ``host`` (None: it can). viser takes any failure to bind
    for a port in use and tries the next port for good: a server given an address this machine does
    not have waited without a word (a QA pass)."""
    try:
        family, kind, proto, _name, addr = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM,
                                                              flags=socket.AI_PASSIVE)[0]
        with socket.socket(family, kind, proto) as probe:
            probe.bind(addr)
    except OSError as e:
        return e.strerror or str(e)
    return None


def _add_serve_args(p: argparse.ArgumentParser, db_default) -> None:
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1, this machine only; "
                        "0.0.0.0 lets other machines on the network connect)")
    p.add_argument("--port", type=_port, default=DEFAULT_PORT, help=f"port (default {DEFAULT_PORT}; refused if in use; 0 picks a free one)")
    # SUPPRESS under `ganrrt`: the top-level --db (and $GANRRT_DB) must not
    # be overwritten by this subparser's default.
    p.add_argument("--db", default=db_default,
                   help=f"SQLite file (default: $GANRRT_DB or ./{DEFAULT_DB}); created on first start")
    p.add_argument("--trusted-proxy", action="append", default=[], metavar="ADDR", type=_proxy_address,
                   help="a reverse proxy (address or network, e.g. 127.0.0.1) whose X-Forwarded-For header names "
                        "the browser, so that the study-code and sign-in limits count each browser on its own; "
                        "repeat for several. Without it, every browser behind a proxy counts as the proxy")
    p.add_argument("--volunteer-scenarios", default=None, metavar="IDS",
                   help="the scenarios volunteers drive: comma-separated ids or patterns such as 'lab_*' "
                        "(default: every stored one; the bundled data's too)")
    p.add_argument("--bundled", default=None, help=argparse.SUPPRESS)


def _proxy_address(text: str) -> str:
    from app.attempt_limits import trusted_networks

    try:
        trusted_networks([text], what="")  # argparse names the option
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


CODE_PACKAGES = ("app", "planner", "storage", "training")


def preload_code() -> None:
    """Import every module of the project now. Pages import some of theirs on first use (the
    researcher's tabs at sign-in): a server running while its code was updated (a ``git pull``)
    then joined new modules to old ones, and the researcher page broke until a restart
    (``'ResumeTokens' object has no attribute 'kept'``). Loaded up front, a running server runs
    the code it started with; restart it to run new code. About 2 s at start."""
    import importlib
    import pkgutil

    for name in CODE_PACKAGES:
        pkg = importlib.import_module(name)
        for info in pkgutil.walk_packages(pkg.__path__, f"{name}."):
            importlib.import_module(info.name)


def run_serve(args) -> int:
    from app.cli import comma_ids

    db = getattr(args, "db", None) or DEFAULT_DB
    if why := listen_problem(args.host):
        print(f"ganrrt serve: --host {args.host}: cannot listen there ({why})", file=sys.stderr)
        return 2
    preload_code()
    try:
        server = GanrrtServer(db, host=args.host, port=args.port, bundled=getattr(args, "bundled", None),
                              load_bundled=not getattr(args, "bare", False), trusted_proxies=args.trusted_proxy,
                              volunteer_scenarios=comma_ids(args.volunteer_scenarios))
    except StoreError as e:
        print(f"ganrrt serve: --db: {e}", file=sys.stderr)
        return 2
    except NoSuchScenarios as e:
        print(f"ganrrt serve: --volunteer-scenarios: {e}", file=sys.stderr)
        return 2
    if args.port and server.port != args.port:
        # viser moves on to the next free port by itself; a second server on
        # another port than the one asked for leaves volunteers on the first
        server.close()
        print(f"ganrrt serve: --port {args.port}: the port is in use (another ganrrt serve?); stop that "
              "server or give another --port (0 picks a free one)", file=sys.stderr)
        return 2
    if said := upgrade_words(server.store):
        print(f"ganrrt: {said}", flush=True)
    print(f"ganrrt: database {Path(db).resolve()}; {server.load_message}", flush=True)
    print(f"ganrrt: open {server.url} in a web browser", flush=True)
    if args.host in ("0.0.0.0", "::"):
        print(f"ganrrt: other machines can use http://{socket.gethostname()}:{server.port}", flush=True)
    print("ganrrt: press Ctrl+C to stop", flush=True)
    done = threading.Event()
    # SIGTERM (a service manager stopping us) saves drafts like Ctrl+C does.
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        while not done.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    print("ganrrt: stopping (saving unfinished drives)", flush=True)
    return close_within(server.close, SHUTDOWN_LIMIT)


CALLBACK_DRAIN_S = 5.0
"""s a stopping server waits for page callbacks already running before it closes the store."""


def drain_callbacks(server: viser.ViserServer, limit: float) -> bool:
    """Wait up to ``limit`` s for the callbacks running on ``server``'s worker pool (viser's
    ``stop()`` shuts the pool without waiting). True when every one has finished."""
    pool = server._thread_executor  # viser 1.1.1 (pinned): the pool its GUI callbacks run on
    waiter = threading.Thread(target=pool.shutdown, kwargs={"wait": True}, daemon=True, name="drain-callbacks")
    waiter.start()
    waiter.join(limit)
    return not waiter.is_alive()


SHUTDOWN_LIMIT = 15.0
"""s a stopping server may take (drafts are saved first, in its first second or so)."""


def close_within(close: Callable[[], None], limit: float) -> int:
    """Run ``close()``; a stop that hangs (seen once: a SIGTERM left a server stopping for good,
    not reproduced since) ends the process after ``limit`` s, and so does a second Ctrl+C or
    SIGTERM. Returns the exit status for a clean stop."""
    def force(*_args, why: str = "a second signal") -> None:
        print(f"ganrrt: {why}: exiting without waiting for the rest of the shutdown", file=sys.stderr, flush=True)
        os._exit(1)

    signal.signal(signal.SIGTERM, force)
    signal.signal(signal.SIGINT, force)
    timer = threading.Timer(limit, force, kwargs={"why": f"stopping took more than {limit:g} s"})
    timer.daemon = True
    timer.start()
    try:
        close()
    finally:
        timer.cancel()
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.server", description="Start the ganrrt web app.")
    _add_serve_args(p, db_default=os.environ.get("GANRRT_DB", DEFAULT_DB))
    return run_serve(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
