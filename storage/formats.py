"""Reading and writing the interchange formats of ``docs/formats.md``.

Maps are ROS map_server YAML + an 8-bit grayscale image; scenarios and
demonstrations are JSON; a dataset folder holds ``maps/``, ``scenarios/``
and ``demos/``. Every problem is reported as a :class:`FormatError` naming
the file and the field, and a dataset is validated as a whole before
anyone writes anything from it.
"""

from __future__ import annotations

import csv
import datetime as _dt
import hashlib
import io
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from planner.scenario import GOAL_TOLERANCE, Demonstration, GridMap, Pedestrian, Pose, Scenario
from storage.checks import check_demo, check_scenario

ID_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
DEMO_SOURCES = ("teleop", "synthetic", "import")
EXCLUDED_FILE = "excluded.csv"
"""Optional, at a dataset's top: the demonstrations a researcher excluded from training."""
EXCLUDED_COLUMNS = ("demo", "excluded_by", "excluded_at", "reason")


@dataclass(frozen=True)
class Exclusion:
    """Why a demonstration is left out of training: who, when (epoch s), and the reason given."""

    by: str
    at: float
    reason: str = ""


class FormatError(ValueError):
    """A problem in one file, naming the field; ``more``: the file's further problems, as
    (field, message), when the checks found several (each is named, so one round of fixes
    can mend them all)."""

    def __init__(self, file: str | Path, field: str | None, message: str,
                 more: tuple[tuple[str | None, str], ...] = ()):
        self.file = str(file)
        self.field = field
        self.message = message
        self.more = tuple(more)
        text = f"{self.file}: {_problem_text(field, message)}"
        if self.more:
            text += "; " + "; ".join(_problem_text(f, m) for f, m in self.more)
        super().__init__(text)

    @classmethod
    def of_problems(cls, file: str | Path, problems) -> FormatError:
        """All of a check's (field, message) problems in one error."""
        (field, message), *more = problems
        return cls(file, field, message, tuple(more))


def _problem_text(field: str | None, message: str) -> str:
    return f"field '{field}': {message}" if field else message


class DatasetInvalid(ValueError):
    """A dataset folder with at least one invalid file; nothing was written.

    ``consequence`` says what the caller did not do (an import: "nothing was
    imported"); reading a folder to train or evaluate on writes nothing anyway.
    """

    def __init__(self, errors: list[FormatError], consequence: str | None = None):
        self.errors = errors
        lines = "\n".join(f"  {e}" for e in errors)
        super().__init__(f"{len(errors)} invalid file(s)" + (f"; {consequence}" if consequence else "") + f":\n{lines}")


# --------------------------------------------------------------------------- fields


class _Fields:
    """Typed access to a JSON/YAML object that names the file and field of each problem.

    Problems are collected, not raised, so that one reading names all of a file's
    problems (fix them in one round, not one import per mistake): a getter whose value
    is missing or of the wrong kind records why and returns None; :meth:`raise_problems`
    raises them together. The objects read from one file share one list. A value that
    is not an object gives a view whose getters return None without a word (its
    problem is said once, where it was read)."""

    MAX_NAMED = 12
    """Problems named one by one per file; the rest are counted (a demo of 5000 bad rows)."""

    def __init__(self, file, obj, prefix: str = "", problems: list | None = None):
        self.file, self.obj, self.prefix = file, obj, prefix
        self.problems: list[tuple[str | None, str]] = [] if problems is None else problems
        self._silent = False

    def _name(self, key) -> str:
        if isinstance(key, int):
            return f"{self.prefix}[{key}]"
        return f"{self.prefix}.{key}" if self.prefix else str(key)

    def problem(self, key, message) -> None:
        """Record a problem of field ``key`` (None: of this object)."""
        self.problems.append((self._name(key) if key is not None else (self.prefix or None), message))

    def absorb(self, e: FormatError) -> None:
        """Record a FormatError raised by a helper (a lookup, an image decoder) among this file's problems."""
        if str(Path(e.file)) == str(Path(self.file)):
            self.problems.extend([(e.field, e.message), *e.more])
        else:
            self.problems.append((None, str(e)))

    def looked_up(self, lookup, ref, key: str, unknown: str | None = None):
        """``lookup(ref)``, a FormatError it raises recorded among this file's problems (None
        then), and ``unknown`` recorded at ``key`` when it finds nothing."""
        try:
            got = lookup(ref)
        except FormatError as e:
            self.absorb(e)
            return None
        if got is None and unknown:
            self.problem(key, unknown)
        return got

    def at(self, key, obj) -> _Fields:
        """A view of ``obj`` (a value found at ``key``) sharing this file's problems."""
        return _Fields(self.file, obj, self._name(key), self.problems)

    def raise_problems(self) -> None:
        if self.problems:
            named = self.problems[:self.MAX_NAMED]
            if len(self.problems) > len(named):
                named.append((None, f"and {len(self.problems) - len(named)} more problems"))
            raise FormatError.of_problems(self.file, named)

    def only(self, allowed: set[str]) -> bool:
        """Whether this is an object (recording it if not), recording every unknown field."""
        if self._silent:
            return False
        if not isinstance(self.obj, dict):
            self.problem(None, f"expected an object, got {_kind(self.obj)}")
            self._silent = True
            return False
        for key in sorted(set(self.obj) - allowed, key=str):
            self.problem(key, "unknown field (allowed: " + ", ".join(sorted(allowed)) + ")")
        return True

    def has(self, key) -> bool:
        return not self._silent and isinstance(self.obj, dict) and self.obj.get(key) is not None

    def _raw(self, key, default):
        """(found, value): a missing field is recorded unless it has a default."""
        if self._silent or not isinstance(self.obj, dict):
            return False, None
        if key not in self.obj:
            if default is None:
                self.problem(key, "missing")
                return False, None
            return False, default
        return True, self.obj[key]

    def number(self, key, default=None) -> float | None:
        found, v = self._raw(key, default)
        if not found:
            return None if v is None else float(v)
        problem = _number_problem(v)
        if problem:
            self.problem(key, problem)
            return None
        return float(v)

    def integer(self, key) -> int | None:
        found, v = self._raw(key, None)
        if not found:
            return None
        if isinstance(v, float) and v.is_integer():  # 1.0, as numpy and pandas write an integer
            return int(v)
        if isinstance(v, bool) or not isinstance(v, int):
            self.problem(key, f"expected an integer, got {_kind(v)}")
            return None
        return int(v)

    def string(self, key) -> str | None:
        found, v = self._raw(key, None)
        if not found:
            return None
        if not isinstance(v, str):
            self.problem(key, f"expected a string, got {_kind(v)}")
            return None
        return v

    def sub(self, key) -> _Fields:
        """The object at ``key``; a silent view when it is missing or not an object."""
        found, v = self._raw(key, None)
        if found and not isinstance(v, dict):
            self.problem(key, f"expected an object, got {_kind(v)}")
        view = self.at(key, v)
        view._silent = not (found and isinstance(v, dict))
        return view

    def items(self, key) -> list:
        """The list at ``key``; empty (recorded) when it is missing or not a list."""
        found, v = self._raw(key, None)
        if not found:
            return []
        if not isinstance(v, list):
            self.problem(key, f"expected a list, got {_kind(v)}")
            return []
        return v


