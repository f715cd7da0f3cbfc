"""The SQLite store: everything the app records.

One :class:`Store` owns the database file. Every logical write is one
``BEGIN IMMEDIATE`` transaction through :meth:`Store._write`, serialised by a
lock, so a crash or an error leaves all of it or none; :meth:`Store.atomic`
makes several writes one (the bundled data, a model with its run's end).
Reads use one connection per thread. SQL always travels with parameters.

The schema is numbered (``PRAGMA user_version``); :data:`MIGRATIONS` (``storage/schema.py``) are
applied in order on open, all in one transaction that holds the write lock
from reading the version on (two processes creating one file do not both
create its tables).
"""

from __future__ import annotations

import base64
import hashlib
import json
import math
import os
import random
import re
import sqlite3
import threading
import time
from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planner.scenario import Demonstration, GridMap, Scenario
from planner.scenario_cache import SCENARIOS_KEPT, ScenarioCache
from storage.checks import check_demo, check_scenario
from storage.formats import (
    Dataset,
    DatasetInvalid,
    FormatError,
    decode_map_image,
    demo_fingerprint,
    encode_map_image,
    parse_scenario,
    read_dataset,
    scenario_to_obj,
)
from storage.schema import MIGRATIONS, _schema_tables, _split_sql

BUNDLED_DIR = Path(__file__).resolve().parent.parent / "static_scenarios"
ASSIGNMENT_TTL_S = 30 * 60
"""An assignment nobody drove for this long no longer reserves its scenario."""
ACTIVE_RUN_STATUSES = ("queued", "running", "cancelling")
"""A training run in these states has, or is waiting for, a process that trains it."""
KEPT_REFUSED_ATTEMPTS = 1000
"""How many researcher sign-in attempts refused unchecked (locked, no passphrase set) are kept."""


class StoreError(RuntimeError):
    """A write the store refuses (conflicting data, unknown ids)."""


class StoreClosedError(StoreError):
    pass


class StoreUpgradedError(StoreError):
    """A write refused because a newer ganrrt has upgraded the database since this process opened
    it: every later write is refused too, until this process is restarted with the newer ganrrt."""


class StudyClosedError(StoreError):
    """A first answer to a study closed to new participants."""


class ParticipantWithdrawnError(StoreError):
    """An answer from a participant who withdrew from the study."""




ASSIGNMENT_LOADS = """SELECT s.id,
          (SELECT COUNT(*) FROM demos d WHERE d.scenario = s.id AND d.excluded_at IS NULL
              AND d.source != 'synthetic')
        + (SELECT COUNT(*) FROM assignments a WHERE a.scenario = s.id AND a.closed_at IS NULL
              AND a.assigned_at > ?) AS load
   FROM scenarios s
   WHERE s.id NOT IN (SELECT scenario FROM demos WHERE volunteer = ?)
     AND s.id NOT IN (SELECT scenario FROM assignments WHERE volunteer = ?)
   ORDER BY load, s.id"""
"""The scenarios a volunteer may be given with their load (human demos plus open assignments);
parameters: the oldest open assignment's time that still counts, the volunteer, the volunteer."""


@dataclass
class ImportReport:
    maps_added: list[str] = field(default_factory=list)
    scenarios_added: list[str] = field(default_factory=list)
    scenarios_unchanged: list[str] = field(default_factory=list)
    demos_added: int = 0
    demos_unchanged: int = 0
    demos_excluded: int = 0
    """Of those added, how many the dataset's excluded.csv lists (stored excluded)."""
    exclusions_not_applied: int = 0
    """Demos excluded.csv lists that were stored already: their stored state is kept."""
    rejected: list[FormatError] = field(default_factory=list)
    models_added: list[str] = field(default_factory=list)
    up_to_date: bool = False
    """The bundle was loaded before and has not changed: nothing was read."""
    not_read: list[str] = field(default_factory=list)
    """What the folder holds that the import passed over, with why (``Dataset.not_read``)."""

    def summary(self) -> str:
        if self.up_to_date:
            return "already loaded, unchanged"
        parts = [
            f"{len(self.maps_added)} map(s), {len(self.scenarios_added)} scenario(s), {self.demos_added} demo(s) added"
            + (f" ({self.demos_excluded} of them excluded from training, as excluded.csv says)"
               if self.demos_excluded else ""),
        ]
        if self.scenarios_unchanged or self.demos_unchanged:
            parts.append(f"{len(self.scenarios_unchanged)} scenario(s) and {self.demos_unchanged} demo(s) already stored")
        if self.exclusions_not_applied:
            parts.append(f"{self.exclusions_not_applied} demo(s) excluded.csv lists were stored already: "
                         "excluded or not, they stay as stored (exclude them on the Data tab)")
        if self.models_added:
            parts.append(f"model(s) {', '.join(self.models_added)} added")
        if self.rejected:
            parts.append(f"{len(self.rejected)} file(s) rejected")
        if self.not_read:
            parts.append("not read: " + ", ".join(self.not_read))
        return "; ".join(parts)


def folder_beside(db, kind: str) -> Path:
    """``<stem>-<kind>/`` beside the database file ``db`` (``ganrrt-training/`` beside ``ganrrt.db``):
    where the files a database's trainings, evaluations and study reports write go."""
    db = Path(db)
    return db.with_name(f"{db.stem}-{kind}")


