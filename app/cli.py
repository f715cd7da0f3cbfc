"""The ``ganrrt`` command line.

Each subcommand lives in the module that owns the work; this file only
parses arguments and routes. Heavy modules are imported inside the
handlers so that ``ganrrt --help`` stays instant.
"""

from __future__ import annotations

import argparse
import os
import sqlite3
import sys
from collections import Counter
from pathlib import Path

DEFAULT_DB = "ganrrt.db"


class CliError(Exception):
    """An error for the user: printed without a traceback, exit code 2."""


MAX_RENDER_SCALE = 40
"""The largest ``render --scale``: 13000 x 10000 px on a bundled map (``--scale 100000`` asked OpenCV for
2.5 PB and ended in its traceback, a QA pass)."""


def int_at_least(lowest: int, highest: int | None = None):
    """An argparse type: an integer >= ``lowest`` (and <= ``highest``; argparse names the option
    in its error)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < lowest:
            raise argparse.ArgumentTypeError(f"must be at least {lowest}, got {value}")
        if highest is not None and value > highest:
            raise argparse.ArgumentTypeError(f"must be at most {highest}, got {value}")
        return value

    parse.__name__ = f"integer >= {lowest}"
    parse.bounds = (lowest, highest)  # for --help (HelpWithBounds)
    return parse


class HelpWithBounds(argparse.HelpFormatter):
    """``--help`` says each integer option's bounds and each option's default where its own words
    do not: the pages' fields said their bounds and the command lines' help did not (``plan --seed``
    defaults to 1 where the others take 0, and said nothing; a QA pass)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if text == argparse.SUPPRESS:
            return text
        extra = []
        lowest, highest = getattr(action.type, "bounds", (None, None))
        if lowest is not None:
            extra.append(f"{lowest:,} to {highest:,}" if highest is not None else f"at least {lowest:,}")
        if (action.option_strings and "default" not in text
                and action.default is not None and action.default is not False
                and action.default != argparse.SUPPRESS and not isinstance(action.default, list)):
            extra.append(f"default {action.default}")
        if not extra:
            return text
        words = "; ".join(extra).replace("%", "%%")
        if text.endswith(")") and "(default" in text:  # "... (default 5)" -> "... (default 5; 1 to 50)"
            return f"{text[:-1]}; {words})"
        return f"{text} ({words})" if text else words


def comma_ids(text: str | None) -> list[str] | None:
    """``a, b,a`` -> ``['a', 'b']``: split on commas, spaces trimmed, repeats and empties dropped."""
    if not text:
        return None
    return list(dict.fromkeys(p.strip() for p in text.split(",") if p.strip())) or None


def open_store(args, *, write: bool = False):
    """Open the store; a database that holds nothing yet gets the bundled data.

    "Holds nothing" rather than "did not exist": a first command killed while
    it created the file, an empty file, or a second command that opened the
    file the first had just created would otherwise leave it empty for good.
    ``write``: check now that the database can be written (before long work).
    """
    from storage.store import Store, StoreError, upgrade_words

    path = Path(args.db)
    try:
        store = Store(path)
    except StoreError as e:
        raise CliError(f"--db: {e}") from None
    if said := upgrade_words(store):
        print(f"ganrrt: {said}", file=sys.stderr)
    try:
        if getattr(args, "bare", False):
            # made --bare: stays without the bundle, even when a later command forgets it
            if not store.make_bare():
                print(f"--bare: {path} {Store.BARE_TOO_LATE}", file=sys.stderr)
        elif store.holds_no_data() and not store.bundle_loaded():
            rep = store.load_bundled()
            if not rep.up_to_date:
                print(f"created {path} with the bundled data: {rep.summary()}", file=sys.stderr)
        if write:
            store.check_writable()
    except BaseException as e:
        store.close()
        if isinstance(e, StoreError):
            raise CliError(f"--db: {e}") from None
        raise
    return store


def resolve_scenario(store, ref: str):
    """A stored scenario id, or a scenario file in the interchange format."""
    from storage.formats import FormatError, read_scenario_file

    if ref.endswith(".json") or os.sep in ref or "/" in ref:
        p = Path(ref)
        if not p.is_file():
            raise CliError(f"scenario file {ref} not found")
        try:
            return read_scenario_file(p)
        except FormatError as e:
            raise CliError(str(e)) from None
    scn = store.scenario(ref)
    if scn is None:
        raise CliError(f"no stored scenario {ref!r} (see `ganrrt scenarios`), and no such file")
    return scn


# ------------------------------------------------------------------ commands


def cmd_import(args) -> int:
    from storage.formats import DatasetInvalid
    from storage.store import StoreError

    with open_store(args) as store:
        try:
            rep = store.import_folder(args.dir, partial=args.partial)
        except (DatasetInvalid, StoreError) as e:
            raise CliError(str(e)) from None
    print(rep.summary())
    for err in rep.rejected:
        print(f"rejected: {err}")
    return 1 if rep.rejected else 0