def _number_problem(v) -> str | None:
    """Why ``v`` is not a usable number (None when it is one): not a number,
    not finite, or an integer too large for a float (JSON and YAML allow any)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return f"expected a number, got {_kind(v)}"
    try:
        finite = math.isfinite(v)
    except OverflowError:
        return "too large for a number: an integer beyond 1.8e308"  # no str(v): 4300 digits raise
    return None if finite else f"must be finite, got {v}"


SHOWN_CHARS = 60


def _shown(v) -> str:
    """``repr(v)`` for a message, cut to :data:`SHOWN_CHARS`: a value is quoted to be recognised,
    and a YAML alias nests a few hundred bytes into gigabytes once written out (a map's
    ``mode`` of nine nested aliases, quoted in full, would have been a 5 GB message)."""
    if isinstance(v, (list, dict)):
        return "an object" if isinstance(v, dict) else "a list"  # not written out: its size is not the file's
    r = repr(v)
    if len(r) <= SHOWN_CHARS:
        return r
    closing = r[-1] if isinstance(v, str) else ""
    length = f" ({len(v)} characters)" if isinstance(v, str) else ""
    return f"{r[:SHOWN_CHARS - 5]}...{closing}{length}"


def _kind(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return f"boolean {v}"
    if isinstance(v, str):
        return f"string {_shown(v)}"
    if isinstance(v, (int, float)):
        return f"number {v}"
    return type(v).__name__.replace("dict", "object").replace("list", "list")


def read_utf8(path: Path, encoding: str = "utf-8-sig") -> str:
    """A text file's words; FormatError naming ``path`` if it cannot be read, and saying so of a
    file saved as UTF-16 (Windows' "Unicode"), which read as 'utf-8' codec errors."""
    try:
        return path.read_text(encoding=encoding)
    except UnicodeDecodeError as e:
        head = path.read_bytes()[:2]
        if head in (b"\xff\xfe", b"\xfe\xff"):
            raise FormatError(path, None, "the file is UTF-16 text; save it as UTF-8") from None
        raise FormatError(path, None, f"cannot read: not UTF-8 text ({e})") from None
    except OSError as e:
        raise FormatError(path, None, f"cannot read: {e}") from None


class _DuplicateKey(ValueError):
    def __init__(self, key: str) -> None:
        super().__init__(key)
        self.key = key


def _unique_keys(pairs):
    """json's object hook: a name twice in one object is refused (json keeps the last one silently,
    so an edited file's second "id" won over its first unseen)."""
    obj = {}
    for k, v in pairs:
        if k in obj:
            raise _DuplicateKey(k)
        obj[k] = v
    return obj


def _load_json(path: Path, text: str | None = None):
    # utf-8-sig: a byte-order mark (Windows Notepad and PowerShell 5 write one) is no problem
    text = read_utf8(path) if text is None else text
    try:
        # NaN/Infinity are not JSON; accept them here only to name the field later.
        return json.loads(text, parse_constant=float, object_pairs_hook=_unique_keys)
    except _DuplicateKey as e:
        raise FormatError(path, e.key, "appears twice in one object; give each field once") from None
    except ValueError as e:  # JSONDecodeError, or an integer of more than 4300 digits
        raise FormatError(path, None, f"not valid JSON: {e}") from None


# --------------------------------------------------------------------------- paths


def resolve_inside(root: Path, base: Path, ref: str, file, field_name: str) -> Path:
    """Resolve ``ref`` relative to ``base``; it must stay inside ``root``."""
    if not ref:
        raise FormatError(file, field_name, "empty path")
    if Path(ref).is_absolute() or re.match(r"^[A-Za-z]:[\\/]", ref) or ref.startswith("\\"):
        # ROS 1's map_saver -f /abs/path writes the image's absolute path into the YAML
        name = re.split(r"[\\/]", ref)[-1]
        beside = f" ({name} is beside it: write just that)" if name and (base / name).is_file() else ""
        raise FormatError(file, field_name, f"absolute path {ref!r} is not allowed; use a path relative to the "
                                            f"file{beside}")
    target = (base / ref).resolve()
    root_r = root.resolve()
    if target != root_r and root_r not in target.parents:
        raise FormatError(file, field_name, f"path {ref!r} leaves the dataset folder {root}")
    return target


# --------------------------------------------------------------------------- maps


MAP_FIELDS = {"image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode"}


@dataclass
class MapFile:
    """A map as read from disk, with where it came from."""

    map: GridMap
    yaml_path: Path
    image_name: str


MAX_MAP_PIXELS = 64_000_000
"""The most pixels a map image may have (8000 x 8000: 400 m square at 5 cm). Checked from the
file's header before decoding: a PNG of a few KB can declare 30000 x 30000 pixels, and decoding
it took 1.8 GB before any size check ran."""


def image_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) a PNG or binary/ASCII PGM declares in its header; None if unreadable."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] in (b"P5", b"P2"):
        return _pgm_size(data)
    return None


