"""``ganrrt researcher``: the researcher page's passphrase and its sign-in log.

``ganrrt researcher set-passphrase`` asks for the passphrase twice (it is not
echoed); scripts pipe it in with ``--passphrase-stdin`` (the first line of
standard input). Only a salted scrypt hash is stored (see the researcher
section of :class:`storage.store.Store`). Setting a new passphrase does not
end researcher sessions already signed in; they end after inactivity.

``ganrrt researcher attempts`` lists the latest sign-in attempts and sessions
resumed by a reload (only the ones that did not get in with ``--failed``),
newest first.

``ganrrt researcher unlock`` ends the sign-in locks at once (say, someone
locked everyone out by guessing from many addresses): it logs an 'unlock'
row, and only wrong passphrases after it count for the limits; the earlier
ones stay in the log (see :mod:`app.researcher_auth`).
"""

from __future__ import annotations

import datetime as _dt
import getpass
import sys

from app.cli import int_at_least


def register(sub) -> None:
    p = sub.add_parser("researcher", help="the researcher page: set its passphrase, list sign-in attempts, "
                                          "unlock sign-in")
    rsub = p.add_subparsers(dest="researcher_command", required=True, metavar="ACTION")

    s = rsub.add_parser("set-passphrase", help="set (or change) the passphrase of the researcher page")
    s.add_argument("--passphrase-stdin", action="store_true",
                   help="read the passphrase from the first line of standard input (for scripts)")
    s.set_defaults(func=cmd_set_passphrase)

    s = rsub.add_parser("attempts", help="list the latest sign-in attempts on the researcher page")
    s.add_argument("--failed", action="store_true", help="only failed or refused attempts")
    s.add_argument("--limit", type=int_at_least(1), default=50, help="at most this many, newest first (default 50)")
    s.set_defaults(func=cmd_attempts)

    s = rsub.add_parser("unlock", help="end the sign-in locks now: wrong passphrases so far stop counting "
                                       "(they stay in the log)")
    s.set_defaults(func=cmd_unlock)


def _read_passphrase(args) -> str:
    from app.cli import CliError

    if args.passphrase_stdin:
        line = sys.stdin.readline()
        if not line:
            raise CliError("--passphrase-stdin: standard input is empty")
        return line.rstrip("\r\n")
    if not sys.stdin.isatty():
        raise CliError("standard input is not a terminal; pass --passphrase-stdin to read the passphrase from it")
    first = getpass.getpass("New researcher passphrase: ")
    second = getpass.getpass("Type it again: ")
    if first != second:
        raise CliError("the two passphrases differ; nothing was changed")
    return first


def cmd_set_passphrase(args) -> int:
    from app.cli import CliError, open_store

    passphrase = _read_passphrase(args)
    with open_store(args) as store:
        replacing = store.researcher_passphrase_set()
        try:
            store.set_researcher_passphrase(passphrase)
        except ValueError as e:
            raise CliError(f"{e}; nothing was changed") from None
    print(f"the researcher passphrase is {'changed' if replacing else 'set'} (only its salted scrypt hash "
          f"is stored in {args.db})")
    return 0


def terminal_text(text: str) -> str:
    """``text`` with what a terminal would act on written out (``\\x1b``): a name is typed at
    sign-in by anyone, and escape sequences in it cleared the operator's screen, wrote
    text of their own and retitled the window."""
    return "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii") for ch in str(text))


def cmd_attempts(args) -> int:
    from app.cli import open_store

    with open_store(args) as store:
        rows = store.researcher_attempts(limit=args.limit, failed_only=args.failed)
    if not rows:
        print("no sign-in attempts recorded")
        return 0
    print(f"{'when (UTC)':<20} {'outcome':<8} {'client':<22} name")
    for r in rows:
        when = _dt.datetime.fromtimestamp(r["at"], tz=_dt.UTC).strftime("%Y-%m-%d %H:%M:%S")
        print(f"{when:<20} {r['outcome']:<8} {terminal_text(r['client']):<22} {terminal_text(r['name'])}")
    return 0


def cmd_unlock(args) -> int:
    import time

    from app.attempt_limits import wait_in_words
    from app.cli import open_store
    from app.researcher_auth import SignInLimits

    try:
        by = getpass.getuser()
    except (KeyError, OSError):  # no user name for this uid (a container)
        by = ""
    window = SignInLimits().window_s
    with open_store(args) as store:
        n = store.unlock_researcher_sign_in(time.time() - window, by=by)
    print(f"sign-in unlocked: {n} wrong passphrase{'s' if n != 1 else ''} in the last {wait_in_words(window)} "
          f"no longer count; {'they stay' if n != 1 else 'it stays'} in the log")
    return 0
