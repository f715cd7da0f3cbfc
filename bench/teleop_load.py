"""Load benchmark: simulated volunteers driving at once against a server process.

    python bench/teleop_load.py [--clients 20] [--seconds 30]

Starts ``python -m app.server`` in its own process on a temporary database
with the test corridor scenarios, connects N fake browsers
(tests/app/viser_client.py, one thread each, in this process), has each one
choose "volunteer" and then drive in cycles: hold a turn button at 20 Hz
for 1 s, let go for 1 s (the robot brakes to a standstill), the other way
next time. Turning on the spot keeps every robot recording without ever
reaching the goal or a wall, so all N stay in the driving state throughout.

Reported:

* server CPU (percent of one core) while everyone drives, and idle with
  everyone connected;
* server memory (RSS) before anyone connects and with N attached, and the
  difference per client;
* the delay from a drive command to the robot's new pose: the time from
  sending the first hold message of a cycle (the robot standing still) to
  receiving the first pose message for that client's robot, median and p95.
  It includes one 20 Hz server tick (0-50 ms of waiting), viser's 1/60 s
  message batching, and this process's own decoding, so it is an upper
  bound on what a browser would see.

The baseline, measured first on the same server in the same run: one
volunteer driving alone for as long. The ratios against it say what the
load costs: the N-client median delay over the one-client median, and the
server CPU per driving volunteer (above the connected-idle level) over the
lone volunteer's.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "app")]

from teleop_fixtures import write_corridor_dataset  # noqa: E402
from viser_client import ViserTestClient  # noqa: E402

ROBOT = "/teleop/robot"
VOLUNTEER = "Volunteer: drive the robot"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(tmp: Path, dataset: Path | None) -> tuple[subprocess.Popen, str]:
    ds = dataset or write_corridor_dataset(tmp / "dataset", n=3)
    cmd = [sys.executable, "-m", "app.server", "--host", "127.0.0.1", "--port", str(free_port()),
           "--db", str(tmp / "bench.db"), "--bundled", str(ds)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    deadline = time.monotonic() + 60
    for line in proc.stdout:
        m = re.search(r"open (http://\S+) in a web browser", line)
        if m:
            threading.Thread(target=lambda: [None for _ in proc.stdout], daemon=True).start()  # keep draining
            return proc, m.group(1)
        if time.monotonic() > deadline:
            break
    proc.kill()
    raise RuntimeError("the server did not print its address")


class Volunteer(threading.Thread):
    """One fake browser that chooses 'volunteer' and then drives in cycles."""

    def __init__(self, url: str, k: int, ready: threading.Barrier, go: threading.Event, stop: threading.Event):
        super().__init__(daemon=True, name=f"volunteer-{k}")
        self.k, self.ready, self.go, self.stop_ev = k, ready, go, stop
        self.client = ViserTestClient(url)
        self.client.keep_log = False  # 20 clients x 20 Hz for minutes: keep memory flat
        self.latencies: list[float] = []
        self.rng = random.Random(k)
        self.poses = 0
        self.error: BaseException | None = None
        self._sent_at: float | None = None
        self._last_pose = 0.0
        self.client.listeners.append(self._on_message)

    def _on_message(self, rec) -> None:
        m = rec.message
        if m["type"] in ("SetOrientationMessage", "SetPositionMessage") and m["name"] == ROBOT:
            self.poses += 1
            self._last_pose = rec.at
            if self._sent_at is not None:
                self.latencies.append(rec.at - self._sent_at)
                self._sent_at = None

    def run(self) -> None:
        c = self.client
        try:
            c.connect()
            c.click(VOLUNTEER, timeout=60)
            c.wait_markdown("Ready.", timeout=60)
            buttons = [c.wait_element("Turn left").uuid, c.wait_element("Turn right").uuid]
            self.ready.wait()
            self.go.wait()
            time.sleep(self.k * 0.1)  # stagger, so cycles do not all start on the same tick
            cycle = 0
            while not self.stop_ev.is_set():
                # Only time a command given to a robot that is standing still.
                while time.perf_counter() - self._last_pose < 0.3 and not self.stop_ev.is_set():
                    time.sleep(0.02)
                # A random phase against the server's 20 Hz tick: without it
                # every command would land just after a tick (0.3 s is six
                # ticks) and the delay would always be a whole tick.
                time.sleep(self.rng.uniform(0.0, 0.25))
                uuid = buttons[cycle % 2]
                self._sent_at = time.perf_counter()
                end = self._sent_at + 1.0
                nxt = self._sent_at
                while nxt < end and not self.stop_ev.is_set():
                    c.hold_once(uuid)
                    nxt += 0.05
                    time.sleep(max(0.0, nxt - time.perf_counter()))
                self._sent_at = None  # no pose seen for this cycle: counted below as missing
                time.sleep(1.0)
                cycle += 1
        except BaseException as e:  # reported in the summary
            self.error = e
            try:
                self.ready.abort()
            except threading.BrokenBarrierError:
                pass


def drive_phase(url: str, server: psutil.Process, n: int, seconds: float, first_k: int) -> dict:
    """Connect n volunteers, let them settle, drive for ``seconds``, disconnect; the server's numbers."""
    rss_before = server.memory_info().rss
    ready = threading.Barrier(n + 1)
    go, stop = threading.Event(), threading.Event()
    vols = [Volunteer(url, first_k + k, ready, go, stop) for k in range(n)]
    t_connect = time.perf_counter()
    try:
        for v in vols:
            v.start()
        ready.wait(timeout=120)
        t_attached = time.perf_counter() - t_connect
        time.sleep(3.0)  # let connection set-up settle
        rss_attached = server.memory_info().rss
        server.cpu_percent(None)
        time.sleep(3.0)
        cpu_idle = server.cpu_percent(None)

        go.set()
        server.cpu_percent(None)
        cpu_samples = []
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            time.sleep(1.0)
            cpu_samples.append(server.cpu_percent(None))
        rss_driving = server.memory_info().rss
    finally:
        stop.set()
        for v in vols:
            v.join(timeout=10)
        for v in vols:
            v.client.close()
    lat = np.array([x for v in vols for x in v.latencies]) * 1000.0
    return {
        "errors": [f"{v.name}: {v.error!r}" for v in vols if v.error],
        "attach_s": t_attached,
        "cpu_driving": float(np.mean(cpu_samples)),
        "cpu_driving_max": float(np.max(cpu_samples)),
        "cpu_idle": cpu_idle,
        "rss_before": rss_before,
        "rss_attached": rss_attached,
        "rss_driving": rss_driving,
        "latencies": lat,
        "pose_rate": sum(v.poses for v in vols) / seconds / max(1, n),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clients", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=30.0,
                    help="how long everyone drives (the one-volunteer baseline drives as long)")
    ap.add_argument("--dataset", type=Path,
                    help="dataset folder to serve (default: the small test corridor; "
                         "static_scenarios for the bundled 324 x 257 px maps)")
    ap.add_argument("--json", help="also write the numbers to this file")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="ganrrt-bench-") as tmpdir:
        proc, url = start_server(Path(tmpdir), args.dataset)
        server = psutil.Process(proc.pid)
        try:
            time.sleep(2.0)
            # The baseline, on the same server in the same run: one volunteer alone.
            one = drive_phase(url, server, 1, args.seconds, first_k=0)
            time.sleep(2.0)  # let the baseline's disconnect finish
            many = drive_phase(url, server, args.clients, args.seconds, first_k=1)
        finally:
            proc.terminate()  # SIGTERM: the server saves drafts and exits
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()

    def median(lat):
        return float(np.median(lat)) if len(lat) else float("nan")

    lat, lat1 = many["latencies"], one["latencies"]
    # CPU above the connected-but-idle level, per volunteer driving
    per_driver = (many["cpu_driving"] - many["cpu_idle"]) / args.clients
    per_driver1 = one["cpu_driving"] - one["cpu_idle"]
    errors = one["errors"] + many["errors"]
    out = {
        "dataset": str(args.dataset or "test corridor (100 x 40 px)"),
        "clients": args.clients,
        "cpu_count": os.cpu_count(),
        "drive_seconds": args.seconds,
        "attach_all_s": round(many["attach_s"], 2),
        "server_cpu_driving_pct_of_one_core": round(many["cpu_driving"], 1),
        "server_cpu_driving_max_pct": round(many["cpu_driving_max"], 1),
        "server_cpu_idle_connected_pct": round(many["cpu_idle"], 1),
        "server_rss_empty_mb": round(one["rss_before"] / 2**20, 1),
        "server_rss_attached_mb": round(many["rss_attached"] / 2**20, 1),
        "server_rss_after_driving_mb": round(many["rss_driving"] / 2**20, 1),
        "rss_per_client_mb": round((many["rss_attached"] - many["rss_before"]) / 2**20 / args.clients, 2),
        "latency_samples": int(len(lat)),
        "latency_median_ms": round(median(lat), 1) if len(lat) else None,
        "latency_p95_ms": round(float(np.percentile(lat, 95)), 1) if len(lat) else None,
        "latency_max_ms": round(float(lat.max()), 1) if len(lat) else None,
        "pose_messages_per_client_per_s": round(many["pose_rate"], 1),
        "baseline_1_client_latency_median_ms": round(median(lat1), 1) if len(lat1) else None,
        "baseline_1_client_cpu_driving_pct": round(one["cpu_driving"], 1),
        "ratio_latency_median_vs_1_client": round(median(lat) / median(lat1), 2) if len(lat) and len(lat1) else None,
        "ratio_cpu_per_driver_vs_1_client": round(per_driver / per_driver1, 2) if per_driver1 > 0 else None,
        "errors": errors,
    }
    width = max(len(k) for k in out)
    for k, v in out.items():
        print(f"{k:<{width}}  {v}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 1 if errors or not len(lat) or not len(lat1) else 0


if __name__ == "__main__":
    sys.exit(main())
