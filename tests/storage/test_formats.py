"""Every validation rule of the interchange formats: a bad file is rejected
with a message naming the file and the field, and nothing is stored."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from support import demo_obj, png_declaring, write_demo, write_small_dataset

from storage.formats import DatasetInvalid, FormatError, dumps, read_dataset, read_scenario_file


def _edit_json(path, fn):
    obj = json.loads(path.read_text())
    fn(obj)
    path.write_text(json.dumps(obj))


def _set(obj, dotted, value):
    *head, last = dotted.split(".")
    for k in head:
        obj = obj[int(k)] if k.isdigit() else obj[k]
    obj[int(last) if last.isdigit() else last] = value


def _scn(root):
    return root / "scenarios" / "hall_a.json"


def _demo(root):
    return root / "demos" / "hall_a__v1.json"


def _wall_across(root):
    """Split the room in two with a full-height wall at x = 4 m."""
    img = cv2.imread(str(root / "maps" / "hall.png"), cv2.IMREAD_UNCHANGED)
    img[:, 78:82] = 0
    cv2.imwrite(str(root / "maps" / "hall.png"), img)


def _rgb_image(root):
    img = cv2.imread(str(root / "maps" / "hall.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(root / "maps" / "hall.png"), np.dstack([img, img, img]))


def _16bit_image(root):
    img = cv2.imread(str(root / "maps" / "hall.png"), cv2.IMREAD_UNCHANGED).astype(np.uint16) * 257
    cv2.imwrite(str(root / "maps" / "hall.png"), img)


def _late_poses(obj):
    obj["poses"][5][0] = obj["poses"][3][0]


def _short_demo(obj):
    obj["poses"] = obj["poses"][: len(obj["poses"]) // 2]


def _through_pillar(obj):
    # straight along y = 2.0, right through the pillar at x 2.75-3.25
    obj["poses"] = [[0.1 * k, 0.6 + 4.8 * k / 60, 2.0, 0.0] for k in range(61)]


def _same_map_name_twice(root):
    # a second file that would also be stored as map 'hall': the top-level hall.yaml
    (root / "hall.png").write_bytes((root / "maps" / "hall.png").read_bytes())
    (root / "hall.yaml").write_text((root / "maps" / "hall.yaml").read_text().replace("free_thresh: 0.196", "free_thresh: 0.2"))
    (root / "scenarios" / "hall_b.json").write_text(
        _scn(root).read_text().replace('"hall_a"', '"hall_b"').replace("../maps/hall.yaml", "../hall.yaml"))


def _duplicate_scenario(root):
    (root / "scenarios" / "hall_copy.json").write_text(_scn(root).read_text())


def _people_in_one_place(o):
    o["pedestrians"][1]["x"], o["pedestrians"][1]["y"] = o["pedestrians"][0]["x"] + 0.1, o["pedestrians"][0]["y"]


def _goal_at_start(o):
    o["goal"]["x"], o["goal"]["y"] = o["start"]["x"] + 0.1, o["start"]["y"]


CASES = [
    # (name, mutate(root), file that must be named, field that must be named, words in the message)
    ("missing field", lambda r: _edit_json(_scn(r), lambda o: o["start"].pop("x")), "hall_a.json", "start.x", "missing"),
    ("mistyped field", lambda r: _edit_json(_scn(r), lambda o: _set(o, "start.x", "0.6")), "hall_a.json", "start.x", "expected a number"),
    ("mistyped list", lambda r: _edit_json(_scn(r), lambda o: _set(o, "pedestrians", {"x": 1})), "hall_a.json", "pedestrians", "expected a list"),
    ("NaN", lambda r: _edit_json(_scn(r), lambda o: _set(o, "goal.y", math.nan)), "hall_a.json", "goal.y", "finite"),
    ("integer too large", lambda r: _edit_json(_scn(r), lambda o: _set(o, "start.x", 10 ** 400)), "hall_a.json", "start.x", "too large for a number: an integer beyond 1.8e308"),
    ("demo integer too large", lambda r: _edit_json(_demo(r), lambda o: _set(o, "poses.3.2", -(10 ** 400))), "hall_a__v1.json", "poses[3][2]", "too large for a number"),
    ("yaml integer too large", lambda r: (r / "maps" / "hall.yaml").write_text((r / "maps" / "hall.yaml").read_text().replace("0.05", "1" + "0" * 400)), "hall.yaml", "resolution", "too large for a number"),
    ("two map files, one name", _same_map_name_twice, "hall_b.json", "map", "map hall.yaml would be stored as 'hall', the name maps/hall.yaml already has"),
    ("infinity", lambda r: _edit_json(_demo(r), lambda o: _set(o, "poses.3.1", math.inf)), "hall_a__v1.json", "poses[3][1]", "finite"),
    # numpy would read these as numbers: true as 1.0, "0.6" as 0.6
    ("demo boolean", lambda r: _edit_json(_demo(r), lambda o: _set(o, "poses.3.1", True)), "hall_a__v1.json", "poses[3][1]", "expected a number, got boolean"),
    ("demo number as text", lambda r: _edit_json(_demo(r), lambda o: _set(o, "poses.2.2", "0.6")), "hall_a__v1.json", "poses[2][2]", "expected a number, got string"),
    ("demo pose as text", lambda r: _edit_json(_demo(r), lambda o: _set(o, "poses.2", "1234")), "hall_a__v1.json", "poses[2]", "expected [t, x, y, yaw], got string"),
    ("unknown field", lambda r: _edit_json(_scn(r), lambda o: _set(o, "pedestrain", [])), "hall_a.json", "pedestrain", "unknown field"),
    ("unknown map file", lambda r: _edit_json(_scn(r), lambda o: _set(o, "map", "../maps/nope.yaml")), "hall_a.json", "map", "not found"),
    ("map path escapes", lambda r: _edit_json(_scn(r), lambda o: _set(o, "map", "../../x.yaml")), "hall_a.json", "map", "leaves the dataset folder"),
    ("absolute map path", lambda r: _edit_json(_scn(r), lambda o: _set(o, "map", "/etc/passwd")), "hall_a.json", "map", "absolute path"),
    ("absolute image path (ROS 1 map_saver)", lambda r: (r / "maps" / "hall.yaml").write_text((r / "maps" / "hall.yaml").read_text().replace("image: hall.png", f"image: {r}/maps/hall.png")), "hall.yaml", "image", "use a path relative to the file (hall.png is beside it: write just that)"),
    ("image path escapes", lambda r: (r / "maps" / "hall.yaml").write_text((r / "maps" / "hall.yaml").read_text().replace("image: hall.png", "image: ../../hall.png")), "hall.yaml", "image", "leaves the dataset folder"),
    ("image RGB", _rgb_image, "hall.yaml", "image", "not 8-bit grayscale (3 channels)"),
    ("image 16-bit", _16bit_image, "hall.yaml", "image", "not 8-bit grayscale"),
    ("start in obstacle", lambda r: _edit_json(_scn(r), lambda o: _set(o, "start.x", 3.0)), "hall_a.json", "start", "in an obstacle"),
    ("goal in obstacle", lambda r: _edit_json(_scn(r), lambda o: _set(o, "goal.x", 0.05)), "hall_a.json", "goal", "in an obstacle"),
    ("goal outside map", lambda r: _edit_json(_scn(r), lambda o: _set(o, "goal.x", 40.0)), "hall_a.json", "goal", "(40, 2) lies outside the map (0 to 6, 0 to 4)"),
    ("pedestrian in obstacle", lambda r: _edit_json(_scn(r), lambda o: _set(o, "pedestrians.1.y", 2.0)), "hall_a.json", "pedestrians[1]", "inside an obstacle"),
    ("not connected", _wall_across, "hall_a.json", "goal", "not reachable"),
    ("goal at the start", lambda r: _edit_json(_scn(r), _goal_at_start), "hall_a.json", "goal",
     "from the start, within its tolerance"),
    ("two people in one place", lambda r: _edit_json(_scn(r), _people_in_one_place), "hall_a.json", "pedestrians[1]",
     "stands 0.10 m from pedestrians[0]; two people need at least 0.3 m between them (chest to back)"),
    ("group across a wall", lambda r: _edit_json(_scn(r), lambda o: _set(o, "pedestrians.1.group", 1)), "hall_a.json",
     "pedestrians[1]", "is in group 1 with pedestrians[0], but a wall stands between them"),
    ("bad split", lambda r: _edit_json(_scn(r), lambda o: _set(o, "split", "val")), "hall_a.json", "split", "'train' or 'test'"),
    ("bad id", lambda r: _edit_json(_scn(r), lambda o: _set(o, "id", "a b")), "hall_a.json", "id", "must match"),
    ("duplicate scenario id", _duplicate_scenario, "hall_copy.json", "id", "duplicate scenario id 'hall_a'"),
    ("timestamps not ascending", lambda r: _edit_json(_demo(r), _late_poses), "hall_a__v1.json", "poses[5]", "not ascending"),
    ("demo through obstacle", lambda r: _edit_json(_demo(r), _through_pillar), "hall_a__v1.json", "poses[26]",
     "the path from pose 26 (2.68, 2.00) to 27 (2.76, 2.00) passes through an obstacle"),
    ("demo not at goal", lambda r: _edit_json(_demo(r), _short_demo), "hall_a__v1.json", "poses[", "from the goal"),
    ("demo unknown scenario", lambda r: _edit_json(_demo(r), lambda o: _set(o, "scenario", "nowhere")), "hall_a__v1.json", "scenario", "unknown scenario"),
    ("demo bad source", lambda r: _edit_json(_demo(r), lambda o: _set(o, "source", "human")), "hall_a__v1.json", "source", "must be one of"),
    ("demo pose length", lambda r: _edit_json(_demo(r), lambda o: _set(o, "poses.2", [0.2, 1.0])), "hall_a__v1.json", "poses[2]", "expected [t, x, y, yaw]"),
    ("duplicate demo", lambda r: write_demo(r / "demos" / "hall_a__v1_again.json", demo_obj()), "hall_a__v1_again.json", None, "duplicate of hall_a__v1.json"),
    ("integer past Python's digit limit", lambda r: _scn(r).write_text(_scn(r).read_text().replace('"x": 0.6', '"x": 1' + "0" * 5000, 1)), "hall_a.json", None, "not valid JSON: Exceeds the limit (4300 digits)"),
    ("yaml integer past the digit limit", lambda r: (r / "maps" / "hall.yaml").write_text((r / "maps" / "hall.yaml").read_text().replace("0.05", "1" + "0" * 5000)), "hall.yaml", None, "not valid YAML"),
    ("not JSON", lambda r: _scn(r).write_text("{ nope"), "hall_a.json", None, "not valid JSON"),
    ("not YAML", lambda r: (r / "maps" / "hall.yaml").write_text("image: hall.png\nresolution: [0.05\n"), "hall.yaml",
     None, "not valid YAML at line 3, column 1: expected ',' or ']', but got '<stream end>' (while parsing a flow "
     "sequence at line 2, column 13)"),
    # json keeps the last of two: an edited file's second "id" won unseen (a QA pass)
    ("a field twice", lambda r: _scn(r).write_text(_scn(r).read_text().replace("{", '{"id": "hall_z", ', 1)),
     "hall_a.json", "id", "appears twice in one object; give each field once"),
    # formats.md: the goal is {x, y}; a yaw was read and dropped without a word
    ("goal with a heading", lambda r: _edit_json(_scn(r), lambda o: _set(o, "goal.yaw", 1.0)), "hall_a.json",
     "goal.yaw", "a goal has no heading"),
    ("demo saved as UTF-16", lambda r: _demo(r).write_text(_demo(r).read_text(), encoding="utf-16"),
     "hall_a__v1.json", None, "the file is UTF-16 text; save it as UTF-8"),
    ("demo not UTF-8", lambda r: _demo(r).write_bytes(_demo(r).read_bytes().replace(b'"v1"', b'"v\xe91"')),
     "hall_a__v1.json", None, "cannot read: not UTF-8 text"),
    ("swapped yaml thresholds", lambda r: (r / "maps" / "hall.yaml").write_text((r / "maps" / "hall.yaml").read_text().replace("occupied_thresh: 0.65", "occupied_thresh: 0.1")), "hall.yaml", "free_thresh", "0.196 is above occupied_thresh 0.1 (swapped?)"),
    ("bad yaml resolution", lambda r: (r / "maps" / "hall.yaml").write_text((r / "maps" / "hall.yaml").read_text().replace("0.05", "-1")), "hall.yaml", "resolution", "must be positive"),
]


@pytest.mark.parametrize("name,mutate,file,field,words", CASES, ids=[c[0] for c in CASES])
def test_bad_file_is_rejected_and_store_unchanged(tmp_path, fresh_store, name, mutate, file, field, words):
    # The store already holds a valid dataset (under other ids): it must survive intact.
    other = write_small_dataset(tmp_path / "other")
    for p in (other / "scenarios").glob("*.json"):
        _edit_json(p, lambda o: _set(o, "id", "hall_keep"))
    for p in (other / "demos").glob("*.json"):
        _edit_json(p, lambda o: _set(o, "scenario", "hall_keep"))
    (other / "maps" / "hall.yaml").rename(other / "maps" / "hall_keep.yaml")
    for p in (other / "scenarios").glob("*.json"):
        _edit_json(p, lambda o: _set(o, "map", "../maps/hall_keep.yaml"))
    fresh_store.import_folder(other)
    before = fresh_store.counts()

    bad = write_small_dataset(tmp_path / "bad")
    mutate(bad)
    with pytest.raises(DatasetInvalid) as exc:
        fresh_store.import_folder(bad)
    msg = str(exc.value)
    assert file in msg, msg
    if field:
        assert f"field '{field}" in msg, msg
    assert words in msg, msg
    assert "nothing was imported" in msg
    assert fresh_store.counts() == before
    assert fresh_store.scenario("hall_keep") is not None
    assert fresh_store.scenario("hall_a") is None


def test_every_problem_the_checks_find_in_a_file_is_named(tmp_path, fresh_store):
    """An import named only the first of a file's problems: fix it, import, and meet the next one."""
    bad = write_small_dataset(tmp_path / "bad")

    def two_problems(o):
        _set(o, "goal.x", 0.05)  # into the wall
        _people_in_one_place(o)  # the second person next to the first
    _edit_json(_scn(bad), two_problems)
    with pytest.raises(DatasetInvalid) as exc:
        fresh_store.import_folder(bad)
    err, demo_err = exc.value.errors  # the scenario file, all of its problems in its line; its demo
    assert demo_err.file.endswith("hall_a__v1.json") and demo_err.field == "scenario"
    assert "scenario 'hall_a' is invalid (see scenarios/hall_a.json)" in demo_err.message  # not "unknown"
    assert err.file.endswith("hall_a.json") and err.field == "goal" and "in an obstacle" in err.message
    assert [f for f, _m in err.more] == ["pedestrians[1]"]
    line = str(err)
    assert line.count("hall_a.json") == 1 and "field 'goal'" in line
    assert "field 'pedestrians[1]'" in line and "0.3 m between them" in line
    assert fresh_store.counts()["scenarios"] == 0