def cmd_export(args) -> int:
    with open_store(args) as store:
        ids = comma_ids(args.scenarios)
        if ids:
            missing = [s for s in ids if store.scenario(s) is None]
            if missing:
                raise CliError(f"unknown scenario(s): {', '.join(missing)}")
        out = Path(args.dir)
        if out.exists() and any(out.iterdir()) and not args.force:
            raise CliError(f"{out} is not empty; pass --force to write into it")
        n_s, n_d = store.export_folder(out, ids, include_excluded=args.include_excluded)
        # an export without them said nothing of the excluded demos it left out: a round trip lost them
        excluded = sum(r["excluded_demos"] for r in store.scenario_summaries() if not ids or r["id"] in ids)
    if args.include_excluded:
        said = f" ({excluded} of them excluded, listed in excluded.csv)" if excluded else ""
    else:
        said = (f"; {excluded} excluded demonstration(s) left out (--include-excluded writes them, with "
                "excluded.csv)" if excluded else "")
    print(f"wrote {n_s} scenario(s) and {n_d} demonstration(s) to {out}{said}")
    return 0


def cmd_scenarios(args) -> int:
    with open_store(args) as store:
        rows = store.scenario_summaries()
    if args.split:
        rows = [r for r in rows if r["split"] == args.split]
    print(f"{'id':<28} {'split':<6} {'map':<22} {'people':>6} {'demos':>6} {'teleop':>6} {'excluded':>8}")
    for r in rows:
        print(f"{r['id']:<28} {r['split'] or '-':<6} {r['map']:<22} {r['pedestrians']:>6} {r['demos']:>6}"
              f" {r['teleop_demos']:>6} {r['excluded_demos'] or '':>8}")
    excluded = sum(r["excluded_demos"] for r in rows)
    # demos and teleop count the demonstrations in use: an excluded one is stored, not lost
    print(f"{len(rows)} scenario(s), {sum(r['demos'] for r in rows)} demonstration(s) in use"
          + (f", {excluded} excluded (stored, left out of training and evaluation)" if excluded else ""))
    return 0


def cmd_render(args) -> int:
    from app.render import render_scenario, save_png
    from app.wording import tally

    if Path(args.out).suffix.lower() != ".png":
        raise CliError(f"--out: {args.out!r} must end in .png")
    with open_store(args) as store:
        scn = resolve_scenario(store, args.scenario)
        if args.no_demos and args.source:
            raise CliError("--source chooses which demonstrations to draw; --no-demos draws none: give one of them")
        demos = [] if args.no_demos else store.demos(scenario=scn.id, source=args.source)
    img = render_scenario(scn, demos=demos, scale=args.scale)
    save_png(img, args.out)
    # which sources the one colour holds (a volunteer's drive and a synthetic one look alike: a QA pass)
    by_source = Counter(d.source for d in demos)
    sources = f": {tally(by_source)}" if demos else ""
    print(f"wrote {args.out} ({img.shape[1]}x{img.shape[0]}, {len(demos)} demonstration(s){sources})")
    return 0


# ------------------------------------------------------------------ parser


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ganrrt", description="Socially adaptive path planning (GAN-RRT*, GAN-RTIRL).")
    p.add_argument("--db", default=os.environ.get("GANRRT_DB", DEFAULT_DB),
                   help=f"SQLite file (default: $GANRRT_DB or ./{DEFAULT_DB}); created on first use")
    p.add_argument("--bare", action="store_true",
                   help="do not load the bundled data into a database that holds no data yet")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("import", help="import a dataset folder (maps/, scenarios/, demos/)")
    s.add_argument("dir")
    s.add_argument("--partial", action="store_true",
                   help="import the valid files and list each rejected one (default: all or nothing)")
    s.set_defaults(func=cmd_import)

    s = sub.add_parser("export", help="write stored scenarios and demos as a dataset folder")
    s.add_argument("dir")
    s.add_argument("--scenarios", help="comma-separated scenario ids (default: all)")
    s.add_argument("--include-excluded", action="store_true",
                   help="also write demos a researcher excluded, listed in the folder's excluded.csv "
                        "(import stores them excluded again)")
    s.add_argument("--force", action="store_true", help="write into a non-empty folder")
    s.set_defaults(func=cmd_export)

    s = sub.add_parser("scenarios", help="list stored scenarios with demo counts")
    s.add_argument("--split", choices=["train", "test"], help="only the scenarios of this split (default: all)")
    s.set_defaults(func=cmd_scenarios)

    s = sub.add_parser("render", help="draw a scenario and its demonstrations as a PNG")
    s.add_argument("scenario", help="stored scenario id or a scenario .json file")
    s.add_argument("--out", required=True, help="FILE.png")
    s.add_argument("--scale", type=int_at_least(1, MAX_RENDER_SCALE), default=3,
                   help="image pixels per map pixel (default 3)")
    s.add_argument("--no-demos", action="store_true", help="draw the scenario alone, without its demonstrations")
    # storage.formats.DEMO_SOURCES (a test holds them equal): that module loads OpenCV, the parser stays light
    s.add_argument("--source", choices=("teleop", "synthetic", "import"),
                   help="draw only the demonstrations of this source (teleop: the volunteers' drives in the app); "
                        "all are drawn in one colour")
    s.set_defaults(func=cmd_render)

    for register in _plugin_registrars():
        register(sub)
    _accept_db_after_the_command(p)
    _help_with_bounds(p)
    return p