def pid_alive(pid) -> bool:
    """Whether process ``pid`` is running on this machine (a training run's owner); not a zombie."""
    if not pid:
        return False
    try:
        os.kill(int(pid), 0)
    except (ProcessLookupError, ValueError, OverflowError):
        return False
    except PermissionError:  # exists, another user's
        return True
    # A zombie has exited, only nobody reaped it yet (in a container whose init
    # does not reap, never): its run is not being trained.
    try:
        state = Path(f"/proc/{int(pid)}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:  # gone meanwhile, or no /proc at all (not Linux)
        return not Path("/proc/self").exists()
    except (OSError, IndexError):
        return True
    return state != "Z"


def _fits_row_id(n: int) -> bool:
    """Whether ``n`` can be an SQLite row id (a signed 64-bit integer); a larger
    number typed as an id names nothing stored, it is not an error of SQLite's."""
    return -(2 ** 63) <= n < 2 ** 63


def upgrade_words(store: Store) -> str | None:
    """What to tell whoever opened ``store``, if opening it upgraded an older ganrrt's file."""
    if store.upgraded_from is None:
        return None
    return (f"upgraded {store.path} from schema version {store.upgraded_from} to {len(MIGRATIONS)} "
            "(an older ganrrt cannot open it any more)")


def _newer_than_this(path: Path, version: int) -> StoreError:
    return StoreError(f"{path} has schema version {version}, newer than this ganrrt ({len(MIGRATIONS)}); upgrade ganrrt")


def _refuse_newer_schema(conn: sqlite3.Connection, path: Path) -> None:
    """Inside a write transaction: refuse when a newer ganrrt has upgraded the database since this
    process opened it (it checked the version once, at open: an older server beside an upgrade
    went on writing without the newer tables, a QA pass). One PRAGMA, the header page is cached."""
    version = int(conn.execute("PRAGMA user_version").fetchone()[0])
    if version > len(MIGRATIONS):
        raise StoreUpgradedError(f"{path} was upgraded to schema version {version} by a newer ganrrt while this one "
                         f"(schema {len(MIGRATIONS)}) had it open; nothing was written: stop this process and "
                         "use the newer ganrrt")


SHM_DMS_BYTE = 128
"""The byte of a WAL database's -shm file that every SQLite connection holds a shared lock on
while it has the database open (the unix VFS's "dead man switch": 120 + 8 lock slots)."""


def _process_holding(path: Path) -> int | None:
    """The pid of another process that has the database at ``path`` open, None if none does (or
    this is not Linux). Read from the kernel's list of POSIX locks (``/proc/locks``), not by
    probing the -shm file: closing any descriptor of a file drops every POSIX lock the process
    holds on it, SQLite's own included (a first version did, and left this process's connection
    unseen by the next one, which rebuilt the WAL index under it: a review's finding)."""
    try:
        st = os.stat(f"{path}-shm")
        with open("/proc/locks") as f:
            table = f.read()
    except OSError:
        return None
    inode = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    for line in table.splitlines():
        # "3: POSIX  ADVISORY  READ 1234 08:01:5678 128 128" (a lock blocked behind another: "-> ...")
        parts = line.split()
        if "->" in parts or len(parts) < 8 or parts[1] != "POSIX" or parts[5] != inode:
            continue
        pid, start, end = parts[4], parts[6], parts[7]
        if int(pid) in (os.getpid(), -1) or int(start) > SHM_DMS_BYTE:
            continue
        if end == "EOF" or int(end) >= SHM_DMS_BYTE:
            return int(pid)
    return None


def _refuse_upgrade_under_another_process(path: Path, current: int) -> None:
    """Before upgrading a database another process has open: that process (an older ganrrt server,
    most likely) read the version once when it opened it and would go on writing without the new
    tables (a withdrawn participant's showings kept, answers without their showings: a QA pass)."""
    pid = _process_holding(path)
    if pid is None:
        return
    raise StoreError(f"{path} needs upgrading from schema version {current} to {len(MIGRATIONS)}, and process "
                     f"{pid} has it open (an older ganrrt server or command?), which would go on writing without "
                     "the new tables; stop it and run this again (nothing was changed)")


def _local_minute(t: float) -> str:
    """A stored time in a message, as the pages and ``ganrrt studies`` write it (``app.wording.when``:
    local time with its zone; one message wrote UTC, the other no zone)."""
    return time.strftime("%Y-%m-%d %H:%M %Z", time.localtime(float(t)))


def _now() -> float:
    return time.time()


def _map_sha(gm: GridMap) -> str:
    h = hashlib.sha256(np.ascontiguousarray(gm.image).tobytes())
    h.update(repr((gm.image.shape, gm.resolution, tuple(gm.origin), gm.negate, gm.occupied_thresh, gm.free_thresh)).encode())
    return h.hexdigest()


CASE_TWIN_SQL = {"map": "SELECT name FROM maps WHERE lower(name) = lower(?) AND name != ?",
                 "scenario": "SELECT id FROM scenarios WHERE lower(id) = lower(?) AND id != ?"}
"""A stored name differing from the one given only in letter case. (SQLite's lower() folds ASCII,
which is what scenario ids are made of.)"""


def _case_twin(conn, what: str, key: str) -> str | None:
    row = conn.execute(CASE_TWIN_SQL[what], (key, key)).fetchone()
    return None if row is None else row[0]


def _refuse_case_twin(conn, what: str, key: str) -> None:
    """A new map or scenario whose name differs from a stored one's only in letter case is refused:
    on a disk that ignores case (macOS, Windows) their files are one, and an export would write one
    over the other."""
    twin = _case_twin(conn, what, key)
    if twin is not None:
        raise StoreError(f"{what} {key!r} differs from the stored {twin!r} only in letter case, and their "
                         "files would be one on macOS or Windows; give it another name")


def _scenario_spec(scn: Scenario) -> str:
    obj = scenario_to_obj(scn, map_ref=scn.map.name)
    return json.dumps(obj, sort_keys=True)


class Store:
    """The project's SQLite database."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if str(path) == ":memory:":
            raise ValueError("Store needs a file path (connections are per thread); use a temporary file")
        if self.path.is_dir():  # SQLite says only "unable to open database file"
            raise StoreError(f"{self.path} is a folder, not a database file; give a file's path (it is created "
                             "if missing)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._wlock = threading.RLock()
        self._local = threading.local()
        self._conns: list[sqlite3.Connection] = []
        self._conns_lock = threading.Lock()
        self._closed = False
        self._use = threading.Condition()
        self._in_flight = 0
        """Reads and writes under way, in any thread: :meth:`close` waits for them."""
        self.upgraded_from: int | None = None
        """The schema version this store upgraded the file from as it opened it (None: it did not)."""
        # parsed once, for the SCENARIOS_KEPT used last (planner.scenario_cache): every one ever read
        # was kept, 1.2 GB in a server that had shown 1000 scenarios
        self._maps: ScenarioCache[str, GridMap] = ScenarioCache(SCENARIOS_KEPT, weak_keys=False)
        self._scenarios: ScenarioCache[str, tuple[str, Scenario]] = ScenarioCache(SCENARIOS_KEPT, weak_keys=False)
        try:
            self._migrate()
        except sqlite3.DatabaseError as e:  # not SQLite, a folder, unreadable, ...
            self.close()
            raise StoreError(f"{self.path}: cannot be opened as a ganrrt database ({e}{_read_only_hint(self.path)})") from None
        except StoreError:
            self.close()
            raise

    # ----------------------------------------------------------- connections

    @contextmanager
    def _in_use(self):
        """Around every use of a connection. A connection closed by one thread while another is
        inside a query on it is undefined behaviour in SQLite's C API: a server stopping while a
        page's callback was reading crashed its process with a segmentation fault (a CI run)."""
        with self._use:
            if self._closed:
                raise StoreClosedError(f"store {self.path} is closed")
            self._in_flight += 1
        try:
            yield
        finally:
            with self._use:
                self._in_flight -= 1
                if not self._in_flight:
                    self._use.notify_all()

    def _conn(self) -> sqlite3.Connection:
        if self._closed:
            raise StoreClosedError(f"store {self.path} is closed")
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(self.path, timeout=30.0, isolation_level=None, check_same_thread=False)
            conn.row_factory = sqlite3.Row
            _set_wal(conn)
            conn.execute("PRAGMA foreign_keys=ON")
            conn.execute("PRAGMA busy_timeout=30000")
            conn.execute("PRAGMA synchronous=NORMAL")
            self._local.conn = conn
            with self._conns_lock:
                self._conns.append(conn)
        return conn

    @contextmanager
    def _write(self, *, schema_checked: bool = True):
        """One logical write: an immediate transaction, all or nothing; refused once a newer
        ganrrt has upgraded the file (``schema_checked`` False: the migration, which says so itself).

        Inside another ``_write`` (or :meth:`atomic`) of this thread it joins
        that transaction; an error inside dooms the whole, even if a caller
        catches it, so that nothing half-done is committed.
        """
        with self._in_use(), self._wlock:
            conn = self._conn()
            if getattr(self._local, "depth", 0):
                self._local.depth += 1
                try:
                    yield conn
                except BaseException:
                    self._local.doomed = True
                    raise
                finally:
                    self._local.depth -= 1
                return
            conn.execute("BEGIN IMMEDIATE")
            self._local.depth, self._local.doomed = 1, False
            try:
                if schema_checked:
                    _refuse_newer_schema(conn, self.path)
                yield conn
                if self._local.doomed:
                    raise StoreError("a write inside this transaction failed; nothing of it was stored")
                conn.execute("COMMIT")
            except BaseException:
                if conn.in_transaction:  # SQLite may have rolled back itself (a full disk)
                    conn.execute("ROLLBACK")
                raise
            finally:
                self._local.depth = 0

    def atomic(self):
        """Several writes as one transaction: ``with store.atomic(): ...``."""
        return self._write()

    @contextmanager
    def snapshot(self):
        """Several reads that see one state of the database: ``with store.snapshot(): ...``.
        A read transaction: another process's commit meanwhile (an import beside an export)
        is not seen by any of them, and with WAL it does not wait. Inside a transaction of
        this thread, that one is the snapshot."""
        with self._in_use():
            conn = self._conn()
            if conn.in_transaction:
                yield
                return
            conn.execute("BEGIN")
            try:
                yield
            finally:
                if conn.in_transaction:
                    conn.execute("COMMIT")  # it only read

    def check_writable(self) -> None:
        """Raise StoreError now, naming the file, if the database cannot be written
        (a read-only file or folder): before long work whose result would be lost."""
        try:
            with self._write() as conn:
                # a write that changes nothing: on a read-only file a transaction
                # alone begins and commits fine; the first write statement fails
                conn.execute("DELETE FROM settings WHERE 0")
        except sqlite3.OperationalError as e:
            raise StoreError(f"{self.path}: cannot be written ({e}{_read_only_hint(self.path)})") from None

    def _read(self, sql: str, params=()) -> list[sqlite3.Row]:
        with self._in_use():
            return self._conn().execute(sql, params).fetchall()

    CLOSE_WAIT_S = 30.0
    """How long :meth:`close` waits for reads and writes under way in other threads."""

    def close(self) -> None:
        """Refuse new reads and writes, let those under way in other threads finish, close
        the connections. When those outlast :data:`CLOSE_WAIT_S` it leaves the connections
        open (the process is stopping: a connection closed under a query can crash it)."""
        with self._use:
            if self._closed:
                return
            self._closed = True
            if not self._use.wait_for(lambda: not self._in_flight, timeout=self.CLOSE_WAIT_S):
                return
        with self._conns_lock:
            for c in self._conns:
                try:
                    c.close()
                except sqlite3.ProgrammingError:
                    pass
            self._conns.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ----------------------------------------------------------- schema

    @property
    def schema_version(self) -> int:
        return int(self._read("PRAGMA user_version")[0][0])

    def _migrate(self) -> None:
        conn = self._conn()
        seen = int(conn.execute("PRAGMA user_version").fetchone()[0])
        if seen == len(MIGRATIONS):
            self._check_tables(conn)  # up to date: no write (a read-only database still opens)
            return
        if seen > len(MIGRATIONS):
            raise _newer_than_this(self.path, seen)
        if seen > 0:
            _refuse_upgrade_under_another_process(self.path, seen)
        with self._write(schema_checked=False):
            # read again under the write lock: another process may have just created the tables
            current = int(conn.execute("PRAGMA user_version").fetchone()[0])
            if current == 0 and conn.execute("SELECT 1 FROM sqlite_master LIMIT 1").fetchone():
                # another program's database: do not add ganrrt's tables to it
                raise StoreError(f"{self.path} is an SQLite database with tables, but not a ganrrt one; "
                                 "give --db a new file or a ganrrt database")
            if current > len(MIGRATIONS):
                raise _newer_than_this(self.path, current)
            for version in range(current + 1, len(MIGRATIONS) + 1):
                for stmt in _split_sql(MIGRATIONS[version - 1]):
                    conn.execute(stmt)
                conn.execute(f"PRAGMA user_version = {version}")
        if 0 < current < len(MIGRATIONS):
            self.upgraded_from = current
        self._check_tables(conn)

    def _check_tables(self, conn) -> None:
        """A ganrrt database missing some of its tables (dropped by hand, a damaged
        copy) is refused by name here, not by a traceback in the first query."""
        have = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        missing = sorted(_schema_tables() - have)
        if missing:
            raise StoreError(f"{self.path}: a damaged or incomplete ganrrt database: table(s) "
                             f"{', '.join(missing)} missing")

    # ----------------------------------------------------------- maps and scenarios

    def _insert_map(self, conn, gm: GridMap) -> bool:
        """Insert a map unless an identical one is stored. Conflicts raise."""
        sha = _map_sha(gm)
        row = conn.execute("SELECT sha256 FROM maps WHERE name = ?", (gm.name,)).fetchone()
        if row is not None:
            if row["sha256"] != sha:
                raise StoreError(f"map {gm.name!r} is already stored with different content; a map is named "
                                 "after its YAML file: rename the file (and the scenarios' \"map\" paths to "
                                 "it) to store it beside the other")
            return False
        _refuse_case_twin(conn, "map", gm.name)
        conn.execute(
            "INSERT INTO maps (name, image_png, resolution, origin_x, origin_y, origin_yaw, negate,"
            " occupied_thresh, free_thresh, sha256) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (gm.name, encode_map_image(gm), gm.resolution, *map(float, gm.origin), gm.negate,
             gm.occupied_thresh, gm.free_thresh, sha),
        )
        return True

    def _insert_scenario(self, conn, scn: Scenario, origin: str) -> bool:
        problems = check_scenario(scn)
        if problems:
            raise FormatError.of_problems(f"scenario {scn.id}", problems)
        self._insert_map(conn, scn.map)
        spec = _scenario_spec(scn)
        row = conn.execute("SELECT spec FROM scenarios WHERE id = ?", (scn.id,)).fetchone()
        if row is not None:
            if row["spec"] != spec:
                raise StoreError(
                    f"scenario {scn.id!r} is already stored with different content; save it under a new id"
                )
            return False
        _refuse_case_twin(conn, "scenario", scn.id)
        conn.execute(
            "INSERT INTO scenarios (id, map, spec, split, origin, created_at) VALUES (?, ?, ?, ?, ?, ?)",
            (scn.id, scn.map.name, spec, scn.split, origin, _now()),
        )
        return True

    def save_scenario(self, scn: Scenario, origin: str = "editor") -> bool:
        """Store a new scenario (and its map). Returns False if an identical one exists.

        A scenario id is never reused for different content.
        """
        with self._write() as conn:
            return self._insert_scenario(conn, scn, origin)

    def map(self, name: str) -> GridMap | None:
        cached = self._maps.get(name)
        if cached is not None:
            return cached
        rows = self._read("SELECT * FROM maps WHERE name = ?", (name,))
        if not rows:
            return None
        r = rows[0]
        # stored already: the size limit is the import's, not a reason to stop reading what was taken in
        img = decode_map_image(r["image_png"], f"map {name} in {self.path}", max_pixels=float("inf"))
        gm = GridMap(name=name, image=img, resolution=r["resolution"],
                     origin=(r["origin_x"], r["origin_y"], r["origin_yaw"]), negate=r["negate"],
                     occupied_thresh=r["occupied_thresh"], free_thresh=r["free_thresh"])
        return self._maps.put(name, gm)

    def map_names(self) -> list[str]:
        return [r["name"] for r in self._read("SELECT name FROM maps ORDER BY name")]

    def scenario(self, sid: str) -> Scenario | None:
        rows = self._read("SELECT spec, map FROM scenarios WHERE id = ?", (sid,))
        if not rows:
            return None
        spec = rows[0]["spec"]
        cached = self._scenarios.get(sid)
        if cached and cached[0] == spec:
            return cached[1]
        gm = self.map(rows[0]["map"])
        scn = parse_scenario(json.loads(spec), f"scenario {sid} in {self.path}", lambda _ref: gm)
        self._scenarios.put(sid, (spec, scn))
        return scn

    def scenario_case_twin(self, sid: str) -> str | None:
        """The stored scenario id that differs from ``sid`` only in letter case (None if none): what
        an import or a save refuses, for the Editor to say before its Save."""
        with self._in_use():
            return _case_twin(self._conn(), "scenario", sid)

    def scenario_ids(self, split: str | None = None) -> list[str]:
        if split is None:
            rows = self._read("SELECT id FROM scenarios ORDER BY id")
        else:
            rows = self._read("SELECT id FROM scenarios WHERE split = ? ORDER BY id", (split,))
        return [r["id"] for r in rows]

    def scenarios(self, split: str | None = None) -> list[Scenario]:
        return [self.scenario(sid) for sid in self.scenario_ids(split)]

    def scenario_summaries(self) -> list[dict]:
        rows = self._read(
            """SELECT s.id, s.split, s.map, s.spec,
                      (SELECT COUNT(*) FROM demos d WHERE d.scenario = s.id AND d.excluded_at IS NULL) AS demos,
                      (SELECT COUNT(*) FROM demos d WHERE d.scenario = s.id AND d.excluded_at IS NULL
                          AND d.source != 'synthetic') AS human_demos,
                      (SELECT COUNT(*) FROM demos d WHERE d.scenario = s.id AND d.excluded_at IS NULL
                          AND d.source = 'teleop') AS teleop_demos,
                      (SELECT COUNT(*) FROM demos d WHERE d.scenario = s.id
                          AND d.excluded_at IS NOT NULL) AS excluded_demos
               FROM scenarios s ORDER BY s.id"""
        )
        return [
            {"id": r["id"], "split": r["split"], "map": r["map"],
             "pedestrians": len(json.loads(r["spec"]).get("pedestrians", [])),
             "demos": r["demos"], "human_demos": r["human_demos"], "teleop_demos": r["teleop_demos"],
             "excluded_demos": r["excluded_demos"]}
            for r in rows
        ]

    # ----------------------------------------------------------- demonstrations

    def _insert_demo(self, conn, demo: Demonstration, started_at=None, finished_at=None) -> int | None:
        fp = demo_fingerprint(demo)
        if conn.execute("SELECT 1 FROM demos WHERE fingerprint = ?", (fp,)).fetchone():
            return None
        name = demo.id
        if not name or conn.execute("SELECT 1 FROM demos WHERE name = ?", (name,)).fetchone():
            base = f"{demo.scenario}__{_safe(demo.volunteer)}"
            n = conn.execute("SELECT COUNT(*) FROM demos WHERE name LIKE ? ESCAPE '\\'",
                             (_like_prefix(base) + "%",)).fetchone()[0]
            while True:
                n += 1
                name = f"{base}__{n}"
                if not conn.execute("SELECT 1 FROM demos WHERE name = ?", (name,)).fetchone():
                    break
        poses = json.dumps([[float(v) for v in row] for row in np.asarray(demo.poses)])
        cur = conn.execute(
            "INSERT INTO demos (name, scenario, volunteer, source, poses, fingerprint, started_at, finished_at,"
            " created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (name, demo.scenario, demo.volunteer, demo.source, poses, fp, started_at, finished_at, _now()),
        )
        return int(cur.lastrowid)

    def save_demo(self, demo: Demonstration, *, started_at: float | None = None,
                  finished_at: float | None = None) -> int:
        """Validate and store one demonstration; closes the volunteer's assignment
        for that scenario and deletes their draft, in the same transaction."""
        scn = self.scenario(demo.scenario)
        if scn is None:
            raise FormatError(f"demo of {demo.volunteer}", "scenario", f"unknown scenario {demo.scenario!r}")
        problems = check_demo(demo, scn)
        if problems:
            raise FormatError.of_problems(f"demo of {demo.volunteer} on {demo.scenario}", problems)
        with self._write() as conn:
            demo_id = self._insert_demo(conn, demo, started_at, finished_at)
            if demo_id is None:
                raise StoreError("this demonstration is already stored")
            conn.execute(
                "UPDATE assignments SET closed_at = ? WHERE volunteer = ? AND scenario = ? AND closed_at IS NULL",
                (_now(), demo.volunteer, demo.scenario),
            )
            conn.execute("DELETE FROM drafts WHERE volunteer = ?", (demo.volunteer,))
        return demo_id

    def _demo_from_row(self, r) -> Demonstration:
        return Demonstration(scenario=r["scenario"], volunteer=r["volunteer"], source=r["source"],
                             poses=np.array(json.loads(r["poses"]), dtype=np.float64).reshape(-1, 4),
                             id=r["name"], db_id=r["id"])

    def last_drive(self, volunteer: str) -> dict | None:
        """The volunteer's last drive recorded in the app: its scenario and when it was stored."""
        rows = self._read("SELECT scenario, created_at FROM demos WHERE volunteer = ? AND source = 'teleop' "
                          "ORDER BY id DESC LIMIT 1", (volunteer,))
        return {"scenario": rows[0]["scenario"], "created_at": float(rows[0]["created_at"])} if rows else None

    def demos(self, scenario: str | None = None, volunteer: str | None = None, source: str | None = None,
              include_excluded: bool = False, ids=None) -> list[Demonstration]:
        sql = "SELECT * FROM demos WHERE 1=1"
        params: list = []
        for col, val in (("scenario", scenario), ("volunteer", volunteer), ("source", source)):
            if val is not None:
                sql += f" AND {col} = ?"
                params.append(val)
        if ids is not None:
            ids = [int(i) for i in ids]
            sql += f" AND id IN ({','.join('?' * len(ids))})"
            params.extend(ids)
        if not include_excluded:
            sql += " AND excluded_at IS NULL"
        return [self._demo_from_row(r) for r in self._read(sql + " ORDER BY id", params)]

    def demo(self, demo_id: int) -> Demonstration | None:
        rows = self._read("SELECT * FROM demos WHERE id = ?", (int(demo_id),))
        return self._demo_from_row(rows[0]) if rows else None

    def demo_info(self, scenario: str | None = None) -> list[dict]:
        """Per-demo metadata (no poses) for listings."""
        sql = ("SELECT id, name, scenario, volunteer, source, started_at, finished_at, created_at, excluded_at,"
               " excluded_by, exclude_reason FROM demos")
        params: tuple = ()
        if scenario is not None:
            sql += " WHERE scenario = ?"
            params = (scenario,)
        return [dict(r) for r in self._read(sql + " ORDER BY id", params)]

    def exclude_demo(self, demo_id: int, by: str, reason: str = "") -> None:
        """Leave demonstration ``demo_id`` out of training and evaluation, with who and why. One
        already excluded keeps its exclusion: StoreError says by whom (a second researcher's, or a
        second server's, exclusion overwrote the first's name, time and reason)."""
        with self._write() as conn:
            cur = conn.execute(
                "UPDATE demos SET excluded_at = ?, excluded_by = ?, exclude_reason = ? WHERE id = ?"
                " AND excluded_at IS NULL", (_now(), by, reason, int(demo_id)),
            )
            if cur.rowcount != 1:
                row = conn.execute("SELECT excluded_by, excluded_at FROM demos WHERE id = ?", (int(demo_id),)).fetchone()
                if row is None:
                    raise StoreError(f"no demonstration with id {demo_id}")
                raise StoreError(f"demonstration {demo_id} was excluded already, by {row['excluded_by'] or 'someone'} "
                                 f"on {_local_minute(row['excluded_at'])}")

    def include_demo(self, demo_id: int) -> None:
        """Use demonstration ``demo_id`` again (one in use already stays so)."""
        with self._write() as conn:
            cur = conn.execute("UPDATE demos SET excluded_at = NULL, excluded_by = NULL, exclude_reason = NULL"
                               " WHERE id = ?", (int(demo_id),))
            if cur.rowcount != 1:
                raise StoreError(f"no demonstration with id {demo_id}")

    def demo_counts(self, sources=None) -> dict[str, int]:
        sql = "SELECT scenario, COUNT(*) AS n FROM demos WHERE excluded_at IS NULL"
        params: list = []
        if sources:
            sql += f" AND source IN ({','.join('?' * len(sources))})"
            params.extend(sources)
        return {r["scenario"]: r["n"] for r in self._read(sql + " GROUP BY scenario", params)}

    # ----------------------------------------------------------- people, assignments, drafts

    def ensure_person(self, pid: str, role: str) -> None:
        if role not in ("volunteer", "participant"):
            raise ValueError(f"role must be 'volunteer' or 'participant', got {role!r}")
        if not pid or len(pid) > 128:
            raise ValueError("a person id must be 1-128 characters")
        with self._write() as conn:
            conn.execute("INSERT OR IGNORE INTO people (id, role, created_at) VALUES (?, ?, ?)", (pid, role, _now()))

    def current_assignment(self, volunteer: str) -> str | None:
        rows = self._read(
            "SELECT scenario FROM assignments WHERE volunteer = ? AND closed_at IS NULL"
            " ORDER BY assigned_at DESC LIMIT 1", (volunteer,))
        return rows[0]["scenario"] if rows else None

    def assign_scenario(self, volunteer: str, among: Sequence[str] | None = None) -> str | None:
        """The volunteer's open assignment, else a new one: a scenario they have not
        driven with the fewest human demonstrations plus open assignments; ``among``: only
        these scenarios (``ganrrt serve --volunteer-scenarios``; None: every one)."""
        with self._write() as conn:
            row = conn.execute(
                "SELECT scenario FROM assignments WHERE volunteer = ? AND closed_at IS NULL"
                " ORDER BY assigned_at DESC LIMIT 1", (volunteer,)).fetchone()
            if row is not None and (among is None or row["scenario"] in among):
                return row["scenario"]
            now = _now()
            rows = conn.execute(ASSIGNMENT_LOADS, (now - ASSIGNMENT_TTL_S, volunteer, volunteer)).fetchall()
            if among is not None:
                keep = set(among)
                rows = [r for r in rows if r["id"] in keep]
            if not rows:
                return None
            least = rows[0]["load"]
            ties = [r["id"] for r in rows if r["load"] == least]
            # Among equals, the first in an order of the volunteer's own (a hash of their
            # id and the scenario's), so that volunteers don't all walk the scenarios in
            # alphabetical order. (A choice from random.Random(volunteer) drew the same
            # number every time: as the list shrank by the one just driven, it picked the
            # next one along, in alphabetical order after the first.)
            pick = min(ties, key=lambda sid: hashlib.sha256(f"{volunteer}\0{sid}".encode()).digest())
            conn.execute("INSERT INTO assignments (volunteer, scenario, assigned_at) VALUES (?, ?, ?)",
                         (volunteer, pick, now))
            return pick

    def skip_assignment(self, volunteer: str, scenario: str) -> None:
        with self._write() as conn:
            conn.execute(
                "UPDATE assignments SET closed_at = ? WHERE volunteer = ? AND scenario = ? AND closed_at IS NULL",
                (_now(), volunteer, scenario))
            conn.execute("DELETE FROM drafts WHERE volunteer = ? AND scenario = ?", (volunteer, scenario))

    def save_draft(self, volunteer: str, scenario: str, poses, started_at: float) -> None:
        data = json.dumps([[float(v) for v in row] for row in np.asarray(poses).reshape(-1, 4)])
        with self._write() as conn:
            conn.execute(
                "INSERT INTO drafts (volunteer, scenario, poses, started_at, updated_at) VALUES (?, ?, ?, ?, ?)"
                " ON CONFLICT(volunteer) DO UPDATE SET scenario = excluded.scenario, poses = excluded.poses,"
                " started_at = excluded.started_at, updated_at = excluded.updated_at",
                (volunteer, scenario, data, float(started_at), _now()),
            )

    def draft(self, volunteer: str) -> dict | None:
        rows = self._read("SELECT * FROM drafts WHERE volunteer = ?", (volunteer,))
        if not rows:
            return None
        r = rows[0]
        return {"scenario": r["scenario"], "poses": np.array(json.loads(r["poses"]), dtype=np.float64).reshape(-1, 4),
                "started_at": r["started_at"], "updated_at": r["updated_at"]}

    def delete_draft(self, volunteer: str) -> None:
        with self._write() as conn:
            conn.execute("DELETE FROM drafts WHERE volunteer = ?", (volunteer,))

    # ----------------------------------------------------------- import / export

    def import_dataset(self, ds: Dataset, origin: str = "import", *, partial: bool = False) -> ImportReport:
        """Write a validated dataset in one transaction.

        A conflict with what is stored (a scenario id or map name reused for
        other content) aborts the whole import, naming the file; with
        ``partial`` that file is rejected instead (with the scenarios on a
        rejected map and the demos of a rejected scenario) and the rest is
        written. Identical items are skipped.
        """
        rep = ImportReport(rejected=list(ds.rejected), not_read=list(ds.not_read))
        bad_maps: set[str] = set()
        bad_scenarios: set[str] = set()

        def conflict(file, field_name, e: StoreError) -> None:
            problem = FormatError(file, field_name, str(e))
            if not partial:
                raise StoreError(f"{problem}; nothing was imported") from None
            rep.rejected.append(problem)

        with self._write() as conn:
            for name, mf in sorted(ds.maps.items()):
                try:
                    added = self._insert_map(conn, mf.map)
                except StoreError as e:
                    conflict(mf.yaml_path, None, e)
                    bad_maps.add(name)
                    continue
                if added:
                    rep.maps_added.append(name)
            for sid, scn in sorted(ds.scenarios.items()):
                file = ds.scenario_files.get(sid, Path(ds.root) / "scenarios" / f"{sid}.json")
                if scn.map.name in bad_maps:
                    rep.rejected.append(FormatError(file, "map", f"its map {scn.map.name!r} was rejected"))
                    bad_scenarios.add(sid)
                    continue
                try:
                    added = self._insert_scenario(conn, scn, origin)
                except StoreError as e:
                    conflict(file, "id", e)
                    bad_scenarios.add(sid)
                    continue
                (rep.scenarios_added if added else rep.scenarios_unchanged).append(sid)
            for demo in ds.demos:
                if demo.scenario in bad_scenarios:
                    rep.rejected.append(FormatError(Path(ds.root) / "demos" / f"{demo.id}.json", "scenario",
                                                    f"its scenario {demo.scenario!r} was rejected"))
                    continue
                new_id = self._insert_demo(conn, demo)
                if new_id is None:
                    rep.demos_unchanged += 1  # stored already: its exclusion, or not, stays as it is
                    if demo.id in ds.excluded:
                        rep.exclusions_not_applied += 1
                    continue
                rep.demos_added += 1
                ex = ds.excluded.get(demo.id)
                if ex is not None:
                    conn.execute("UPDATE demos SET excluded_at = ?, excluded_by = ?, exclude_reason = ?"
                                 " WHERE id = ?", (ex.at, ex.by, ex.reason, new_id))
                    rep.demos_excluded += 1
        return rep

    def import_folder(self, root, *, partial: bool = False, origin: str = "import",
                      also_read: tuple[str, ...] = ()) -> ImportReport:
        """``also_read``: folders of ``root`` the caller reads itself (not listed as not read)."""
        try:
            ds = read_dataset(root, partial=partial, known_scenarios=self.scenario, also_read=also_read)
        except DatasetInvalid as e:
            raise DatasetInvalid(e.errors, "nothing was imported") from None
        return self.import_dataset(ds, origin=origin, partial=partial)

    BUNDLE_KEY = "bundled.sha256"

    def load_bundled(self, root: Path | None = None) -> ImportReport:
        """Import the bundled scenarios, demos and models (idempotent: skips what is stored).

        The bundle's content hash is kept in ``settings``: when it has not
        changed since the last load, nothing is re-read or re-validated.
        """
        root = Path(root or BUNDLED_DIR)
        digest = bundle_digest(root)
        key = f"{self.BUNDLE_KEY}:{root.resolve()}"
        if self._setting(key) == digest:
            rep = ImportReport()
            rep.up_to_date = True
            return rep
        with self._write() as conn:  # all of it or nothing: an interrupted load is redone whole
            rep = self.import_folder(root, origin="bundled", also_read=("models",))
            rep.models_added = self.import_model_files(sorted((root / "models").glob("*.json")))
            conn.execute("INSERT INTO settings (key, value, updated_at) VALUES (?, ?, ?)"
                         " ON CONFLICT(key) DO UPDATE SET value = excluded.value, updated_at = excluded.updated_at",
                         (key, digest, _now()))
        return rep

    def bundle_loaded(self) -> bool:
        """Whether bundled data was ever loaded into this database."""
        return bool(self._read("SELECT 1 FROM settings WHERE key LIKE ? ESCAPE '\\' LIMIT 1",
                               (_like_prefix(self.BUNDLE_KEY + ":") + "%",)))

    BUNDLE_DECLINED_KEY = "bundled.declined"

    def decline_bundle(self) -> bool:
        """``--bare`` on a database that holds nothing yet: remember that it is to hold
        only its own data, so the bundle is never loaded into it, by a later command or
        the server, even while it holds nothing else. A database with data (the bundle,
        its own, or this mark) is left as it is. True if this call recorded it."""
        if not self.holds_no_data():
            return False
        with self._write() as conn:
            conn.execute("INSERT OR IGNORE INTO settings (key, value, updated_at) VALUES (?, '1', ?)",
                         (self.BUNDLE_DECLINED_KEY, _now()))
        return True

    BARE_TOO_LATE = ("already holds the bundled data; --bare applies only to a database that holds nothing yet "
                     "(give --db a new file)")
    """What ``--bare`` says of a database :meth:`make_bare` could not keep bare."""

    def make_bare(self) -> bool:
        """``--bare`` (the CLI's and the server's): :meth:`decline_bundle`; False when the
        database already holds the bundle, which --bare cannot take out (say so, with
        :data:`BARE_TOO_LATE`)."""
        return self.decline_bundle() or not self.bundle_loaded() or self.bundle_declined()

    def bundle_declined(self) -> bool:
        return self._setting(self.BUNDLE_DECLINED_KEY) is not None

    def import_model_files(self, paths) -> list[str]:
        """Register model files (see :func:`model_file_json`) not stored yet; a kind
        without an active model gets the imported one, and so does a kind whose
        active model was trained on other feature definitions than the code
        computes (it could not plan: ``training.registry``), when the imported
        one was trained on the current ones. Returns the new refs."""
        from planner.features import feature_params_mismatch

        added = []
        for path in paths:
            try:
                obj = json.loads(Path(path).read_text(encoding="utf-8"))
                kind, weights = obj["kind"], base64.b64decode(obj["weights_b64"])
                params, demos, log, metrics = obj["params"], obj["training_demos"], obj["log"], obj["metrics"]
            except (OSError, ValueError, KeyError, TypeError) as e:
                raise FormatError(path, None, f"not a model file: {e}") from None
            same = [m for m in self.models(kind) if m["weights"] == weights]
            if same:
                model_id = same[0]["id"]
            else:
                model_id, version = self.save_model(kind, params, weights, demos, log, metrics)
                added.append(f"{kind}:{version}")
            # also for a model stored before: a kind left without an active model gets it
            active = self.active_model(kind)
            if active is None or (feature_params_mismatch(active["params"].get("feature_params"))
                                  and not feature_params_mismatch(params.get("feature_params"))):
                self.set_active_model(model_id)
        return added

    def export_folder(self, root, scenario_ids=None, include_excluded: bool = False) -> tuple[int, int]:
        """Write scenarios and their demos as a dataset folder; with ``include_excluded``
        the excluded demos too, listed with who, when and why in its ``excluded.csv``
        (an import of the folder stores them excluded again)."""
        from storage.formats import Exclusion, write_dataset

        with self.snapshot():  # the folder is one state of the database, whatever commits meanwhile
            ids = scenario_ids or self.scenario_ids()
            scenarios = [self.scenario(s) for s in ids]
            demos = [d for s in ids for d in self.demos(scenario=s, include_excluded=include_excluded)]
            info = {r["id"]: r for r in self.demo_info()} if include_excluded else {}
        excluded = [Exclusion(r["excluded_by"] or "", r["excluded_at"], r["exclude_reason"] or "")
                    if (r := info.get(d.db_id)) is not None and r["excluded_at"] is not None else None
                    for d in demos]
        write_dataset(root, scenarios, demos, excluded=excluded)
        return len(scenarios), len(demos)

    # ----------------------------------------------------------- models

    def save_model(self, kind: str, params: dict, weights: bytes, training_demos: list, log: list,
                   metrics: dict, run_id: int | None = None) -> tuple[int, int]:
        """Register a new model version (never overwrites). Returns (id, version)."""
        with self._write() as conn:
            version = conn.execute("SELECT COALESCE(MAX(version), 0) + 1 FROM models WHERE kind = ?",
                                   (kind,)).fetchone()[0]
            cur = conn.execute(
                "INSERT INTO models (kind, version, params, weights, training_demos, log, metrics, run_id,"
                " created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (kind, version, json.dumps(params), sqlite3.Binary(weights), json.dumps(training_demos),
                 finite_json(log), finite_json(metrics), run_id, _now()),
            )
            return int(cur.lastrowid), int(version)

    def _model_row(self, r) -> dict:
        return {"id": r["id"], "kind": r["kind"], "version": r["version"], "ref": f"{r['kind']}:{r['version']}",
                "params": json.loads(r["params"]), "weights": bytes(r["weights"]),
                "training_demos": json.loads(r["training_demos"]), "log": _log_records(r["log"]),
                "metrics": _numbers(json.loads(r["metrics"])), "run_id": r["run_id"], "created_at": r["created_at"]}

    def model_ref(self, model_id) -> str | None:
        """'rtirl:2' for a model's row id, as `ganrrt models` names it (the id means nothing
        to a user); None for no model."""
        m = self.model(int(model_id)) if model_id is not None else None
        return m["ref"] if m else None

    def model(self, ref) -> dict | None:
        """A model by row id (int or digits) or by 'kind:version'."""
        if isinstance(ref, int) or (isinstance(ref, str) and ref.isdigit()):
            if not _fits_row_id(int(ref)):
                return None
            rows = self._read("SELECT * FROM models WHERE id = ?", (int(ref),))
        else:
            kind, _, ver = str(ref).rpartition(":")
            if not kind or not ver.isdigit():
                raise ValueError(f"model reference {ref!r}: expected an id or 'kind:version'")
            if not _fits_row_id(int(ver)):
                return None
            rows = self._read("SELECT * FROM models WHERE kind = ? AND version = ?", (kind, int(ver)))
        return self._model_row(rows[0]) if rows else None

    def models(self, kind: str | None = None) -> list[dict]:
        if kind:
            rows = self._read("SELECT * FROM models WHERE kind = ? ORDER BY kind, version", (kind,))
        else:
            rows = self._read("SELECT * FROM models ORDER BY kind, version")
        active = {r["kind"]: r["model_id"] for r in self._read("SELECT * FROM active_models")}
        out = []
        for r in rows:
            m = self._model_row(r)
            m["active"] = active.get(m["kind"]) == m["id"]
            out.append(m)
        return out

    def set_active_model(self, model_id: int) -> None:
        with self._write() as conn:
            row = conn.execute("SELECT kind FROM models WHERE id = ?", (int(model_id),)).fetchone()
            if row is None:
                raise StoreError(f"no model with id {model_id}")
            conn.execute("INSERT INTO active_models (kind, model_id) VALUES (?, ?)"
                         " ON CONFLICT(kind) DO UPDATE SET model_id = excluded.model_id", (row["kind"], int(model_id)))

    def active_model(self, kind: str) -> dict | None:
        rows = self._read("SELECT model_id FROM active_models WHERE kind = ?", (kind,))
        return self.model(int(rows[0]["model_id"])) if rows else None

    # ----------------------------------------------------------- training runs

    def create_run(self, method: str, params: dict, epochs: int, pid: int | None = None) -> int:
        """A queued run; ``pid``: the process that is going to train it, if known."""
        with self._write() as conn:
            now = _now()
            cur = conn.execute(
                "INSERT INTO training_runs (method, params, status, epochs, pid, created_at, updated_at)"
                " VALUES (?, ?, 'queued', ?, ?, ?, ?)", (method, json.dumps(params), int(epochs), pid, now, now))
            return int(cur.lastrowid)

    def claim_run(self, run_id: int, pid: int) -> str:
        """Make process ``pid`` the one training run ``run_id`` (status 'running');
        returns the status the run had. In one transaction, so that of two
        processes resuming one run at once exactly one gets it: refused while
        another live process owns it (queued, running or cancelling under its
        pid), and for a finished run."""
        with self._write() as conn:
            row = conn.execute("SELECT status, pid, model_id FROM training_runs WHERE id = ?",
                               (int(run_id),)).fetchone()
            if row is None:
                raise StoreError(f"no training run with id {run_id}")
            if row["status"] == "finished":
                raise StoreError(f"run {run_id} has finished already (model {self.model_ref(row['model_id'])})")
            owner = row["pid"]
            if (row["status"] in ACTIVE_RUN_STATUSES and owner and int(owner) != int(pid)
                    and pid_alive(owner)):
                raise StoreError(f"run {run_id} is being trained by process {owner} already ({row['status']})")
            conn.execute("UPDATE training_runs SET status = 'running', pid = ?, error = NULL, updated_at = ?"
                         " WHERE id = ?", (int(pid), _now(), int(run_id)))
            return str(row["status"])

    def update_run(self, run_id: int, **fields) -> None:
        allowed = {"status", "epoch", "epochs", "log", "checkpoint", "model_id", "error", "pid"}
        bad = set(fields) - allowed
        if bad:
            raise ValueError(f"unknown training-run field(s): {sorted(bad)}")
        cols, vals = [], []
        for k, v in fields.items():
            cols.append(f"{k} = ?")
            vals.append(finite_json(v) if k == "log" else (sqlite3.Binary(v) if k == "checkpoint" and v is not None else v))
        cols.append("updated_at = ?")
        vals.append(_now())
        with self._write() as conn:
            cur = conn.execute(f"UPDATE training_runs SET {', '.join(cols)} WHERE id = ?", (*vals, int(run_id)))
            if cur.rowcount != 1:
                raise StoreError(f"no training run with id {run_id}")

    def run(self, run_id: int) -> dict | None:
        if not _fits_row_id(int(run_id)):
            return None
        rows = self._read("SELECT * FROM training_runs WHERE id = ?", (int(run_id),))
        if not rows:
            return None
        r = dict(rows[0])
        r["params"] = json.loads(r["params"])
        r["log"] = _log_records(r["log"])
        if r["checkpoint"] is not None:
            r["checkpoint"] = bytes(r["checkpoint"])
        return r

    def runs(self) -> list[dict]:
        rows = self._read("SELECT id, method, status, epoch, epochs, model_id, error, pid, created_at, updated_at"
                          " FROM training_runs ORDER BY id")
        return [dict(r) for r in rows]

    def run_progress(self, run_id: int) -> dict | None:
        """A training run without its checkpoint (the page polls this every second)."""
        rows = self._read("SELECT id, method, params, status, epoch, epochs, log, model_id, error, pid, created_at,"
                          " updated_at FROM training_runs WHERE id = ?", (int(run_id),))
        if not rows:
            return None
        r = dict(rows[0])
        r["params"] = json.loads(r["params"])
        r["log"] = _log_records(r["log"])
        return r

    # ----------------------------------------------------------- planned paths and evaluations

    def planned_path(self, path_id: int) -> dict | None:
        rows = self._read("SELECT * FROM planned_paths WHERE id = ?", (int(path_id),))
        if not rows:
            return None
        r = dict(rows[0])
        r["path"] = np.array(json.loads(r["path"]), dtype=np.float64).reshape(-1, 2)
        return r

    def save_eval_run(self, params: dict, results: dict) -> int:
        """Store an evaluation (``EvalResult.to_json``) as standard JSON: a metric with no value
        (NaN: no plan reached the goal; infinity: no one to keep a distance from) is written as
        null, which :meth:`eval_runs` reads back as NaN."""
        with self._write() as conn:
            cur = conn.execute("INSERT INTO eval_runs (params, results, created_at) VALUES (?, ?, ?)",
                               (finite_json(params), finite_json(results), _now()))
            return int(cur.lastrowid)

    def eval_runs(self) -> list[dict]:
        return [_eval_row(r) for r in self._read("SELECT * FROM eval_runs ORDER BY id")]

    def eval_run_summaries(self) -> list[dict]:
        """Every stored evaluation's id, params and time, oldest first, without its results
        (their per-scenario rows make an evaluation large)."""
        return [{"id": r["id"], "params": json.loads(r["params"]), "created_at": r["created_at"]}
                for r in self._read("SELECT id, params, created_at FROM eval_runs ORDER BY id")]

    def eval_run(self, eval_id: int) -> dict | None:
        rows = self._read("SELECT * FROM eval_runs WHERE id = ?", (int(eval_id),))
        return _eval_row(rows[0]) if rows else None

    def newest_eval_id(self) -> int | None:
        return self._read("SELECT max(id) AS id FROM eval_runs")[0]["id"]

    CHANGE_MARK_SQL = {
        "scenarios": "SELECT count(*), max(rowid) FROM scenarios",
        "demos": "SELECT count(*), max(id), count(excluded_at), total(excluded_at) FROM demos",
        "models": "SELECT (SELECT count(*) FROM models), (SELECT max(id) FROM models),"
                  " (SELECT group_concat(kind || '=' || model_id) FROM active_models)",
        "studies": "SELECT count(*), max(id) FROM studies",
    }
    """What the researcher's page lists, each as a few numbers that change when a row is added,
    excluded, made active or removed, by whichever process (a volunteer's drive, a terminal's
    ``ganrrt study create``): compared every second, they tell the pages to refresh that list."""

    def change_marks(self) -> dict[str, tuple]:
        return {what: tuple(self._read(sql)[0]) for what, sql in self.CHANGE_MARK_SQL.items()}

    # ----------------------------------------------------------- counts

    def holds_no_data(self) -> bool:
        """Not one row in any table: a database just created, or one whose first
        command was killed before its first transaction of data committed."""
        union = " UNION ALL ".join(f"SELECT 1 FROM {t}" for t in sorted(_schema_tables()))  # names from MIGRATIONS
        return not self._read(f"SELECT 1 FROM ({union}) LIMIT 1")

    def counts(self) -> dict[str, int]:
        out = {}
        for table in ("maps", "scenarios", "demos", "people", "models", "training_runs", "planned_paths",
                      "eval_runs", "studies", "responses", "study_participants", "drafts", "assignments"):
            out[table] = int(self._read(f"SELECT COUNT(*) FROM {table}")[0][0])  # table names are literals
        return out

    # ---- studies
    # A study (paper Section IV-B) is created once with its configuration and
    # the paths it shows, frozen together: the paths go into planned_paths
    # (purpose 'study') and their ids into the config, in one transaction, so
    # every participant sees the same paths and nothing is ever replanned.
    # Answers are one row each in `responses`, written the moment they are
    # given; `study_participants` (migration 2) records when a participant
    # started and their single completion; `study_withdrawals` (migration 6) who
    # withdrew, so that nothing more is taken from them. The store checks only what it can
    # know (ids, finality, completion); what a valid answer is belongs to
    # app.studies.

    STUDY_CODE_ALPHABET = "23456789ABCDEFGHJKLMNPQRSTUVWXYZ"
    """Join and completion codes: no 0/O or 1/I, so a code read aloud or typed is unambiguous."""
    STUDY_CODE_LENGTH = 6
    COMPLETION_CODE_LENGTH = 8

    @classmethod
    def normalise_study_code(cls, code: str) -> str:
        """Upper case, spaces and dashes removed (``"ab3-d7k"`` -> ``"AB3D7K"``)."""
        return "".join(ch for ch in str(code).upper() if ch not in " -_\t")

    def _new_code(self, conn, table: str, column: str, length: int) -> str:
        rng = random.SystemRandom()
        for _ in range(100):
            code = "".join(rng.choice(self.STUDY_CODE_ALPHABET) for _ in range(length))
            # table and column are literals of this class, never user input
            if conn.execute(f"SELECT 1 FROM {table} WHERE {column} = ?", (code,)).fetchone() is None:
                return code
        raise StoreError(f"could not find an unused code for {table}.{column}")  # 32**6 codes: practically never

    def _study_row(self, r) -> dict:
        return {"id": int(r["id"]), "code": r["code"], "name": r["name"], "config": json.loads(r["config"]),
                "created_at": r["created_at"], "closed_at": r["closed_at"]}

    def set_study_closed(self, study_id: int, closed: bool) -> dict:
        """Close a study to new participants (``closed``) or open it again; returns the study.

        A closed study takes no first answer from anyone (:meth:`record_answer`);
        participants who had started may finish. Closing a closed study keeps
        the time it was first closed.
        """
        with self._write() as conn:
            if conn.execute("SELECT 1 FROM studies WHERE id = ?", (int(study_id),)).fetchone() is None:
                raise StoreError(f"no study with id {study_id}")
            if closed:
                conn.execute("UPDATE studies SET closed_at = ? WHERE id = ? AND closed_at IS NULL",
                             (_now(), int(study_id)))
            else:
                conn.execute("UPDATE studies SET closed_at = NULL WHERE id = ?", (int(study_id),))
        return self.study(int(study_id))

    def create_study(self, name: str, config: dict, paths: list[dict]) -> dict:
        """Store a study with its frozen paths; returns the study record.

        ``paths``: one dict per path, with ``scenario``, ``planner`` and
        ``path`` (``(N, 2)`` points), and optionally ``model_id``, ``seed``,
        ``nodes``, ``cost``, ``time_s``. Each becomes a planned_paths row with
        purpose 'study'; the stored config is ``config`` plus
        ``path_ids = {scenario: {planner: planned_path id}}``. A join code is
        drawn from :attr:`STUDY_CODE_ALPHABET`. All of it is one transaction.
        """
        name = str(name).strip()
        if not name:
            raise ValueError("name: a study needs a name")
        if "path_ids" in config:
            raise ValueError("config: 'path_ids' is written by the store")
        seen = set()
        for i, p in enumerate(paths):
            for key in ("scenario", "planner", "path"):
                if key not in p:
                    raise ValueError(f"paths[{i}]: missing {key!r}")
            if (p["scenario"], p["planner"]) in seen:
                raise ValueError(f"paths[{i}]: a second {p['planner']} path for scenario {p['scenario']!r}")
            seen.add((p["scenario"], p["planner"]))
            if len(np.asarray(p["path"]).reshape(-1, 2)) < 2:
                raise ValueError(f"paths[{i}]: the {p['planner']} path for {p['scenario']!r} has fewer than 2 points")
        with self._write() as conn:
            now = _now()
            path_ids: dict[str, dict[str, int]] = {}
            for p in paths:
                if conn.execute("SELECT 1 FROM scenarios WHERE id = ?", (p["scenario"],)).fetchone() is None:
                    raise StoreError(f"unknown scenario {p['scenario']!r}")
                cur = conn.execute(
                    "INSERT INTO planned_paths (scenario, planner, model_id, seed, nodes, cost, time_s, path, purpose,"
                    " created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, 'study', ?)",
                    (p["scenario"], p["planner"], p.get("model_id"), p.get("seed"), p.get("nodes"), p.get("cost"),
                     p.get("time_s"),
                     json.dumps([[float(x), float(y)] for x, y in np.asarray(p["path"]).reshape(-1, 2)]), now))
                path_ids.setdefault(p["scenario"], {})[p["planner"]] = int(cur.lastrowid)
            stored = dict(config, path_ids=path_ids)
            code = self._new_code(conn, "studies", "code", self.STUDY_CODE_LENGTH)
            cur = conn.execute("INSERT INTO studies (code, name, config, created_at) VALUES (?, ?, ?, ?)",
                               (code, name, json.dumps(stored, sort_keys=True), now))
            study_id = int(cur.lastrowid)
        return self.study(study_id)

    def study(self, ref) -> dict | None:
        """A study by id (int or digits) or by join code (any case, dashes and spaces ignored)."""
        if isinstance(ref, int) or (isinstance(ref, str) and ref.strip().isdigit()):
            if not _fits_row_id(int(ref)):
                return None
            rows = self._read("SELECT * FROM studies WHERE id = ?", (int(ref),))
        else:
            rows = self._read("SELECT * FROM studies WHERE code = ?", (self.normalise_study_code(ref),))
        return self._study_row(rows[0]) if rows else None

    def studies(self) -> list[dict]:
        """Every study with ``participants_started`` and ``participants_finished``."""
        rows = self._read(
            """SELECT s.*,
                      (SELECT COUNT(*) FROM study_participants p WHERE p.study_id = s.id) AS started,
                      (SELECT COUNT(*) FROM study_participants p WHERE p.study_id = s.id
                          AND p.completed_at IS NOT NULL) AS finished
               FROM studies s ORDER BY s.id""")
        out = []
        for r in rows:
            rec = self._study_row(r)
            rec["participants_started"] = int(r["started"])
            rec["participants_finished"] = int(r["finished"])
            out.append(rec)
        return out

    def _check_participant_id(self, participant: str) -> None:
        if not isinstance(participant, str) or not participant or len(participant) > 128:
            raise ValueError("participant: an id must be a string of 1-128 characters")

    def record_answer(self, study_id: int, participant: str, stage: str, trial: str, answer, shown,
                      shown_at: float | None = None, first_shown_at: float | None = None,
                      times_shown: int | None = None) -> dict:
        """Store one answer now, with the order it was shown in and when it was shown (``shown_at``
        the last time, ``first_shown_at`` the first, ``times_shown`` how often: a page reloaded on
        the step showed it again).

        Idempotent per (study, participant, stage, trial): giving the same
        answer again (a retried request) returns the stored row unchanged; a
        different answer to an answered trial raises :class:`StoreError`
        (answers are final). After the participant's completion no answer is
        accepted. The first answer registers the participant as started; a
        closed study (:meth:`set_study_closed`) refuses it.
        ``answer`` and ``shown`` must be JSON-serialisable.
        """
        self._check_participant_id(participant)
        if not stage or not trial:
            raise ValueError("stage and trial must be non-empty")
        answer_json = json.dumps(answer, sort_keys=True)
        shown_json = json.dumps(shown)
        with self._write() as conn:
            study = conn.execute("SELECT closed_at FROM studies WHERE id = ?", (int(study_id),)).fetchone()
            if study is None:
                raise StoreError(f"no study with id {study_id}")
            part = conn.execute("SELECT completed_at FROM study_participants WHERE study_id = ? AND participant = ?",
                                (int(study_id), participant)).fetchone()
            if part is not None and part["completed_at"] is not None:
                raise StoreError(f"participant {participant!r} has completed study {study_id}; "
                                 f"no further answers are accepted")
            if part is None and self._withdrawn_at(conn, study_id, participant) is not None:
                raise ParticipantWithdrawnError(f"participant {participant!r} withdrew from study {study_id}; "
                                                f"nothing more is stored from them")
            if part is None and study["closed_at"] is not None:
                raise StudyClosedError(f"study {study_id} is closed: it takes no new participants")
            old = conn.execute(
                "SELECT * FROM responses WHERE study_id = ? AND participant = ? AND stage = ? AND trial = ?",
                (int(study_id), participant, stage, trial)).fetchone()
            if old is not None:
                if old["answer"] != answer_json or old["shown"] != shown_json:
                    raise StoreError(f"participant {participant!r} already answered {stage}/{trial} in study "
                                     f"{study_id}; answers are final")
                return self._response_row(old)
            now = _now()
            # the showings noted before (note_showing), over a server restart too: the answer takes them
            # (a scenario may be a trial of two stages)
            where = "WHERE study_id = ? AND participant = ? AND stage = ? AND trial = ?"
            key = (int(study_id), participant, stage, trial)
            seen = conn.execute(f"SELECT first_shown_at, times_shown FROM study_showings {where}", key).fetchone()
            if seen is not None:
                first_shown_at = seen["first_shown_at"] if first_shown_at is None else min(first_shown_at,
                                                                                             seen["first_shown_at"])
                times_shown = max(int(times_shown or 0), int(seen["times_shown"]))
                conn.execute(f"DELETE FROM study_showings {where}", key)
            if part is None:
                conn.execute("INSERT INTO study_participants (study_id, participant, started_at) VALUES (?, ?, ?)",
                             (int(study_id), participant, now if shown_at is None else min(float(shown_at), now)))
                conn.execute("INSERT OR IGNORE INTO people (id, role, created_at) VALUES (?, 'participant', ?)",
                             (participant, now))
            cur = conn.execute(
                "INSERT INTO responses (study_id, participant, stage, trial, answer, shown, shown_at, answered_at,"
                " first_shown_at, times_shown) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (int(study_id), participant, stage, trial, answer_json, shown_json,
                 None if shown_at is None else float(shown_at), now,
                 None if first_shown_at is None else min(float(first_shown_at), now),
                 None if times_shown is None else int(times_shown)))
            row = conn.execute("SELECT * FROM responses WHERE id = ?", (int(cur.lastrowid),)).fetchone()
            return self._response_row(row)

    def note_showing(self, study_id: int, participant: str, stage: str, trial: str, at: float) -> None:
        """A step not answered yet was put on the participant's screen at ``at`` (a reload or a
        reconnect shows it again); :meth:`record_answer` stores the first time and the count."""
        self._check_participant_id(participant)
        with self._write() as conn:
            conn.execute("INSERT INTO study_showings (study_id, participant, stage, trial, first_shown_at, times_shown)"
                         " VALUES (?, ?, ?, ?, ?, 1) ON CONFLICT (study_id, participant, stage, trial) DO UPDATE SET"
                         " times_shown = times_shown + 1, first_shown_at = min(first_shown_at, excluded.first_shown_at)",
                         (int(study_id), participant, stage, trial, float(at)))

    def _response_row(self, r) -> dict:
        return {"id": int(r["id"]), "study_id": int(r["study_id"]), "participant": r["participant"],
                "stage": r["stage"], "trial": r["trial"], "answer": json.loads(r["answer"]),
                "shown": json.loads(r["shown"]), "shown_at": r["shown_at"], "answered_at": r["answered_at"],
                "first_shown_at": r["first_shown_at"], "times_shown": r["times_shown"]}

    def answers(self, study_id: int, participant: str | None = None) -> list[dict]:
        """A study's answers (one participant's, or everyone's) in the order they were given."""
        if participant is None:
            rows = self._read("SELECT * FROM responses WHERE study_id = ? ORDER BY answered_at, id", (int(study_id),))
        else:
            rows = self._read("SELECT * FROM responses WHERE study_id = ? AND participant = ?"
                              " ORDER BY answered_at, id", (int(study_id), participant))
        return [self._response_row(r) for r in rows]

    def _participant_row(self, r) -> dict:
        return {"study_id": int(r["study_id"]), "participant": r["participant"], "started_at": r["started_at"],
                "completed_at": r["completed_at"], "completion_code": r["completion_code"]}

    def study_participant(self, study_id: int, participant: str) -> dict | None:
        """``started_at``, ``completed_at`` and ``completion_code`` of one participant (None before any answer)."""
        rows = self._read("SELECT * FROM study_participants WHERE study_id = ? AND participant = ?",
                          (int(study_id), participant))
        return self._participant_row(rows[0]) if rows else None

    def study_participants(self, study_id: int) -> list[dict]:
        rows = self._read("SELECT * FROM study_participants WHERE study_id = ? ORDER BY started_at, participant",
                          (int(study_id),))
        return [self._participant_row(r) for r in rows]

    def complete_participant(self, study_id: int, participant: str) -> str:
        """Mark the participant finished and return their completion code.

        One completion per participant id per study: a second call raises
        :class:`StoreError`, as does completing someone who never answered.
        """
        self._check_participant_id(participant)
        with self._write() as conn:
            if conn.execute("SELECT 1 FROM studies WHERE id = ?", (int(study_id),)).fetchone() is None:
                raise StoreError(f"no study with id {study_id}")
            part = conn.execute("SELECT completed_at FROM study_participants WHERE study_id = ? AND participant = ?",
                                (int(study_id), participant)).fetchone()
            if part is None:
                raise StoreError(f"participant {participant!r} has not answered anything in study {study_id}")
            if part["completed_at"] is not None:
                raise StoreError(f"participant {participant!r} has already completed study {study_id}; "
                                 f"a participant id completes a study once")
            code = self._new_code(conn, "study_participants", "completion_code", self.COMPLETION_CODE_LENGTH)
            conn.execute("UPDATE study_participants SET completed_at = ?, completion_code = ?"
                         " WHERE study_id = ? AND participant = ?", (_now(), code, int(study_id), participant))
            return code

    def _find_participant(self, conn, study_id: int, who: str):
        """The study's participant with the id or completion code ``who`` (None if none)."""
        who = str(who).strip()
        if conn.execute("SELECT 1 FROM studies WHERE id = ?", (int(study_id),)).fetchone() is None:
            raise StoreError(f"no study with id {study_id}")
        return conn.execute("SELECT * FROM study_participants WHERE study_id = ?"
                            " AND (participant = ? OR completion_code = ?)",
                            (int(study_id), who, self.normalise_study_code(who))).fetchone()

    def find_participant(self, study_id: int, who: str) -> dict | None:
        """One participant of a study found by their id or completion code, with ``answers``
        (how many are stored); None when the study has no such participant (one who withdrew has
        none either: :meth:`withdrawal` says when)."""
        with self.snapshot():
            conn = self._conn()
            row = self._find_participant(conn, study_id, who)
            if row is None:
                return None
            n = conn.execute("SELECT COUNT(*) FROM responses WHERE study_id = ? AND participant = ?",
                             (int(study_id), row["participant"])).fetchone()[0]
            return {**self._participant_row(row), "answers": int(n)}

    @classmethod
    def _code_sha(cls, code: str) -> str:
        return hashlib.sha256(cls.normalise_study_code(code).encode()).hexdigest()

    @classmethod
    def _withdrawn_at(cls, conn, study_id: int, who: str) -> float | None:
        row = conn.execute("SELECT withdrawn_at FROM study_withdrawals WHERE study_id = ?"
                           " AND (participant = ? OR code_sha256 = ?)",
                           (int(study_id), str(who).strip(), cls._code_sha(who))).fetchone()
        return None if row is None else row["withdrawn_at"]

    def withdrawal(self, study_id: int, participant: str) -> float | None:
        """When ``participant`` (their id, or the completion code they were given) withdrew from the
        study (None if they did not)."""
        with self._in_use():
            return self._withdrawn_at(self._conn(), study_id, participant)

    def withdrawal_count(self, study_id: int) -> int:
        """How many participants withdrew from the study (their answers deleted)."""
        return int(self._read("SELECT COUNT(*) FROM study_withdrawals WHERE study_id = ?", (int(study_id),))[0][0])

    def withdraw_participant(self, study_id: int, who: str) -> tuple[str, int]:
        """Delete everything one participant gave a study: their answers and their start and
        completion, in one transaction, and note that they withdrew (their anonymous id only,
        so that :meth:`record_answer` takes nothing more from them, also from a page of theirs
        still open). ``who``: their participant id (the page shows it on the
        study's first screen) or their completion code (shown at the end). Returns (participant
        id, answers deleted); raises :class:`StoreError` naming ``who`` when the study has no
        such participant. The study's report is computed from what is stored, so it leaves them
        out from then on."""
        who = str(who).strip()
        with self._write() as conn:
            row = self._find_participant(conn, study_id, who)
            if row is None:
                # named by its join code, as the researcher knows it (its row id said little)
                code = conn.execute("SELECT code FROM studies WHERE id = ?", (int(study_id),)).fetchone()[0]
                gone = self._withdrawn_at(conn, study_id, who)
                if gone is not None:
                    raise StoreError(f"participant {who!r} withdrew from study {code} already "
                                     f"({_local_minute(gone)}); "
                                     f"their answers are deleted")
                raise StoreError(f"study {code} has no participant with the id or completion code {who!r}")
            participant = row["participant"]
            n = conn.execute("DELETE FROM responses WHERE study_id = ? AND participant = ?",
                             (int(study_id), participant)).rowcount
            conn.execute("DELETE FROM study_showings WHERE study_id = ? AND participant = ?",
                         (int(study_id), participant))
            conn.execute("DELETE FROM study_participants WHERE study_id = ? AND participant = ?",
                         (int(study_id), participant))
            code_sha = self._code_sha(row["completion_code"]) if row["completion_code"] else None
            conn.execute("INSERT OR REPLACE INTO study_withdrawals (study_id, participant, withdrawn_at, code_sha256)"
                         " VALUES (?, ?, ?, ?)", (int(study_id), participant, _now(), code_sha))
            return participant, int(n)

    # ---- end of studies

    # ---- researcher
    # The researcher's page (app/researcher.py) opens with one passphrase,
    # kept here only as a salted scrypt hash in `settings` (migration 3).
    # Every sign-in attempt is a row of `researcher_attempts`: who tried, from
    # which client, and the outcome; so is every session a reload resumed
    # ('resumed', migration 4: a token, not a passphrase, so it neither counts
    # as a failure nor clears a client's failures), and every `ganrrt researcher unlock`
    # ('unlock', migration 9: failures before it stop counting). That table is both the audit log of
    # failed attempts and what the page's rate limits count; the limits
    # themselves (how many failures in which window) belong to the app.

    RESEARCHER_PASSPHRASE_KEY = "researcher.passphrase"
    PASSPHRASE_MIN_LENGTH = 8
    SCRYPT_PARAMS = {"n": 2**14, "r": 8, "p": 1}
    """About 16 MiB and some 50 ms per check: cheap for one sign-in, slow for guessing."""
    RESEARCHER_OUTCOMES = ("ok", "wrong", "locked", "unset", "resumed", "unlock")

    def _setting(self, key: str) -> str | None:
        rows = self._read("SELECT value FROM settings WHERE key = ?", (key,))
        return rows[0]["value"] if rows else None

    @staticmethod
    def _scrypt(passphrase: str, salt: bytes, n: int, r: int, p: int, dklen: int = 32) -> bytes:
        import unicodedata

        # NFC, so the same passphrase typed on another keyboard or system matches.
        data = unicodedata.normalize("NFC", passphrase).encode("utf-8")
        return hashlib.scrypt(data, salt=salt, n=n, r=r, p=p, dklen=dklen, maxmem=128 * 1024 * 1024)

    def set_researcher_passphrase(self, passphrase: str) -> None:
        """Store a new researcher passphrase (its salted scrypt hash; the text is never kept)."""
        import os

        if not isinstance(passphrase, str):
            raise ValueError("passphrase: expected text")
        if len(passphrase) < self.PASSPHRASE_MIN_LENGTH:
            raise ValueError(f"passphrase: use at least {self.PASSPHRASE_MIN_LENGTH} characters "
                             f"(got {len(passphrase)})")
        if passphrase != passphrase.strip():
            raise ValueError("passphrase: must not begin or end with a space or a line break")
        salt = os.urandom(16)
        params = dict(self.SCRYPT_PARAMS)
        digest = self._scrypt(passphrase, salt, **params)
        value = json.dumps({"scheme": "scrypt", **params, "salt": salt.hex(), "hash": digest.hex()})
        with self._write() as conn:
            conn.execute("INSERT INTO settings (key, value, updated_at) VALUES (?, ?, ?)"
                         " ON CONFLICT(key) DO UPDATE SET value = excluded.value, updated_at = excluded.updated_at",
                         (self.RESEARCHER_PASSPHRASE_KEY, value, _now()))

    def researcher_passphrase_set(self) -> bool:
        return self._setting(self.RESEARCHER_PASSPHRASE_KEY) is not None

    def researcher_passphrase_version(self) -> str | None:
        """A short digest of the stored passphrase record (None while none is set):
        it changes whenever the passphrase is set again (a new salt each time)."""
        raw = self._setting(self.RESEARCHER_PASSPHRASE_KEY)
        return None if raw is None else hashlib.sha256(raw.encode()).hexdigest()[:16]

    def verify_researcher_passphrase(self, passphrase: str) -> bool:
        """Whether ``passphrase`` is the researcher passphrase (False while none is set)."""
        import hmac

        raw = self._setting(self.RESEARCHER_PASSPHRASE_KEY)
        if raw is None or not isinstance(passphrase, str):
            return False
        rec = json.loads(raw)
        if rec.get("scheme") != "scrypt":
            raise StoreError(f"the researcher passphrase is stored with an unknown scheme {rec.get('scheme')!r}; "
                             f"set it again with `ganrrt researcher set-passphrase`")
        expected = bytes.fromhex(rec["hash"])
        digest = self._scrypt(passphrase, bytes.fromhex(rec["salt"]), int(rec["n"]), int(rec["r"]), int(rec["p"]),
                              dklen=len(expected))
        return hmac.compare_digest(digest, expected)

    def record_researcher_attempt(self, client: str, outcome: str, name: str = "", at: float | None = None) -> None:
        """Log one sign-in attempt: ``outcome`` is 'ok', 'wrong' (passphrase),
        'locked' (refused by the rate limit, not checked), 'unset' (no passphrase set) or
        'resumed' (a reload continued a signed-in session with its token); 'unlock' is
        :meth:`unlock_researcher_sign_in`'s."""
        if outcome not in self.RESEARCHER_OUTCOMES:
            raise ValueError(f"outcome: one of {', '.join(self.RESEARCHER_OUTCOMES)}, got {outcome!r}")
        with self._write() as conn:
            conn.execute("INSERT INTO researcher_attempts (at, client, name, outcome) VALUES (?, ?, ?, ?)",
                         (_now() if at is None else float(at), str(client)[:200], str(name)[:200], outcome))
            if outcome in ("locked", "unset"):
                # Refused before any passphrase was checked: anyone can send them as fast as they
                # click (300 rows in 5 s from one script), so only the newest are kept. Wrong
                # passphrases are bounded by the lock, and they and sign-ins are kept in full.
                conn.execute("DELETE FROM researcher_attempts WHERE outcome IN ('locked', 'unset') AND id <="
                             " (SELECT id FROM researcher_attempts WHERE outcome IN ('locked', 'unset')"
                             " ORDER BY id DESC LIMIT 1 OFFSET ?)", (KEPT_REFUSED_ATTEMPTS,))

    _AFTER_UNLOCK = " AND id > COALESCE((SELECT MAX(id) FROM researcher_attempts WHERE outcome = 'unlock'), 0)"

    def researcher_failures(self, since: float, client: str | None = None) -> list[float]:
        """Times (oldest first) of wrong passphrases at or after ``since`` and after the latest
        'unlock': from everyone, or from one client after its last successful sign-in."""
        if client is None:
            rows = self._read("SELECT at FROM researcher_attempts WHERE outcome = 'wrong' AND at >= ?"
                              + self._AFTER_UNLOCK + " ORDER BY at", (float(since),))
        else:
            rows = self._read(
                "SELECT at FROM researcher_attempts WHERE outcome = 'wrong' AND client = ? AND at >= ?"
                " AND at > COALESCE((SELECT MAX(at) FROM researcher_attempts WHERE client = ? AND outcome = 'ok'),"
                " -1)" + self._AFTER_UNLOCK + " ORDER BY at", (str(client), float(since), str(client)))
        return [float(r["at"]) for r in rows]

    def researcher_signed_in_before(self, client: str, since: float) -> bool:
        """Whether ``client`` signed in with the passphrase ('ok') at or after ``since``."""
        return bool(self._read("SELECT 1 FROM researcher_attempts WHERE client = ? AND outcome = 'ok' AND at >= ?"
                               " LIMIT 1", (str(client), float(since))))

    def unlock_researcher_sign_in(self, since: float, by: str = "") -> int:
        """Log an 'unlock' (client ``cli``, name ``by``): the wrong passphrases logged before it no
        longer count for the limits, and stay in the log. Returns how many of those counted, from
        ``since`` on."""
        with self._write() as conn:
            n = conn.execute("SELECT COUNT(*) FROM researcher_attempts WHERE outcome = 'wrong' AND at >= ?"
                             + self._AFTER_UNLOCK, (float(since),)).fetchone()[0]
            conn.execute("INSERT INTO researcher_attempts (at, client, name, outcome) VALUES (?, 'cli', ?, 'unlock')",
                         (_now(), str(by)[:200]))
        return int(n)

    def researcher_attempts(self, limit: int = 100, failed_only: bool = False) -> list[dict]:
        """The latest sign-in attempts (and resumed sessions, unlocks), newest first; ``failed_only``:
        those that did not get in, and the unlocks (where the counting of failures starts again)."""
        where = " WHERE outcome NOT IN ('ok', 'resumed')" if failed_only else ""
        rows = self._read(f"SELECT * FROM researcher_attempts{where} ORDER BY at DESC, id DESC LIMIT ?",
                          (int(limit),))
        return [dict(r) for r in rows]

    # ---- end of researcher


