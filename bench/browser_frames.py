"""Frame cost of a map with many people in a software-rendered browser, and the clicks it keeps.

    python bench/browser_frames.py [--people 10,30,60] [--repeats 3] [--settle 5] [--clicks 15] [--drain 5]

Browsers without a GPU (virtual machines, remote desktops, CI) draw WebGL on the CPU. There, a
scene's frame can take long enough to lose input: viser's client sends scene clicks through a
20 ms throttle that keeps only the latest message, so clicks queued behind a long frame arrive as
one (the Editor's "adds a person" lost 13 of 15 clicks 0.35 s apart at 60 people).

For each number of people this draws a bundled map with that many people standing on a grid
(``app.scene_view.draw_scenario``, as every page draws a scenario) in an in-process viser server,
opens it in Debian's chromium (headless, software WebGL, as the browser tests), and measures

* how many of 15 clicks on the map (``--clicks``), 0.35 s apart, reach the server;
* the browser's long tasks (main-thread work over 50 ms) meanwhile, median in ms: each click
  makes viser draw (it draws on demand), so they are mostly the scene's frames.

The baseline, measured in the same run: the same scene with the people drawn as before
2026-12-20, four scene nodes each (a frame, body, head and keep-out ring) and the rings 0.015 m
wide in world units (viser draws world-wide lines twice, with a costlier shader); the app draws
all people in three nodes (``app.scene_view.draw_people``) with rings 1.5 px wide.
"""

from __future__ import annotations

import argparse
import dataclasses
import socket
import statistics
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "tests" / "app")]

import viser  # noqa: E402
from browser_support import CHROMIUM, CHROMIUM_ARGS  # noqa: E402

from app import scene_view  # noqa: E402
from app.researcher_scene import fit_view  # noqa: E402
from app.scene_view import COLORS, Z_RING, circle_segments, draw_scenario  # noqa: E402
from planner.scenario import PEDESTRIAN_CLEARANCE, Pedestrian  # noqa: E402
from storage.formats import read_scenario_file  # noqa: E402