def _help_with_bounds(parser: argparse.ArgumentParser) -> None:
    """Every parser, nested ones too, formats its help with :class:`HelpWithBounds`."""
    parser.formatter_class = HelpWithBounds
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                _help_with_bounds(child)


def _accept_db_after_the_command(parser: argparse.ArgumentParser) -> None:
    """``ganrrt scenarios --db F`` as well as ``ganrrt --db F scenarios``: every
    subcommand (nested ones too) takes ``--db`` and ``--bare``; given there,
    they win over the top-level value (the default SUPPRESS leaves it alone
    when they are not)."""
    for action in parser._actions:
        if not isinstance(action, argparse._SubParsersAction):
            continue
        for child in action.choices.values():
            has = {o for a in child._actions for o in a.option_strings}
            if "--db" not in has:
                child.add_argument("--db", default=argparse.SUPPRESS,
                                   help=f"SQLite file (default: $GANRRT_DB or ./{DEFAULT_DB}); created on first use")
            if "--bare" not in has:
                child.add_argument("--bare", action="store_true", default=argparse.SUPPRESS,
                                   help="do not load the bundled data into a database that holds no data yet")
            _accept_db_after_the_command(child)


def _plugin_registrars():
    """Subcommands owned by other modules (each exposes ``register(subparsers)``)."""
    import importlib

    out = []
    for mod in ("planner.cli", "app.server", "training.cli", "app.study_cli", "app.researcher_cli"):
        try:
            m = importlib.import_module(mod)
        except ModuleNotFoundError as e:
            if e.name == mod:
                continue
            raise
        out.append(m.register)
    return out


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CliError as e:
        print(f"ganrrt {args.command}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (`ganrrt scenarios | head`): stop quietly, as a
        # command killed by SIGPIPE would; stdout goes to devnull so that the
        # interpreter's final flush does not raise the same error again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, what a shell reports for it
    except OSError as e:
        # a file the command had to write or read: an output folder that is
        # a file, a name that is a folder, no permission, a full disk
        if isinstance(e, (FileExistsError, NotADirectoryError)) and e.filename and Path(e.filename).is_file():
            what = f"{e.filename} is a file, not a folder"  # mkdir's "File exists" does not say that
        elif e.filename and e.strerror:
            what = f"{e.filename}: {e.strerror}"
        else:
            what = str(e)
        print(f"ganrrt {args.command}: {what}", file=sys.stderr)
        return 1
    except sqlite3.Error as e:
        # the database refused a write (read-only, a full disk) or a read; every
        # write is one transaction (storage/store.py), so the failed one left nothing
        print(f"ganrrt {args.command}: --db {args.db}: {e}{_sqlite_hint(e, args.db)}", file=sys.stderr)
        return 1
    except RuntimeError as e:
        from storage.store import StoreUpgradedError  # (loaded already: the error came from it)

        if not isinstance(e, StoreUpgradedError):
            raise
        # a newer ganrrt upgraded the file while this command ran: every write is refused from then
        # on, the run's own "failed" too (it ended in two chained tracebacks, a QA pass)
        print(f"ganrrt {args.command}: --db: {e}", file=sys.stderr)
        return 1


def _sqlite_hint(e: Exception, db) -> str:
    text = str(e).lower()
    if "readonly" in text or "read-only" in text:
        from storage.store import read_only_reason

        reason = read_only_reason(db) if db else None
        return f" ({reason or 'the file or its folder is read-only'}; the write was not made)"
    if "disk is full" in text or "disk i/o" in text:
        return " (the write that failed was rolled back; nothing of it was stored)"
    return ""


if __name__ == "__main__":
    # `python -m app.cli` (how the researcher page starts a training): run the
    # module imported as app.cli, not this __main__ copy, whose CliError is
    # another class than the app.cli.CliError the subcommands raise
    from app.cli import main as _main

    sys.exit(_main())
