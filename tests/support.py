"""Test data shared by the suites: a small valid dataset folder written in
the interchange format (a 6 x 4 m hall with a pillar and two people)."""

from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path

import cv2
import numpy as np


def hall_image(width=120, height=80) -> np.ndarray:
    """A 6 x 4 m room at 0.05 m/px: walls round the edge and a pillar in the middle."""
    img = np.full((height, width), 254, np.uint8)
    img[:3, :] = img[-3:, :] = 0
    img[:, :3] = img[:, -3:] = 0
    img[35:45, 55:65] = 0  # pillar at x 2.75-3.25 m, image rows 35-44 -> y 1.75-2.25 m
    return img


def write_small_dataset(root: Path, *, with_demo=True) -> Path:
    """maps/hall.yaml + png, scenarios/hall_a.json, demos/hall_a__v1.json."""
    (root / "maps").mkdir(parents=True, exist_ok=True)
    (root / "scenarios").mkdir(exist_ok=True)
    (root / "demos").mkdir(exist_ok=True)
    cv2.imwrite(str(root / "maps" / "hall.png"), hall_image())
    (root / "maps" / "hall.yaml").write_text(
        "image: hall.png\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    scn = {
        "id": "hall_a", "map": "../maps/hall.yaml",
        "start": {"x": 0.6, "y": 2.0, "yaw": 0.0}, "goal": {"x": 5.4, "y": 2.0},
        "pedestrians": [{"x": 3.0, "y": 3.2, "yaw": -1.57, "group": 1},
                        {"x": 3.0, "y": 0.8, "yaw": 1.57}],
        "split": "train",
    }
    (root / "scenarios" / "hall_a.json").write_text(json.dumps(scn, indent=2))
    if with_demo:
        write_demo(root / "demos" / "hall_a__v1.json", demo_obj())
    return root


def demo_obj(volunteer="v1") -> dict:
    """A 10 Hz demo from the start (0.6, 2) to the goal (5.4, 2), passing above
    the pillar (top edge y = 2.25) at y = 2.6, below the person at y = 3.2."""
    pts = [(0.6, 2.0), (2.0, 2.6), (4.0, 2.6), (5.4, 2.0)]
    poses = []
    t = 0.0
    for (x0, y0), (x1, y1) in zip(pts, pts[1:]):
        n = max(2, int(math.hypot(x1 - x0, y1 - y0) / 0.05))
        for k in range(n):
            a = k / n
            poses.append([round(t, 3), x0 + a * (x1 - x0), y0 + a * (y1 - y0), math.atan2(y1 - y0, x1 - x0)])
            t += 0.1
    poses.append([round(t, 3), 5.4, 2.0, 0.0])
    return {"scenario": "hall_a", "volunteer": volunteer, "source": "import", "poses": poses}


def write_demo(path: Path, obj: dict) -> None:
    path.write_text(json.dumps(obj))


def poll(predicate, timeout: float, what: str):
    """Wait until ``predicate()`` is truthy and return it; fail naming ``what``."""
    end = time.monotonic() + timeout
    while not (got := predicate()):
        assert time.monotonic() < end, f"timed out after {timeout} s waiting for {what}"
        time.sleep(0.02)
    return got


def copy_db(src: Path, dst: Path) -> Path:
    """Copy a SQLite database with its WAL files (a template used by several tests)."""
    for suffix in ("", "-wal", "-shm"):
        f = Path(str(src) + suffix)
        if f.exists():
            shutil.copyfile(f, str(dst) + suffix)
    return dst


def register_models(store, kinds=("rtirl", "nn-rtirl", "gan-rtirl")) -> dict[str, int]:
    """Untrained cost models, made active, as the app's models of ``kinds``
    (each network seeded by its kind, so any subset gets the same weights)."""
    import torch

    from training.networks import CostNet, state_dict_bytes
    from training.registry import linear_weights_bytes

    ids = {}
    for kind in kinds:
        if kind == "rtirl":
            weights = linear_weights_bytes([0.4, 0.3, 0.1, 0.1, 0.1])
            mid, _ = store.save_model("rtirl", {"floor": 0.05}, weights, [], [], {})
        else:
            torch.manual_seed(("nn-rtirl", "gan-rtirl").index(kind))
            mid, _ = store.save_model(kind, {"hidden": 10, "floor": 0.05}, state_dict_bytes(CostNet()), [], [], {})
        store.set_active_model(mid)
        ids[kind] = mid
    return ids


def png_declaring(width: int, height: int) -> bytes:
    """A PNG signature and IHDR chunk declaring ``width`` x ``height`` (what a decoder reads
    first; a real 30000 x 30000 white PNG is under 1 MB and decodes into 900 MB)."""
    import struct
    import zlib

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    return b"\x89PNG\r\n\x1a\n" + chunk


def chart_word_problems(fig, *, inside: bool = True, overlap: bool = True) -> list[str]:
    """What is wrong with the words of a matplotlib figure as drawn: (``inside``) any text
    (titles, tick and axis labels, value labels, legends, captions) that runs off the picture
    (not for a figure saved with ``bbox_inches="tight"``, which grows to hold them), and
    (``overlap``) any two upright ones that lie on each other (a slanted label's box is a poor
    outline of it)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    texts = [*fig.texts]  # the suptitle among them
    for ax in fig.axes:
        (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
        texts += [ax.title, ax._left_title, ax._right_title, ax.xaxis.label, ax.yaxis.label, *ax.texts,
                  *(t for t in ax.get_xticklabels() if x0 <= t.get_position()[0] <= x1),  # the ones drawn
                  *(t for t in ax.get_yticklabels() if y0 <= t.get_position()[1] <= y1)]
        legend = ax.get_legend()
        if legend is not None:
            texts += legend.get_texts()
    boxes = [(t.get_text(), t.get_rotation() % 180 == 0, t.get_window_extent(renderer))
             for t in texts if t.get_visible() and t.get_text().strip()]
    whole = fig.bbox
    problems = [f"{text!r} runs off the picture" for text, _, b in boxes if inside and (
                b.x0 < whole.x0 - 0.5 or b.x1 > whole.x1 + 0.5 or b.y0 < whole.y0 - 0.5 or b.y1 > whole.y1 + 0.5)]
    if overlap:
        upright = [(text, b) for text, flat, b in boxes if flat]
        problems += [f"{a!r} lies on {c!r}" for i, (a, ba) in enumerate(upright)
                     for c, bc in upright[i + 1:] if ba.overlaps(bc)]
    return problems


def on_savefig(monkeypatch, look) -> None:
    """Have ``look(fig, path, kwargs)`` see every matplotlib figure just before it is saved (the
    figure as the code under test drew it, which its PNG alone does not tell)."""
    import matplotlib.figure

    real = matplotlib.figure.Figure.savefig

    def savefig(fig, path, *a, **kw):
        look(fig, path, kw)
        return real(fig, path, *a, **kw)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