SCENARIO = ROOT / "static_scenarios" / "scenarios" / "corridor_01_a.json"
CLICK_GAP_S = 0.35
WORLD_RING_M = 0.015
"""The keep-out rings' width before: 0.015 m in world units."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def draw_people_before(scene, people, name: str) -> None:
    """The people as drawn before 2026-12-20: four nodes each, world-wide rings."""
    (body_v, body_f), (head_v, head_f) = scene_view._person_meshes()  # the same shapes
    for i, p in enumerate(people):
        node = f"{name}/{i}"
        scene.add_frame(node, show_axes=False, position=(p.x, p.y, 0.0), wxyz=scene_view.yaw_wxyz(p.yaw))
        scene.add_mesh_simple(f"{node}/body", body_v, body_f, color=COLORS["person"], side="double",
                              cast_shadow=False, receive_shadow=False)
        scene.add_mesh_simple(f"{node}/head", head_v, head_f, color=COLORS["person_head"], side="double",
                              cast_shadow=False, receive_shadow=False)
        scene.add_line_segments(f"{node}/keep_out", circle_segments((0.0, 0.0), PEDESTRIAN_CLEARANCE, Z_RING),
                                colors=COLORS["keep_out"], thickness=WORLD_RING_M)


def crowd(scn, n: int):
    """``scn`` with ``n`` people on a 0.5 m grid across the middle of its map (walls or not:
    only the drawing is measured)."""
    xmin, ymin, xmax, ymax = scn.map.bounds
    cols = max(1, int((xmax - xmin - 2.0) / 0.5))
    x0, y0 = xmin + 1.0, (ymin + ymax) / 2 - 0.25 * (n // cols)
    people = tuple(Pedestrian(x0 + 0.5 * (k % cols), y0 + 0.5 * (k // cols), 0.3 * k, None) for k in range(n))
    return dataclasses.replace(scn, pedestrians=people)


class Scene:
    """An in-process viser server drawing one scenario per page, counting the clicks it receives."""

    def __init__(self):
        self.server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
        self.scn = None
        self.before = False
        self.clicks = 0
        self.lock = threading.Lock()
        self.server.on_client_connect(self._draw)

    def _draw(self, client: viser.ClientHandle) -> None:
        draw_scenario(client.scene, self.scn, "/bench")
        if self.before:  # the baseline: the people drawn again as before, in place of the app's
            client.scene.remove_by_name("/bench/people")
            draw_people_before(client.scene, self.scn.pedestrians, "/bench/people_before")
        fit_view(client, self.scn.map.bounds)
        client.scene.on_click()(self._clicked)

    def _clicked(self, _event) -> None:
        with self.lock:
            self.clicks += 1

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server.get_port()}"


LONG_TASKS_JS = """() => { window._lt = []; new PerformanceObserver(
    l => l.getEntries().forEach(e => window._lt.push(e.duration))).observe({entryTypes: ['longtask']}); }"""


def measure(browser, scene: Scene, settle: float, clicks: int, drain: float) -> tuple[float, int]:
    """(median long task in ms while clicking, clicks of ``clicks`` received) for one page of ``scene``;
    ``drain``: seconds left after the last click for the clicks still queued to arrive.
    A click makes the page draw a frame (viser draws on demand), so the clicks' long tasks are
    mostly the scene's frames."""
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    try:
        page.goto(scene.url)
        page.locator("canvas").first.wait_for(timeout=30_000)
        time.sleep(settle)  # the scene arrives and its first frames are drawn
        box = page.locator("canvas").first.bounding_box()
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        with scene.lock:
            scene.clicks = 0
        page.evaluate(LONG_TASKS_JS)
        for k in range(clicks):
            page.mouse.click(cx - 200 + 25 * k, cy)
            time.sleep(CLICK_GAP_S)
        time.sleep(drain)  # queued clicks still on their way
        tasks = page.evaluate("window._lt")
        with scene.lock:
            got = scene.clicks
        return (statistics.median(tasks) if tasks else 0.0), got
    finally:
        page.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--people", default="10,30,60", help="numbers of people, comma-separated (default 10,30,60)")
    ap.add_argument("--repeats", type=int, default=3, help="pages per variant and size; medians reported (default 3)")
    ap.add_argument("--settle", type=float, default=5.0,
                    help="seconds a page is left to load and draw before the clicks (default 5)")
    ap.add_argument("--clicks", type=int, default=15, help="clicks on the map per page (default 15)")
    ap.add_argument("--drain", type=float, default=5.0,
                    help="seconds after the last click for queued clicks to arrive (default 5)")
    args = ap.parse_args(argv)
    try:
        sizes = [int(v) for v in args.people.split(",")]
    except ValueError:
        ap.error(f"--people: expected numbers separated by commas, got {args.people!r}")
    if args.clicks < 1:
        ap.error(f"--clicks: expected at least 1, got {args.clicks}")
    from playwright.sync_api import sync_playwright

    base = read_scenario_file(SCENARIO)
    scene = Scene()
    rows = []
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
            for n in sizes:
                scene.scn = crowd(base, n)
                got: dict[str, list[tuple[float, int]]] = {"baseline": [], "app": []}
                for rep in range(args.repeats):  # alternating, so that a busy spell hits both
                    for label, before in (("baseline", True), ("app", False)):
                        scene.before = before
                        got[label].append(measure(browser, scene, args.settle, args.clicks, args.drain))
                        print(f"{n} people, {label} ({rep + 1} of {args.repeats}): long tasks median "
                              f"{got[label][-1][0]:.0f} ms, {got[label][-1][1]} of {args.clicks} clicks",
                              file=sys.stderr, flush=True)
                rows.append((n, *(tuple(statistics.median(v) for v in zip(*got[k])) for k in ("baseline", "app"))))
            browser.close()
    finally:
        scene.server.stop()

    print(f"\nA software-rendered chromium, {args.clicks} clicks {CLICK_GAP_S} s apart; long tasks: their median "
          "meanwhile.\n")
    print(f"Medians over {args.repeats} pages each.\n")
    print("| people | baseline long task | app long task | baseline / app | baseline clicks | app clicks |")
    print("|---|---|---|---|---|---|")
    for n, (b_ms, b_clicks), (a_ms, a_clicks) in rows:
        ratio = f"{b_ms / a_ms:.2f}x" if a_ms > 0 else "-"
        print(f"| {n} | {b_ms:.0f} ms | {a_ms:.0f} ms | {ratio} | {b_clicks:g} of {args.clicks} | {a_clicks:g} of {args.clicks} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
