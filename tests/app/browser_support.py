"""What the browser tests share: Debian's chromium launched through Playwright
with the flags of shared/viser-facts.md, polling, world-to-pixel projection
for the top-down camera, and pixel reading.

Imported by the browser tests; not a conftest (see teleop_fixtures.py).
"""

from __future__ import annotations

import math
import sys
import threading
import traceback
from pathlib import Path
from urllib.parse import urlsplit

import cv2
import numpy as np
import pytest
from support import poll  # noqa: F401  (the browser tests import it from here)

APPEAR_MS = 60_000
"""How long a browser test waits for a page, a screen or a button to appear: generous, since only
a failing test waits it out, and a loaded machine (the suite runs on every core, beside whatever
else runs) has taken more than 20 s to build the volunteer's page that takes 3 s alone."""

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


def off_the_machine(url: str) -> bool:
    """Whether the browser asked for ``url`` from somewhere other than this machine
    (data: and blob: URLs are made in the page itself)."""
    scheme = urlsplit(url).scheme
    return scheme not in ("data", "blob") and urlsplit(url).hostname not in LOCAL_HOSTS


@pytest.fixture
def page():
    """A fresh chromium page; after the test, every request it made must have gone to this
    machine: the app works offline (the brief), so no page may load a font, a script, an image
    or an environment map from elsewhere (viser 1.1.1's own page loads none, viser-facts.md)."""
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        pg = browser.new_page(viewport={"width": 1280, "height": 800})
        fetched_elsewhere: list[str] = []
        pg.on("request", lambda r: off_the_machine(r.url) and fetched_elsewhere.append(r.url))
        yield pg
        browser.close()
    assert not fetched_elsewhere, f"the page fetched from off the machine: {fetched_elsewhere[:5]}"


def page_at_failure(pg, path) -> str:
    """What the page shows, for the report of a browser test that failed (one that times out
    waiting for a button otherwise says nothing of what was there instead): its visible text,
    and a screenshot saved to ``path``. Read while the test's server still runs."""
    try:
        text = pg.locator("body").inner_text(timeout=5_000)
        pg.screenshot(path=str(path), timeout=10_000)
    except Exception as e:  # the page itself may be what broke
        return f"the page could not be read: {e}"
    text = " | ".join(line.strip() for line in text.splitlines() if line.strip())
    return f"{pg.url}; screenshot {path}\n{text[:3000]}"


def server_at_failure(funcargs: dict) -> str:
    """What the server side was doing when a browser test failed: each role app's sessions
    (step, playback, whether a tick failed, whether its lock is held) and every thread's
    innermost frames. A page that stopped changing says nothing of why; this tells a
    stalled animation thread or a held lock from updates that never reached the browser."""
    lines = []
    for name, value in funcargs.items():
        srv = value[0] if isinstance(value, tuple) and value else value
        for role, app in getattr(srv, "apps", {}).items():
            for s in app.sessions() if hasattr(app, "sessions") else []:
                held = not s.lock.acquire(blocking=False)
                if not held:
                    s.lock.release()
                fields = {f: getattr(s, f, None) for f in ("closed", "tick_failed", "play", "watched", "phase")}
                lines.append(f"{name}: {role}: {s!r} lock held={held} {fields}")
    frames = sys._current_frames()
    for th in threading.enumerate():
        frame = frames.get(th.ident)
        if frame is None or th is threading.current_thread():
            continue
        stack = traceback.extract_stack(frame)[-4:]
        lines.append(f"thread {th.name}: " + " <- ".join(f"{Path(f.filename).name}:{f.lineno} {f.name}"
                                                       for f in reversed(stack)))
    return "\n".join(lines)[:6000]


class Projector:
    """World (x, y, 0) -> page pixel, for the top-down camera the server set."""

    def __init__(self, page, camera):
        box = page.locator("canvas").first.bounding_box()
        self.x0, self.y0, self.w, self.h = box["x"], box["y"], box["width"], box["height"]
        self.cx, self.cy, dist = camera.position
        self.f = (self.h / 2.0) / (dist * math.tan(camera.fov / 2.0))

    def __call__(self, x: float, y: float) -> tuple[int, int]:
        return (int(round(self.x0 + self.w / 2 + (x - self.cx) * self.f)),
                int(round(self.y0 + self.h / 2 - (y - self.cy) * self.f)))


def screenshot(page, path) -> np.ndarray:
    """RGB pixels of the page (also saved to ``path``, to look at when a check fails)."""
    png = page.screenshot(path=str(path))
    bgr = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB).astype(int)


def patch(img: np.ndarray, uv: tuple[int, int], r: int = 2) -> np.ndarray:
    """Mean colour of a small square around a pixel."""
    u, v = uv
    return img[v - r:v + r + 1, u - r:u + r + 1].reshape(-1, 3).mean(axis=0)


def css_rgb(value: str) -> tuple[int, int, int]:
    """``rgb(r, g, b)`` or ``rgba(r, g, b, a)`` as computed by the browser."""
    return tuple(int(float(v)) for v in value[value.index("(") + 1:value.index(")")].split(",")[:3])


def contrast_ratio(a, b) -> float:
    """WCAG 2's contrast ratio of two sRGB colours (1 to 21)."""
    def luminance(rgb):
        c = np.asarray(rgb, dtype=float) / 255.0
        c = np.where(c <= 0.03928, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
        return 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
    hi, lo = sorted((luminance(a), luminance(b)), reverse=True)
    return (hi + 0.05) / (lo + 0.05)