@pytest.mark.parametrize("breakage", ["not JSON", "bad id"])
def test_a_demo_of_a_scenario_whose_file_cannot_be_read_names_that_file(tmp_path, fresh_store, breakage):
    """Its demonstration said "unknown scenario 'hall_a'" as if the file were not there (a QA pass)."""
    bad = write_small_dataset(tmp_path / "bad")
    if breakage == "not JSON":
        _scn(bad).write_text("{ nope")
    else:
        _edit_json(_scn(bad), lambda o: _set(o, "id", "hall a"))
    with pytest.raises(DatasetInvalid) as exc:
        fresh_store.import_folder(bad)
    demo_err = next(e for e in exc.value.errors if str(e.file).endswith("hall_a__v1.json"))
    assert demo_err.message == ("scenario 'hall_a' is invalid (see scenarios/hall_a.json); this demonstration "
                                "is checked once it is mended"), demo_err.message


def test_every_field_problem_of_a_file_is_named_at_once(tmp_path, fresh_store):
    """A file's field problems (missing, mistyped, unknown) stopped at the first: each fix met the next."""
    bad = write_small_dataset(tmp_path / "bad")

    def many(o):
        o["start"].pop("x")
        _set(o, "goal.y", "2.0")
        _set(o, "split", "val")
        _set(o, "pedestrians.1", 7)
        _set(o, "pedestrain", [])
    _edit_json(_scn(bad), many)

    def bad_demo(o):
        o.pop("volunteer")
        _set(o, "poses.2", [0.2, 1.0])
        _set(o, "poses.4.1", math.inf)
    _edit_json(_demo(bad), bad_demo)
    (bad / "maps" / "hall.yaml").write_text(
        "image: nope.png\nresolution: -1\norigin: [0.0, 0.0]\nfree_thresh: 0.9\n")
    (bad / "maps" / "other.yaml").write_text("image: hall.png\nresolution: 0.05\norigin: [0, 0, 0]\n")
    with pytest.raises(DatasetInvalid) as exc:
        fresh_store.import_folder(bad)
    by_file = {e.file.rsplit("/", 1)[-1]: e for e in exc.value.errors}
    assert set(by_file) == {"hall.yaml", "hall_a.json", "hall_a__v1.json"}, by_file

    def fields(e):
        return [e.field, *(f for f, _m in e.more)]
    assert fields(by_file["hall_a.json"]) == ["pedestrain", "start.x", "goal.y", "pedestrians[1]", "split", "map"]
    line = str(by_file["hall_a.json"])
    assert "field 'start.x': missing" in line and "field 'goal.y': expected a number, got string '2.0'" in line
    assert "field 'pedestrians[1]': expected an object, got number 7" in line
    assert "map '../maps/hall.yaml' is invalid" in line  # its map's problems come with the scenario's own
    assert fields(by_file["hall_a__v1.json"]) == ["volunteer", "poses[2]", "poses[4][1]", "scenario"]
    assert fields(by_file["hall.yaml"]) == ["resolution", "origin", "free_thresh", "image"]
    assert "image file 'nope.png' not found" in str(by_file["hall.yaml"])
    assert fresh_store.counts()["scenarios"] == 0