def bundle_digest(root: Path) -> str:
    """sha256 over the names and bytes of every file of a dataset folder."""
    h = hashlib.sha256()
    for p in sorted(q for q in Path(root).rglob("*") if q.is_file() and q.suffix in (".json", ".yaml", ".yml", ".png", ".pgm")):
        h.update(str(p.relative_to(root)).encode() + b"\0")
        h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def model_file_json(rec: dict) -> str:
    """A stored model as a self-contained JSON file (what static_scenarios/models/ ships)."""
    obj = {"kind": rec["kind"], "params": rec["params"], "training_demos": rec["training_demos"],
           "metrics": rec["metrics"], "log": rec["log"],
           "weights_b64": base64.b64encode(bytes(rec["weights"])).decode("ascii")}
    return finite_json(obj, indent=1, sort_keys=True) + "\n"


def finite_json(obj, **kw) -> str:
    """``obj`` as standard JSON: a float with no value (NaN, as epoch 1's class change, or a
    metric over no plans) is written as null. Python's json writes NaN, which is not JSON:
    SQLite's json functions, jq and browsers refuse the whole text."""
    return json.dumps(_nulls_for_nonfinite(obj), allow_nan=False, **kw)


def _nulls_for_nonfinite(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _nulls_for_nonfinite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_nulls_for_nonfinite(v) for v in obj]
    return obj