def _pgm_size(data: bytes) -> tuple[int, int] | None:
    """Width and height from a PGM header, past comments of any length (a comment long enough
    to push them beyond a fixed window let a too-large image through to the decoder)."""
    numbers, i, n = [], 2, len(data)
    while len(numbers) < 2 and i < n:
        c = data[i:i + 1]
        if c.isspace():
            i += 1
        elif c == b"#":
            end = data.find(b"\n", i)
            i = n if end < 0 else end + 1
        elif c.isdigit():
            j = i
            while j < n and data[j:j + 1].isdigit():
                j += 1
            if j - i > 9:  # no decodable image; int() of 4300 digits would raise
                return None
            numbers.append(int(data[i:j]))
            i = j
        else:
            return None
    return (numbers[0], numbers[1]) if len(numbers) == 2 else None


def decode_map_image(data: bytes, file, field_name: str = "image", image_name: str | None = None,
                     max_pixels: float | None = None) -> np.ndarray:
    """An 8-bit grayscale map image from PNG or PGM bytes, at most ``max_pixels`` (default
    :data:`MAX_MAP_PIXELS`, read when called); FormatError naming ``file`` and ``field_name``."""
    max_pixels = MAX_MAP_PIXELS if max_pixels is None else max_pixels

    def too_large(w: int, h: int) -> FormatError:
        return FormatError(file, field_name, f"{image_name or 'the image'} is {w} x {h} px, more than "
                                             f"the {max_pixels / 1e6:g} million pixels a map may have")

    size = image_size(data)
    if size is not None and size[0] * size[1] > max_pixels:
        raise too_large(*size)
    buf = np.frombuffer(data, dtype=np.uint8)
    img = _quiet_imdecode(buf) if len(buf) else None
    if img is None and data[:2] == b"P2":
        # a plain-text PGM whose last number ends the file: OpenCV wants whitespace after it
        img = _quiet_imdecode(np.frombuffer(data + b"\n", dtype=np.uint8))
    if img is None:
        raise FormatError(file, field_name, f"cannot decode {image_name or 'the image'}: truncated, damaged or "
                                            "not a PNG or PGM image")
    if img.shape[0] * img.shape[1] > max_pixels:  # a header image_size could not read
        raise too_large(img.shape[1], img.shape[0])
    if img.dtype != np.uint8:
        raise FormatError(file, field_name, f"image is not 8-bit grayscale (pixel type {img.dtype})")
    if img.ndim != 2:
        raise FormatError(file, field_name, f"image is not 8-bit grayscale ({img.shape[2]} channels)")
    return img


def _quiet_imdecode(buf: np.ndarray):
    """cv2.imdecode without OpenCV's own log line on a bad image ("[ERROR:0@0.159] ... imdecode_
    ... Unexpected end of input stream" on stderr, before the message that names the file)."""
    logging = cv2.utils.logging
    level = logging.getLogLevel()
    logging.setLogLevel(logging.LOG_LEVEL_SILENT)
    try:
        return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    finally:
        logging.setLogLevel(level)


def _yaml_problem(e: Exception) -> str:
    """PyYAML's error in one line, with its place in the file (its own text ran over five lines,
    quoting the line and naming the file "<unicode string>")."""
    mark = getattr(e, "problem_mark", None)
    if not isinstance(e, yaml.MarkedYAMLError) or mark is None or not e.problem:
        return f": {e}"
    where = f" at line {mark.line + 1}, column {mark.column + 1}: {e.problem}"
    ctx = e.context_mark
    if e.context and ctx is not None:
        where += f" ({e.context} at line {ctx.line + 1}, column {ctx.column + 1})"
    return where


class _MapYamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader, reading numbers as YAML 1.2 and ROS's yaml-cpp do: ``5e-2`` and ``1E3``
    (no point) are numbers there, strings in PyYAML's YAML 1.1, so "resolution: 5e-2" was refused."""