def test_timestamps_out_of_order_are_named_all_and_in_full(tmp_path, fresh_store):
    """Rosbag stamps (1.7e9 s) read "t=1.7e+09 after t=1.7e+09", and only the first bad pose was named."""
    bad = write_small_dataset(tmp_path / "bad")

    def stamped(o):
        for row in o["poses"]:
            row[0] = round(1700000000.123 + row[0], 3)
        for k in (10, 20, 30):
            o["poses"][k][0] = o["poses"][k - 1][0]
    _edit_json(_demo(bad), stamped)
    with pytest.raises(DatasetInvalid) as exc:
        fresh_store.import_folder(bad)
    (err,) = exc.value.errors
    assert err.field == "poses[10]"
    assert "t=1700000001.023 s after t=1700000001.023 s" in err.message
    assert "3 poses in all are not after the one before: poses[10], poses[20], poses[30]" in err.message


def test_what_a_dataset_folder_holds_but_import_does_not_read_is_said(tmp_path, fresh_store):
    """A folder named demo/ or files named *.JSON were passed over without a word: "0 demo(s) added"."""
    root = write_small_dataset(tmp_path / "ds")
    (root / "demos").rename(root / "demo")
    (root / "scenarios" / "hall_b.JSON").write_text(_scn(root).read_text())
    (root / ".DS_Store").write_text("")
    (root / "scenarios" / "._hall_a.json").write_bytes(b"\x00\x05\x16\x07")  # macOS's: was read, and failed
    (root / "Excluded.CSV").write_text("demo,excluded_by,excluded_at,reason\n")
    (root / "maps" / "old.yml").write_text((root / "maps" / "hall.yaml").read_text())
    (root / "images").mkdir()  # a folder holding a map the dataset reads is read, not passed over
    (root / "images" / "hall.png").write_bytes((root / "maps" / "hall.png").read_bytes())
    yaml_text = (root / "maps" / "hall.yaml").read_text().replace("image: hall.png", "image: ../images/hall.png")
    (root / "maps" / "hall.yaml").write_text(yaml_text)
    rep = fresh_store.import_folder(root)
    assert rep.not_read == ["Excluded.CSV (the list of excluded demonstrations is read as excluded.csv only)",
                            "demo/ (a folder the import does not read; it reads maps/, scenarios/ and demos/)",
                            "maps/old.yml (maps/ is read for *.yaml files; this one no scenario names)",
                            "scenarios/hall_b.JSON (only *.json files are read here)"]
    assert "; not read: Excluded.CSV (the list" in rep.summary()
    assert rep.demos_added == 0 and rep.scenarios_added == ["hall_a"]