def _numbers(record: dict) -> dict:
    """A training log's epoch record or a model's metrics, read back: their values are numbers
    and flags, so a null is a number with no value, NaN again for the code that reads them."""
    return {k: math.nan if v is None else v for k, v in record.items()}


def _log_records(text: str) -> list[dict]:
    return [_numbers(r) for r in json.loads(text)]


def _eval_row(r: sqlite3.Row) -> dict:
    return {"id": r["id"], "params": json.loads(r["params"]), "results": _eval_results(r["results"]),
            "created_at": r["created_at"]}


def _eval_results(text: str) -> dict:
    """An evaluation read back: its table's (mean, sd) pairs and its per-plan rows hold numbers
    (and strings), so a null there is NaN; ``params`` keeps its nulls (a planner with no model)."""
    def pairs(row):
        if not isinstance(row, dict):
            return row
        return {m: [math.nan if v is None else v for v in pair] if isinstance(pair, list) else pair
                for m, pair in row.items()}

    res = json.loads(text)
    if isinstance(res.get("table"), dict):
        res["table"] = {p: pairs(row) for p, row in res["table"].items()}
    if isinstance(res.get("per_scenario"), list):
        res["per_scenario"] = [_numbers(r) if isinstance(r, dict) else r for r in res["per_scenario"]]
    return res