_MapYamlLoader.yaml_implicit_resolvers = {k: list(v) for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_MapYamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def parse_map_yaml(text: str, file, name: str, image_loader, root: Path | None = None) -> tuple[GridMap, str]:
    """Parse map YAML text. ``image_loader(ref) -> (bytes, format, name)`` reads the image
    (``name``: the image file's name as its user knows it, for the messages about it).
    Every problem of the file, its image's among them, is named in the one error raised."""
    try:
        obj = yaml.load(text, Loader=_MapYamlLoader)  # noqa: S506 (a SafeLoader)
    except (yaml.YAMLError, ValueError) as e:  # ValueError: e.g. an integer of more than 4300 digits
        raise FormatError(file, None, f"not valid YAML{_yaml_problem(e)}") from None
    if obj is None:
        raise FormatError(file, None, "the file is empty (a map_server YAML names its image, resolution and origin)")
    f = _Fields(file, obj)
    f.only(MAP_FIELDS)
    image_ref = f.string("image")
    res = f.number("resolution")
    if res is not None and res <= 0:
        f.problem("resolution", f"must be positive, got {res}")
    origin = f.items("origin")
    origin_t = None
    if f.has("origin") and isinstance(f.obj["origin"], list) and len(origin) != 3:
        f.problem("origin", f"expected [x, y, yaw], got {len(origin)} values")
    elif len(origin) == 3:
        o = f.at("origin", dict(enumerate(origin)))
        origin_t = (o.number(0), o.number(1), o.number(2))
        if origin_t[2] is not None and abs(origin_t[2]) > 1e-9:
            f.problem("origin", f"yaw {origin_t[2]} is not supported; rotated maps must have yaw 0")
    negate = f.integer("negate") if f.has("negate") else 0
    if negate is not None and negate not in (0, 1):
        f.problem("negate", f"must be 0 or 1, got {negate}")
    occ = f.number("occupied_thresh", 0.65)
    free = f.number("free_thresh", 0.196)
    for k, v in (("occupied_thresh", occ), ("free_thresh", free)):
        if v is not None and not 0.0 <= v <= 1.0:
            f.problem(k, f"must lie in [0, 1], got {v}")
    if occ is not None and free is not None and 0.0 <= free <= 1.0 and 0.0 <= occ <= 1.0 and free > occ:
        # map_server reads p > occupied_thresh as occupied and p < free_thresh as free: the
        # two swapped would turn light grey into walls, a mistake rather than a map.
        f.problem("free_thresh", f"{free:g} is above occupied_thresh {occ:g} (swapped?): free_thresh "
                                 "is the darkness below which a pixel is free, occupied_thresh the one above "
                                 "which it is a wall")
    if f.has("mode") and f.obj["mode"] != "trinary":
        f.problem("mode", f"only 'trinary' maps are supported, got {_shown(f.obj['mode'])}")
    img, fmt = None, None
    if image_ref is not None:
        try:
            data, fmt, image_name = image_loader(image_ref)
            img = decode_map_image(data, file, image_name=image_name)
        except FormatError as e:
            f.absorb(e)
    f.raise_problems()
    gm = GridMap(name=name, image=img, resolution=res, origin=origin_t, negate=negate,
                 occupied_thresh=occ, free_thresh=free, image_format=fmt)
    return gm, image_ref


def read_map(yaml_path: Path, root: Path | None = None, name: str | None = None) -> MapFile:
    yaml_path = Path(yaml_path)
    root = Path(root) if root is not None else yaml_path.parent

    def load(ref: str):
        p = resolve_inside(root, yaml_path.parent, ref, yaml_path, "image")
        if not p.is_file():
            raise FormatError(yaml_path, "image", f"image file {ref!r} not found")
        fmt = p.suffix.lower().lstrip(".")
        if fmt not in ("png", "pgm"):
            raise FormatError(yaml_path, "image", f"image must be PNG or PGM, got {p.suffix!r}")
        return p.read_bytes(), fmt, p.name

    text = read_utf8(yaml_path, "utf-8")
    gm, image_ref = parse_map_yaml(text, yaml_path, name or yaml_path.stem, load, root)
    return MapFile(gm, yaml_path, image_ref)


def map_yaml_text(gm: GridMap, image_name: str) -> str:
    o = gm.origin
    return (
        f"image: {image_name}\n"
        f"resolution: {gm.resolution!r}\n"
        f"origin: [{float(o[0])!r}, {float(o[1])!r}, {float(o[2])!r}]\n"
        f"negate: {gm.negate}\n"
        f"occupied_thresh: {gm.occupied_thresh!r}\n"
        f"free_thresh: {gm.free_thresh!r}\n"
    )


def encode_map_image(gm: GridMap) -> bytes:
    ok, buf = cv2.imencode(".png", gm.image, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    assert ok
    return buf.tobytes()


def write_map(gm: GridMap, maps_dir: Path) -> Path:
    maps_dir.mkdir(parents=True, exist_ok=True)
    image_name = f"{gm.name}.png"
    (maps_dir / image_name).write_bytes(encode_map_image(gm))
    yaml_path = maps_dir / f"{gm.name}.yaml"
    yaml_path.write_text(map_yaml_text(gm, image_name), encoding="utf-8")
    return yaml_path


# --------------------------------------------------------------------------- scenarios


SCENARIO_FIELDS = {"id", "map", "start", "goal", "pedestrians", "split", "goal_tolerance"}


def _pose(f: _Fields, key: str, heading: bool = True) -> Pose | None:
    """The ``key`` object's x, y and (``heading``) optional yaw. A goal has none (formats.md: {x, y}):
    a yaw there was read and dropped without a word, so it is refused."""
    s = f.sub(key)
    if not heading and isinstance(s.obj, dict) and "yaw" in s.obj:
        s.problem("yaw", "a goal has no heading (a drive ends anywhere within its tolerance, facing any way); "
                         "give only x and y")
    s.only({"x", "y", "yaw"})  # (a goal's yaw named above)
    x, y, yaw = s.number("x"), s.number("y"), s.number("yaw", 0.0) if heading else 0.0
    return None if None in (x, y, yaw) else Pose(x, y, yaw)


def parse_scenario(obj, file, map_lookup) -> Scenario:
    """Build a scenario from a parsed JSON object.

    ``map_lookup(ref) -> GridMap`` resolves the "map" field (and raises a
    FormatError naming it when it cannot). The fields' problems are named together;
    the checks of the whole scenario (:func:`check_scenario`) run once they parse.
    """
    f = _Fields(file, obj)
    f.only(SCENARIO_FIELDS)
    sid = f.string("id")
    if sid is not None and not ID_RE.match(sid):
        f.problem("id", f"{_shown(sid)} must match [A-Za-z0-9_-]{{1,64}}")
    map_ref = f.string("map")
    start, goal = _pose(f, "start"), _pose(f, "goal", heading=False)
    peds = []
    for i, p in enumerate(f.items("pedestrians") if f.has("pedestrians") else []):
        pf = f.at(f"pedestrians[{i}]", p)
        if not pf.only({"x", "y", "yaw", "group"}):
            continue
        values = pf.number("x"), pf.number("y"), pf.number("yaw")
        group = pf.integer("group") if pf.has("group") else None
        if None not in values:
            peds.append(Pedestrian(*values, group))
    split = None
    if f.has("split"):
        split = f.string("split")
        if split is not None and split not in ("train", "test"):
            f.problem("split", f"must be 'train' or 'test', got {_shown(split)}")
    tol = f.number("goal_tolerance", GOAL_TOLERANCE)
    if tol is not None and tol <= 0:
        f.problem("goal_tolerance", f"must be positive, got {tol}")
    gm = f.looked_up(map_lookup, map_ref, "map") if map_ref is not None else None
    f.raise_problems()
    scn = Scenario(id=sid, map=gm, start=start, goal=goal, pedestrians=tuple(peds), split=split,
                   goal_tolerance=tol, map_ref=map_ref)
    problems = check_scenario(scn)
    if problems:
        raise FormatError.of_problems(file, problems)
    return scn


def scenario_to_obj(scn: Scenario, map_ref: str | None = None) -> dict:
    obj: dict = {
        "id": scn.id,
        "map": map_ref if map_ref is not None else (scn.map_ref or f"../maps/{scn.map.name}.yaml"),
        "start": {"x": scn.start.x, "y": scn.start.y, "yaw": scn.start.yaw},
        "goal": {"x": scn.goal.x, "y": scn.goal.y},
        "pedestrians": [
            {"x": p.x, "y": p.y, "yaw": p.yaw, **({"group": p.group} if p.group is not None else {})}
            for p in scn.pedestrians
        ],
    }
    if scn.split is not None:
        obj["split"] = scn.split
    if scn.goal_tolerance != GOAL_TOLERANCE:
        obj["goal_tolerance"] = scn.goal_tolerance
    return obj


def scenario_json(scn: Scenario, map_ref: str | None = None) -> str:
    return dumps(scenario_to_obj(scn, map_ref))


# --------------------------------------------------------------------------- demonstrations


DEMO_FIELDS = {"scenario", "volunteer", "source", "poses"}


def parse_demo(obj, file, scenario_lookup) -> Demonstration:
    """``scenario_lookup(id) -> Scenario | None``. The fields' problems are named together;
    the checks against the scenario (:func:`check_demo`) run once they parse."""
    f = _Fields(file, obj)
    f.only(DEMO_FIELDS)
    sid = f.string("scenario")
    volunteer = f.string("volunteer")
    if volunteer is not None and (not volunteer.strip() or len(volunteer) > 128):
        f.problem("volunteer", "must be a non-empty id of at most 128 characters")
    source = f.string("source")
    if source is not None and source not in DEMO_SOURCES:
        f.problem("source", f"must be one of {', '.join(DEMO_SOURCES)}, got {_shown(source)}")
    rows = f.items("poses")
    poses = _finite_rows(rows)
    if poses is None:  # name each bad value
        poses = np.empty((len(rows), 4), dtype=np.float64)
        for i, row in enumerate(rows):
            if not isinstance(row, list) or len(row) != 4:
                f.problem(f"poses[{i}]", "expected [t, x, y, yaw], got "
                                         + (_kind(row) if not isinstance(row, list) else f"{len(row)} values"))
                continue
            for j, v in enumerate(row):
                problem = _number_problem(v)
                if problem:
                    f.problem(f"poses[{i}][{j}]", problem)
                else:
                    poses[i, j] = v
    scn = (f.looked_up(scenario_lookup, sid, "scenario", f"unknown scenario {_shown(sid)}")
           if sid is not None else None)
    f.raise_problems()
    demo = Demonstration(scenario=sid, volunteer=volunteer, source=source, poses=poses)
    problems = check_demo(demo, scn)
    if problems:
        raise FormatError.of_problems(file, problems)
    return demo


def _finite_rows(rows: list) -> np.ndarray | None:
    """``rows`` as an (n, 4) array when every row is four finite numbers, else None (then each
    value is looked at by itself, to name the bad ones). A demonstration has thousands of
    values; one numpy conversion reads them about ten times faster."""
    if not all(type(row) is list and len(row) == 4 for row in rows):
        return None
    if not set(map(type, itertools.chain.from_iterable(rows))) <= {int, float}:
        return None  # strings, bools (numbers to numpy), lists, null
    try:
        poses = np.array(rows, dtype=np.float64).reshape(-1, 4)
    except OverflowError:
        return None  # an integer beyond a float's range
    return poses if np.isfinite(poses).all() else None


def demo_to_obj(demo: Demonstration) -> dict:
    return {
        "scenario": demo.scenario,
        "volunteer": demo.volunteer,
        "source": demo.source,
        "poses": [[float(v) for v in row] for row in np.asarray(demo.poses)],
    }


def demo_json(demo: Demonstration) -> str:
    return dumps(demo_to_obj(demo))


def demo_fingerprint(demo: Demonstration) -> str:
    """A content hash used to recognise the same demonstration imported twice."""
    h = hashlib.sha256()
    h.update(f"{demo.scenario}\0{demo.volunteer}\0{demo.source}\0".encode())
    h.update(np.ascontiguousarray(np.asarray(demo.poses, dtype=np.float64)).tobytes())
    return h.hexdigest()


# --------------------------------------------------------------------------- canonical JSON


def dumps(obj) -> str:
    """Canonical, diff-friendly JSON: two-space indent, lists of numbers on one line."""

    def enc(v, indent: str) -> str:
        if isinstance(v, dict):
            if not v:
                return "{}"
            if indent and all(not isinstance(y, (dict, list, tuple)) for y in v.values()):
                return _flat(v)
            inner = indent + "  "
            items = [f"{inner}{json.dumps(k)}: {enc(val, inner)}" for k, val in v.items()]
            return "{\n" + ",\n".join(items) + "\n" + indent + "}"
        if isinstance(v, (list, tuple)):
            if not v:
                return "[]"
            if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
                return "[" + ", ".join(_num(x) for x in v) + "]"
            inner = indent + "  "
            return "[\n" + ",\n".join(inner + enc(x, inner) for x in v) + "\n" + indent + "]"
        if isinstance(v, float):
            return _num(v)
        return json.dumps(v)

    return enc(obj, "") + "\n"


def _flat(d: dict) -> str:
    return "{" + ", ".join(f"{json.dumps(k)}: {_num(v) if isinstance(v, float) else json.dumps(v)}" for k, v in d.items()) + "}"


def _num(x) -> str:
    if isinstance(x, bool):
        return json.dumps(x)
    if isinstance(x, int):
        return str(x)
    if not math.isfinite(x):
        raise ValueError(f"cannot write non-finite number {x}")
    return repr(float(x))


# --------------------------------------------------------------------------- dataset folders


@dataclass
class Dataset:
    root: Path
    maps: dict[str, MapFile] = field(default_factory=dict)
    scenarios: dict[str, Scenario] = field(default_factory=dict)
    demos: list[Demonstration] = field(default_factory=list)
    rejected: list[FormatError] = field(default_factory=list)
    """Files left out (only with ``partial=True``)."""
    scenario_files: dict[str, Path] = field(default_factory=dict)
    """The file each scenario was read from, by id (to name it in errors found later)."""
    excluded: dict[str, Exclusion] = field(default_factory=dict)
    """Demos (by file stem, ``Demonstration.id``) the dataset's ``excluded.csv`` lists."""
    not_read: list[str] = field(default_factory=list)
    """What in the folder was passed over, each with why ("demo/ (...)"): a misnamed folder or
    file is otherwise read as nothing at all."""

    @property
    def included_demos(self) -> list[Demonstration]:
        """The demonstrations ``excluded.csv`` does not exclude: what training and evaluation use,
        as for the same data imported into a store."""
        return [d for d in self.demos if d.id not in self.excluded]


MAX_NOT_READ = 10


def _listed(folder: Path, suffix: str) -> list[Path]:
    """The files of ``folder`` a dataset reads: ``*suffix``, not hidden (macOS puts a ``._name.json``
    beside each file it copies to a stick or an archive: read, it failed the whole import)."""
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.glob(f"*{suffix}") if p.is_file() and not p.name.startswith("."))


def _not_read(root: Path, maps: dict[str, MapFile], also_read: tuple[str, ...] = ()) -> list[str]:
    """The folders and files a dataset folder holds that reading it passed over: folders other
    than maps/, scenarios/ and demos/ that hold no map read (maps may live anywhere inside), an
    ``Excluded.CSV`` in another case, map YAMLs in maps/ not named ``*.yaml`` that no scenario
    named, and in scenarios/ and demos/ what is not a ``*.json`` file (``a.JSON``,
    ``a.json.bak``). Hidden files (``.DS_Store``, macOS's ``._a.json``) are left out, and so are
    the folders ``also_read`` names (the caller reads them itself: the bundle's models/)."""
    used = {p for mf in maps.values()
            for p in (mf.yaml_path.resolve(), (mf.yaml_path.parent / mf.image_name).resolve())}
    out = []
    for p in sorted(root.iterdir()):
        if p.is_dir() and not p.name.startswith(".") and p.name not in ("maps", "scenarios", "demos", *also_read):
            if not any(p.resolve() in u.parents for u in used):
                out.append(f"{p.name}/ (a folder the import does not read; it reads maps/, scenarios/ and demos/)")
        elif p.is_file() and p.name.lower() == EXCLUDED_FILE and p.name != EXCLUDED_FILE:
            # its demonstrations would be trained on, not left out
            out.append(f"{p.name} (the list of excluded demonstrations is read as {EXCLUDED_FILE} only)")
    if (root / "maps").is_dir():  # map files no scenario named and the import did not read
        out += [f"maps/{p.name} (maps/ is read for *.yaml files; this one no scenario names)"
                for p in sorted((root / "maps").iterdir())
                if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in (".yaml", ".yml")
                and p.suffix != ".yaml" and p.resolve() not in used]
    for sub in ("scenarios", "demos"):
        if (root / sub).is_dir():
            out += [f"{sub}/{p.name}{'/' if p.is_dir() else ''} (only *.json files are read here)"
                    for p in sorted((root / sub).iterdir())
                    if not p.name.startswith(".") and (p.is_dir() or p.suffix != ".json")]
    if len(out) > MAX_NOT_READ:
        out[MAX_NOT_READ:] = [f"and {len(out) - MAX_NOT_READ} more"]
    return out


def _rel(root: Path, path: Path) -> str:
    """``path`` as written relative to the dataset folder (as the user knows it)."""
    try:
        return str(path.resolve().relative_to(root.resolve()))
    except ValueError:
        return str(path)


def map_name_for(root: Path, yaml_path: Path) -> str:
    rel = yaml_path.resolve().relative_to(root.resolve()).with_suffix("")
    parts = rel.parts[1:] if rel.parts and rel.parts[0] == "maps" and len(rel.parts) > 1 else rel.parts
    return "__".join(parts)


def read_dataset(root: Path | str, *, partial: bool = False, known_scenarios=None,
                 also_read: tuple[str, ...] = (), refused: str = "is not imported, even with --partial") -> Dataset:
    """Read and validate a whole dataset folder.

    Raises :class:`DatasetInvalid` listing every bad file unless ``partial``,
    in which case bad files go to ``Dataset.rejected`` and the rest is
    returned. ``known_scenarios(id) -> Scenario | None`` lets demos refer to
    scenarios that are already stored. ``refused``: what is not done with a
    dataset whose ``excluded.csv`` cannot be read, in the words of the command
    that reads it (an import's by default; ``ganrrt train`` said "is not
    imported, even with --partial").
    """
    root = Path(root)
    if not root.is_dir():
        raise DatasetInvalid([FormatError(root, None, "not a folder")])
    ds = Dataset(root=root)
    errors: list[FormatError] = []
    for sub in ("scenarios",):
        if not (root / sub).is_dir():
            errors.append(FormatError(root, None, f"no '{sub}/' folder (expected maps/, scenarios/, demos/)"))
    if errors:
        raise DatasetInvalid(errors)

    map_cache: dict[Path, MapFile | FormatError] = {}

    def load_map(yaml_path: Path) -> MapFile:
        key = yaml_path.resolve()
        if key not in map_cache:
            try:
                map_cache[key] = read_map(yaml_path, root, map_name_for(root, yaml_path))
            except FormatError as e:
                map_cache[key] = e
        got = map_cache[key]
        if isinstance(got, FormatError):
            raise got
        return got

    def add_map(mf: MapFile, file: Path, field_name: str | None) -> None:
        # two files whose names map to the same stored name (maps/a.yaml and
        # a.yaml at the top) would silently become one map
        other = ds.maps.setdefault(mf.map.name, mf)
        if other.yaml_path.resolve() != mf.yaml_path.resolve():
            raise FormatError(file, field_name, f"map {_rel(root, mf.yaml_path)} would be stored as "
                                                f"{mf.map.name!r}, the name {_rel(root, other.yaml_path)} "
                                                "already has; rename one of the two files")

    for yp in _listed(root / "maps", ".yaml"):
        try:
            add_map(load_map(yp), yp, None)
        except FormatError as e:
            errors.append(e)

    invalid_scenarios: dict[str, Path] = {}
    """Ids of the scenario files rejected: their demos are not of an 'unknown' scenario."""
    for sp in _listed(root / "scenarios", ".json"):
        obj = None
        try:
            obj = _load_json(sp)

            def lookup(ref: str, sp=sp):
                target = resolve_inside(root, sp.parent, ref, sp, "map")
                if not target.is_file():
                    raise FormatError(sp, "map", f"map file {ref!r} not found")
                if target.suffix.lower() not in (".yaml", ".yml"):
                    raise FormatError(sp, "map", f"map must be a map_server .yaml file, got {ref!r}")
                try:
                    mf = load_map(target)
                except FormatError as e:
                    raise FormatError(sp, "map", f"map {ref!r} is invalid: {e}") from None
                add_map(mf, sp, "map")
                return mf.map

            scn = parse_scenario(obj, sp, lookup)
            if scn.id in ds.scenarios:
                raise FormatError(sp, "id", f"duplicate scenario id {scn.id!r} "
                                            f"(also in {_rel(root, ds.scenario_files[scn.id])})")
            ds.scenarios[scn.id] = scn
            ds.scenario_files[scn.id] = sp
        except FormatError as e:
            errors.append(e)
            sid = obj.get("id") if isinstance(obj, dict) else None
            # its id as written, and its file's name (which names the id by convention): a file
            # that is not JSON, or whose id is itself the problem, still names what its demos ask
            # for (they were told "unknown scenario", as if it were not there at all)
            for name in {sid, sp.stem} if isinstance(sid, str) else {sp.stem}:
                if name not in ds.scenarios:
                    invalid_scenarios.setdefault(name, sp)

    seen: dict[str, Path] = {}
    for dp in _listed(root / "demos", ".json"):
        try:
            obj = _load_json(dp)

            def scn_lookup(sid, dp=dp):
                got = ds.scenarios.get(sid) or (known_scenarios(sid) if known_scenarios else None)
                if got is None and sid in invalid_scenarios:
                    raise FormatError(dp, "scenario", f"scenario {sid!r} is invalid (see "
                                                      f"{_rel(root, invalid_scenarios[sid])}); this demonstration "
                                                      "is checked once it is mended")
                return got

            demo = parse_demo(obj, dp, scn_lookup)
            fp = demo_fingerprint(demo)
            if fp in seen:
                raise FormatError(dp, None, f"duplicate of {seen[fp].name} (same scenario, volunteer and poses)")
            seen[fp] = dp
            ds.demos.append(Demonstration(demo.scenario, demo.volunteer, demo.source, demo.poses, id=dp.stem))
        except FormatError as e:
            errors.append(e)

    excluded_path = root / EXCLUDED_FILE
    if excluded_path.is_file():
        try:
            ds.excluded, bad_rows = _read_exclusions(excluded_path, {d.id for d in ds.demos}, refused)
        except DatasetInvalid as e:  # unreadable as a whole: with every other problem found
            raise DatasetInvalid([*errors, *e.errors]) from None
        if bad_rows and partial:
            # A demo whose exclusion could not be read is held back: imported, it would be
            # trained on although the dataset meant to leave it out.
            held = {demo for demo, _ in bad_rows if demo}
            for demo, e in bad_rows:
                errors.append(FormatError(root / "demos" / f"{demo}.json", None,
                                          f"held back: its row in {EXCLUDED_FILE} is invalid ({e})")
                              if demo else e)
            ds.demos = [d for d in ds.demos if d.id not in held]
        else:
            errors.extend(e for _, e in bad_rows)

    if errors and not partial:
        raise DatasetInvalid(errors)
    ds.rejected = errors
    ds.not_read = _not_read(root, ds.maps, also_read)
    return ds


def _read_exclusions(path: Path, demo_ids: set[str], refused: str
                     ) -> tuple[dict[str, Exclusion], list[tuple[str | None, FormatError]]]:
    """``excluded.csv``: one row per excluded demo. Returns the exclusions read and the bad
    rows as (the demo it names, if one of this dataset's, the error naming its line and column).

    A file that cannot be read as a whole (not text, no header, a broken quote) is refused
    even with ``--partial``: which demos it meant to exclude cannot be told, and importing
    them as ordinary demonstrations would train on them.
    """
    def fatal(message: str) -> DatasetInvalid:
        return DatasetInvalid([FormatError(path, None, f"{message}; a dataset whose {EXCLUDED_FILE} cannot be "
                                                       f"read {refused} (which demonstrations it excludes cannot "
                                                       "be told)")])

    try:
        text = path.read_text(encoding="utf-8-sig")  # a spreadsheet's "CSV UTF-8" starts with a BOM
    except (OSError, UnicodeDecodeError) as e:
        raise fatal(f"cannot be read as UTF-8 text: {e}") from None
    if not text.strip():
        return {}, []  # an empty file lists nobody
    reader = csv.reader(io.StringIO(text), strict=True)
    try:
        records = []
        first = 1
        for row in reader:
            records.append((first, row))
            first = reader.line_num + 1
    except csv.Error as e:
        raise fatal(f"line {first}: not valid CSV ({e}; an unclosed quote?)") from None
    header = [h.strip() for h in records[0][1]]
    missing = [c for c in EXCLUDED_COLUMNS if c not in header]
    if missing:
        raise fatal(f"line 1 needs the columns {', '.join(EXCLUDED_COLUMNS)} (missing {', '.join(missing)})")
    col = {c: header.index(c) for c in EXCLUDED_COLUMNS}
    out: dict[str, Exclusion] = {}
    bad: list[tuple[str | None, FormatError]] = []
    for line, values in records[1:]:
        if not any(v.strip() for v in values):
            continue  # a blank line
        row = {c: values[i].strip() if i < len(values) else None for c, i in col.items()}
        demo = row["demo"] or ""
        known = demo if demo in demo_ids and demo not in out else None
        try:
            if demo not in demo_ids:
                raise FormatError(path, f"line {line}: demo", f"no demos/{demo}.json in this dataset")
            if demo in out:
                raise FormatError(path, f"line {line}: demo", f"{demo!r} is listed twice")
            for c in ("excluded_by", "excluded_at"):
                if row[c] is None:
                    raise FormatError(path, f"line {line}: {c}", f"missing: the row has {len(values)} of "
                                                                 f"{len(EXCLUDED_COLUMNS)} columns")
            if not row["excluded_by"]:
                raise FormatError(path, f"line {line}: excluded_by", "who excluded it is missing")
            try:
                at = _dt.datetime.fromisoformat(row["excluded_at"])
            except ValueError:
                raise FormatError(path, f"line {line}: excluded_at",
                                  f"{row['excluded_at']!r} is not an ISO 8601 time") from None
            if at.tzinfo is None:
                at = at.replace(tzinfo=_dt.UTC)
            out[demo] = Exclusion(row["excluded_by"], at.timestamp(), row["reason"] or "")
        except FormatError as e:
            bad.append((known, e))
    return out, bad


def exclusions_csv(rows) -> str:
    """``excluded.csv`` for ``(demo file stem, Exclusion)`` pairs."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(EXCLUDED_COLUMNS)
    for name, ex in rows:
        at = _dt.datetime.fromtimestamp(float(ex.at), tz=_dt.UTC).isoformat(timespec="seconds")
        w.writerow([name, ex.by.strip() or "unknown", at, ex.reason])  # an import needs a name
    return buf.getvalue()


def write_dataset(root: Path | str, scenarios, demos, maps=None, excluded=None) -> None:
    """Write scenarios (with their maps) and demos as a dataset folder.

    Demo files are named by ``demo.id`` when it is set and unique, else
    ``<scenario>__<volunteer>__<n>``. ``excluded``: an :class:`Exclusion` per
    demo (None where it is not excluded), aligned with ``demos``, written to
    ``excluded.csv`` (only when one is).
    """
    excluded = list(excluded) if excluded is not None else [None] * len(demos)
    root = Path(root)
    for sub in ("maps", "scenarios", "demos"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    written_maps: set[str] = set()
    for gm in maps or []:
        write_map(gm, root / "maps")
        written_maps.add(gm.name)
    for scn in scenarios:
        if scn.map.name not in written_maps:
            write_map(scn.map, root / "maps")
            written_maps.add(scn.map.name)
        (root / "scenarios" / f"{scn.id}.json").write_text(
            scenario_json(scn, f"../maps/{scn.map.name}.yaml"), encoding="utf-8"
        )
    used: set[str] = set()
    names: list[str] = []
    counters: dict[tuple[str, str], int] = {}
    for demo in demos:
        name = demo.id if demo.id and ID_RE.match(str(demo.id)) and str(demo.id) not in used else None
        if name is None:
            key = (demo.scenario, re.sub(r"[^A-Za-z0-9_-]", "-", demo.volunteer)[:40])
            while True:
                counters[key] = counters.get(key, 0) + 1
                name = f"{key[0]}__{key[1]}__{counters[key]}"
                if name not in used:
                    break
        used.add(name)
        (root / "demos" / f"{name}.json").write_text(demo_json(demo), encoding="utf-8")
        names.append(name)
    listed = [(name, ex) for name, ex in zip(names, excluded) if ex is not None]
    if listed:
        (root / EXCLUDED_FILE).write_text(exclusions_csv(listed), encoding="utf-8")


def read_scenario_file(path: Path | str) -> Scenario:
    """Read one scenario file; its map path may point anywhere under the file's
    grandparent folder (a dataset root) or its own folder."""
    path = Path(path)
    obj = _load_json(path)
    root = path.parent.parent if path.parent.name == "scenarios" else path.parent

    def lookup(ref):
        target = resolve_inside(root, path.parent, ref, path, "map")
        if not target.is_file():
            raise FormatError(path, "map", f"map file {ref!r} not found")
        try:
            return read_map(target, root, map_name_for(root, target)).map
        except FormatError as e:
            raise FormatError(path, "map", f"map {ref!r} is invalid: {e}") from None

    return parse_scenario(obj, path, lookup)