def test_hand_made_files_in_common_shapes_are_read(tmp_path, fresh_store, capfd):
    """A byte-order mark (Notepad, PowerShell 5) and "group": 1.0 (numpy, pandas) were refused."""
    root = write_small_dataset(tmp_path / "ds")
    _edit_json(_scn(root), lambda o: _set(o, "pedestrians.0.group", 1.0))
    _scn(root).write_text(_scn(root).read_text(), encoding="utf-8-sig")
    rep = fresh_store.import_folder(root)
    assert rep.scenarios_added == ["hall_a"] and fresh_store.scenario("hall_a").pedestrians[0].group == 1

    bad = write_small_dataset(tmp_path / "bad")
    png = bad / "maps" / "hall.png"
    png.write_bytes(png.read_bytes()[: len(png.read_bytes()) // 2])  # cut short
    (bad / "maps" / "other.yaml").write_text("")
    capfd.readouterr()
    with pytest.raises(DatasetInvalid) as exc:
        fresh_store.import_folder(bad)
    msg = str(exc.value)
    assert "field 'image': cannot decode hall.png: truncated, damaged or not a PNG or PGM image" in msg
    assert "other.yaml: the file is empty" in msg
    assert "imdecode" not in capfd.readouterr().err  # OpenCV's own log line kept off the terminal


def test_a_file_of_many_problems_names_the_first_and_counts_the_rest(tmp_path, fresh_store):
    bad = write_small_dataset(tmp_path / "bad")
    _edit_json(_demo(bad), lambda o: _set(o, "poses", [[0.1 * k, "x", 2.0, 0.0] for k in range(40)]))
    with pytest.raises(DatasetInvalid) as exc:
        fresh_store.import_folder(bad)
    (err,) = exc.value.errors
    line = str(err)
    assert line.count("expected a number, got string 'x'") == 12 and line.endswith("; and 28 more problems")


def test_partial_import_keeps_the_valid_files_and_lists_the_rest(tmp_path, fresh_store):
    root = write_small_dataset(tmp_path / "ds")
    write_demo(root / "demos" / "hall_a__v2.json", demo_obj("v2"))
    _edit_json(root / "demos" / "hall_a__v2.json", _short_demo)
    rep = fresh_store.import_folder(root, partial=True)
    assert rep.scenarios_added == ["hall_a"]
    assert rep.demos_added == 1
    assert len(rep.rejected) == 1 and "hall_a__v2.json" in str(rep.rejected[0])
    assert [d.volunteer for d in fresh_store.demos()] == ["v1"]


def test_valid_dataset_reads_with_exact_values(small_dataset):
    ds = read_dataset(small_dataset)
    scn = ds.scenarios["hall_a"]
    assert scn.map.name == "hall" and scn.map.width == 120 and scn.map.height == 80
    assert scn.start.xy == (0.6, 2.0) and scn.goal.xy == (5.4, 2.0)
    assert [p.group for p in scn.pedestrians] == [1, None]
    assert scn.split == "train" and scn.goal_tolerance == 0.3
    assert len(ds.demos) == 1 and ds.demos[0].id == "hall_a__v1"
    assert ds.demos[0].poses.shape[1] == 4


def test_world_pixel_transforms_follow_map_server(small_dataset):
    gm = read_dataset(small_dataset).scenarios["hall_a"].map
    # origin is the lower-left pixel: world (0.025, 0.025) is that pixel's centre,
    # i.e. image column 0 of the LAST row.
    np.testing.assert_allclose(gm.world_to_pixel([0.025, 0.025]), [0.0, 79.0])
    np.testing.assert_allclose(gm.pixel_to_world([0.0, 0.0]), [0.025, 3.975])
    # the pillar occupies image rows 35-44, cols 55-64 -> world y 1.775..2.225
    assert gm.is_occupied((3.0, 2.0)) and not gm.is_occupied((3.0, 2.6))
    assert gm.occupied.shape == (80, 120) and gm.occupied[0, 0]


def test_pgm_maps_are_read(tmp_path):
    root = write_small_dataset(tmp_path / "ds")
    img = cv2.imread(str(root / "maps" / "hall.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(root / "maps" / "hall.pgm"), img)
    (root / "maps" / "hall.png").unlink()
    y = root / "maps" / "hall.yaml"
    y.write_text(y.read_text().replace("hall.png", "hall.pgm"))
    ds = read_dataset(root)
    assert ds.scenarios["hall_a"].map.image_format == "pgm"
    assert np.array_equal(ds.scenarios["hall_a"].map.image, img)


def test_a_plain_text_pgm_without_a_last_newline_is_read(tmp_path):
    """OpenCV refused a P2 (plain-text) PGM whose last number ends the file as damaged."""
    root = write_small_dataset(tmp_path / "ds")
    img = cv2.imread(str(root / "maps" / "hall.png"), cv2.IMREAD_UNCHANGED)
    rows = "\n".join(" ".join(str(v) for v in row) for row in img)
    (root / "maps" / "hall.pgm").write_text(f"P2\n{img.shape[1]} {img.shape[0]}\n255\n{rows}")  # no newline at the end
    (root / "maps" / "hall.png").unlink()
    y = root / "maps" / "hall.yaml"
    y.write_text(y.read_text().replace("hall.png", "hall.pgm"))
    assert np.array_equal(read_dataset(root).scenarios["hall_a"].map.image, img)


def test_map_yaml_numbers_read_as_ros_reads_them(tmp_path):
    """ROS's yaml-cpp reads 5e-2 as a number; PyYAML (YAML 1.1) read it as text and the map was
    refused ("expected a number, got string '5e-2'")."""
    root = write_small_dataset(tmp_path / "ds")
    y = root / "maps" / "hall.yaml"
    text = y.read_text()
    assert "resolution: 0.05" in text and "origin: [0.0, 0.0, 0.0]" in text
    y.write_text(text.replace("resolution: 0.05", "resolution: 5e-2").replace("origin: [0.0, 0.0, 0.0]",
                                                                                "origin: [0E0, -0.0e+0, 0e-3]"))
    gm = read_dataset(root).scenarios["hall_a"].map
    assert gm.resolution == 0.05 and tuple(gm.origin) == (0.0, 0.0, 0.0)
    y.write_text(text.replace("resolution: 0.05", "resolution: '5e-2'"))  # quoted: text, as before
    with pytest.raises(DatasetInvalid, match="field 'resolution': expected a number, got string '5e-2'"):
        read_dataset(root)


def test_single_scenario_file_is_read(small_dataset):
    scn = read_scenario_file(small_dataset / "scenarios" / "hall_a.json")
    assert scn.id == "hall_a"
    with pytest.raises(FormatError, match=r"bad.json: field 'map': path '../../../x.yaml' leaves the dataset folder"):
        bad = small_dataset / "scenarios" / "bad.json"
        bad.write_text(json.dumps({**json.loads((small_dataset / "scenarios" / "hall_a.json").read_text()),
                                   "map": "../../../x.yaml"}))
        read_scenario_file(bad)


def test_canonical_json_keeps_numbers_exact():
    obj = {"poses": [[0.1, 1.0000000000000002, -3.5e-7, 2]], "a": {"x": 0.30000000000000004}}
    assert json.loads(dumps(obj)) == obj
    assert dumps(obj) == dumps(json.loads(dumps(obj)))


def test_a_map_image_too_large_is_refused_from_its_header_before_decoding(tmp_path, fresh_store, monkeypatch):
    import storage.formats as formats

    def never(buf):
        raise AssertionError("decoded")
    monkeypatch.setattr(formats, "_quiet_imdecode", never)
    root = write_small_dataset(tmp_path / "ds")
    (root / "maps" / "hall.png").write_bytes(png_declaring(30000, 30000))
    with pytest.raises(DatasetInvalid) as exc:
        fresh_store.import_folder(root)
    assert "hall.png is 30000 x 30000 px, more than the 64 million pixels a map may have" in str(exc.value)
    (root / "maps" / "hall.png").write_bytes(b"P5\n# made by a scanner\n40000 20000\n255\n")
    with pytest.raises(DatasetInvalid, match="hall.png is 40000 x 20000 px"):
        fresh_store.import_folder(root)
    # a comment long enough to push the size past a fixed window of the header
    (root / "maps" / "hall.png").write_bytes(b"P5\n#" + b"c" * 600 + b"\n8100 8100\n255\n")
    with pytest.raises(DatasetInvalid, match="hall.png is 8100 x 8100 px"):
        fresh_store.import_folder(root)


def test_a_value_quoted_in_a_message_is_cut_short_and_yaml_aliases_are_not_written_out(tmp_path):
    """Nine nested YAML aliases are about 570 bytes and, written out in a message, 5 GB
    (six here: 5 MB)."""
    from storage.formats import parse_map_yaml

    levels = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    levels += [f"a{k}: &a{k} [{', '.join([f'*a{k - 1}'] * 10)}]" for k in range(1, 6)]
    text = "\n".join(levels) + "\nimage: hall.png\nresolution: 0.05\norigin: [0, 0, 0]\nmode: *a5\n"
    with pytest.raises(FormatError) as exc:
        parse_map_yaml(text, "m.yaml", "m", lambda ref: (b"", "png", ref))
    msg = str(exc.value)
    assert "only 'trinary' maps are supported, got a list" in msg and len(msg) < 1000, len(msg)
    root = write_small_dataset(tmp_path / "ds")
    _edit_json(_scn(root), lambda o: _set(o, "split", "t" * 5000))
    with pytest.raises(FormatError) as exc:
        read_scenario_file(_scn(root))
    msg = str(exc.value)
    assert "got 'ttttt" in msg and "...' (5000 characters)" in msg and len(msg) < 1000, msg[:300]


def test_the_size_limit_is_the_imports_a_map_stored_already_still_loads(tmp_path, fresh_store, monkeypatch):
    import storage.formats as formats

    root = write_small_dataset(tmp_path / "ds")
    fresh_store.import_folder(root)
    name = fresh_store.scenario("hall_a").map.name
    monkeypatch.setattr(formats, "MAX_MAP_PIXELS", 10)  # a limit lower than the stored map
    from storage.store import Store

    with Store(fresh_store.path) as again:  # read from the file, not from this store's cache
        assert again.map(name).image.size > 10
    with pytest.raises(DatasetInvalid, match="more than the 1e-05 million pixels a map may have"):
        read_dataset(root)