def _safe(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "-", s)[:40] or "anon"


def _set_wal(conn: sqlite3.Connection, wait: float = 10.0) -> None:
    """WAL mode, waiting for a process that is switching the same new file to it:
    the switch takes an exclusive lock that SQLite's busy timeout does not wait for
    ("database is locked" at once, when several processes open a new file together)."""
    deadline = time.monotonic() + wait
    while True:
        try:
            conn.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as e:
            if "locked" not in str(e) or time.monotonic() > deadline:
                raise
            time.sleep(0.02)


def read_only_reason(path: Path | str) -> str | None:
    """Which file keeps SQLite from writing the database at ``path``, in words (None: none of
    them is read-only). SQLite's "attempt to write a readonly database" says none of it, and
    its -wal and -shm files beside the database count too: a reader of a read-only database
    leaves them read-only (SQLite gives them the database's permissions), and they go on
    refusing writes after the database itself has been made writable again."""
    path = Path(path)
    folder = path.resolve().parent
    if not os.access(folder, os.W_OK):
        return f"its folder {folder} is not writable, and SQLite keeps files beside the database"
    if path.exists() and not os.access(path, os.W_OK):
        return "the file is read-only"
    stuck = [p.name for p in (path.with_name(path.name + "-wal"), path.with_name(path.name + "-shm"))
             if p.exists() and not os.access(p, os.W_OK)]
    if stuck:
        return (f"{' and '.join(stuck)} beside it {'is' if len(stuck) == 1 else 'are'} read-only: SQLite's own "
                "files, left so by a reader while the database was read-only; make them writable as the "
                "database is (do not delete the -wal file: it may hold stored data)")
    return None


def _read_only_hint(path: Path) -> str:
    """The read-only file named, after SQLite's own words."""
    reason = read_only_reason(path)
    return f"; {reason}" if reason else ""


def _like_prefix(s: str) -> str:
    return s.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
