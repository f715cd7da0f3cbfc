"""How long a volunteer waits for their page in a browser without a GPU.

    python bench/page_load.py [--repeats 5]

Browsers without a GPU (virtual machines, remote desktops, CI) draw WebGL on the CPU
(SwiftShader), and compile each shader program there too, on the page's main thread as far as
the page is concerned: nothing else happens meanwhile, not even the panel's buttons appearing.

For each repeat this opens the app (an in-process server on the bundled scenarios) in a fresh
Debian chromium (headless, software WebGL, as the browser tests; a fresh profile, so no shader
is cached from the page before), clicks "Volunteer: drive the robot" and measures

* the seconds from that click until the drive buttons are on the page;
* the longest task on the browser's main thread meanwhile (ms).

The baseline, measured in the same run: the same page with its meshes in viser's default
"standard" material (three.js's physically based one), as drawn before 2026-12-21; the app draws
them in the toon material (``app.scene_view.MESH_MATERIAL``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "tests" / "app")]

from browser_support import CHROMIUM, CHROMIUM_ARGS  # noqa: E402

from app import scene_view  # noqa: E402
from app.server import GanrrtServer  # noqa: E402

BASELINE_MATERIAL = "standard"
LONG_TASKS_JS = """() => { window._lt = []; new PerformanceObserver(
    l => l.getEntries().forEach(e => window._lt.push(e.duration))).observe({entryTypes: ['longtask']}); }"""


def open_volunteer_page(p, url: str) -> tuple[float, float]:
    """(seconds from the role click to the drive buttons, longest main-thread task in ms meanwhile)
    for one visit in a fresh browser."""
    browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
    try:
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(url)
        role = page.get_by_role("button", name="Volunteer: drive the robot")
        role.wait_for(timeout=60_000)
        time.sleep(1.0)  # the welcome screen's own drawing is not counted
        page.evaluate(LONG_TASKS_JS)
        t0 = time.perf_counter()
        role.click()
        page.get_by_role("button", name="Forward").wait_for(timeout=120_000)
        waited = time.perf_counter() - t0
        tasks = page.evaluate("window._lt")
        return waited, max(tasks, default=0.0)
    finally:
        browser.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="visits per variant; medians reported (default 5)")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats: expected at least 1, got {args.repeats}")
    from playwright.sync_api import sync_playwright

    app_material = scene_view.MESH_MATERIAL
    got: dict[str, list[tuple[float, float]]] = {"baseline": [], "app": []}
    with tempfile.TemporaryDirectory() as tmp:
        server = GanrrtServer(Path(tmp) / "bench.db", host="127.0.0.1", port=0, verbose=False)
        try:
            with sync_playwright() as p:
                for rep in range(args.repeats):  # alternating, so that a busy spell hits both
                    for label, material in (("baseline", BASELINE_MATERIAL), ("app", app_material)):
                        scene_view.MESH_MATERIAL = material  # read when the page is drawn
                        got[label].append(open_volunteer_page(p, server.url))
                        print(f"{label} ({rep + 1} of {args.repeats}): page after {got[label][-1][0]:.1f} s, "
                              f"longest task {got[label][-1][1]:.0f} ms", file=sys.stderr, flush=True)
        finally:
            scene_view.MESH_MATERIAL = app_material
            server.close()

    (b_s, b_ms), (a_s, a_ms) = (tuple(statistics.median(v) for v in zip(*got[k])) for k in ("baseline", "app"))
    print(f"\nThe volunteer's page in a software-rendered chromium, a fresh browser each visit; medians over "
          f"{args.repeats} visits each.\n")
    print("| meshes | role click to drive buttons | longest main-thread task |")
    print("|---|---|---|")
    print(f"| baseline ({BASELINE_MATERIAL} material) | {b_s:.1f} s | {b_ms:.0f} ms |")
    print(f"| app ({app_material} material) | {a_s:.1f} s | {a_ms:.0f} ms |")
    print(f"\nbaseline / app: {b_s / a_s:.2f}x the wait, {b_ms / max(a_ms, 1.0):.2f}x the longest task")
    return 0


if __name__ == "__main__":
    sys.exit(main())
