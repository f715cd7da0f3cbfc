"""The benchmarks (bench/) run as documented and print their ratios against the baseline
measured in the same run. Each runs here in small, so a change that breaks one is seen in CI;
what they measure is for `scripts/bench` on a quiet machine, not asserted here."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NUMBER = r"\d+(\.\d+)?"


def bench(name: str, *args: str, timeout: float = 300) -> str:
    res = subprocess.run([sys.executable, str(ROOT / "bench" / f"{name}.py"), *args],
                         capture_output=True, text=True, cwd=ROOT, timeout=timeout)
    assert res.returncode == 0, f"bench/{name}.py exited {res.returncode}:\n{res.stdout}\n{res.stderr}"
    return res.stdout


def test_bench_script_refuses_an_unknown_benchmark_by_name():
    res = subprocess.run([str(ROOT / "scripts" / "bench"), "planer"], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2
    assert "'planer'" in res.stderr and "planner" in res.stderr


@pytest.mark.slow
def test_planner_bench_compares_with_ompl_and_checks_the_targets_only_at_their_budget():
    out = bench("planner", "--scenarios", "2", "--budgets", "300", "--knearest-budgets", "")
    rows = [line.split() for line in out.splitlines() if re.match(r"(path length|learned-like)\s+300\s", line)]
    assert [r[-1] for r in rows if "ompl-radius" in r], out  # OMPL's time over ours, one per objective
    assert all(re.fullmatch(NUMBER + "x", r[-1]) for r in rows if "ompl-radius" in r), out
    assert "targets at 5000 nodes: not checked (5000 is not among --budgets)" in out
    assert "FAIL" not in out


@pytest.mark.slow
def test_teleop_load_bench_measures_a_one_volunteer_baseline_in_the_same_run():
    out = bench("teleop_load", "--clients", "2", "--seconds", "3")
    values = dict(line.split(None, 1) for line in out.splitlines() if line.strip())
    assert values["errors"].strip() == "[]"
    for key in ("latency_median_ms", "baseline_1_client_latency_median_ms", "ratio_latency_median_vs_1_client"):
        assert re.fullmatch(NUMBER, values[key].strip()), (key, out)


@pytest.mark.slow
def test_scenario_memory_bench_measures_the_unbounded_baseline_in_the_same_run():
    out = bench("scenario_memory", "--copies", "2", "--epochs", "2", "--nodes", "300")
    assert "200 scenarios, 2 epochs" in out and "bound: 128 scenarios" in out, out
    for name in ("bounded", "unbounded (baseline)"):
        assert re.search(re.escape(name) + r"\s+peak RSS\s+" + NUMBER + " MB", out), out
    assert re.search(r"ratio bounded / unbounded: peak RSS " + NUMBER + ", time " + NUMBER
                     + r" \(epochs after the first: " + NUMBER + r"\)", out), out


@pytest.mark.slow
def test_training_bench_splits_the_time_and_gives_the_ratios():
    out = bench("training", "--epochs", "1", "--runs", "1", "--nodes", "300", "--workers", "1", "--no-baseline",
                timeout=600)
    assert re.search(r"gan-rtirl: 1 epochs, 100 plans", out), out
    assert re.search(r"planning \+ node collection in 1 worker process\(es\): " + NUMBER + " s wall", out)
    assert re.search(r"network updates: " + NUMBER + " s", out)
    assert re.search(r"ratio to the 600 s target: " + NUMBER + r" \(PASS\)", out)


@pytest.mark.slow
@pytest.mark.browser
def test_browser_frames_bench_gives_the_ratio_to_the_old_drawing():
    out = bench("browser_frames", "--people", "10", "--repeats", "1", "--settle", "1", "--clicks", "4", "--drain", "1")
    row = next(line for line in out.splitlines() if line.startswith("| 10 |"))
    assert re.search(r"\| " + NUMBER + r"x \|", row) or "| - |" in row, out
    assert re.search(r"\| \d+ of 4 \| \d+ of 4 \|$", row), out


@pytest.mark.slow
@pytest.mark.browser
def test_page_load_bench_times_the_volunteers_page_against_the_standard_material():
    out = bench("page_load", "--repeats", "1")
    assert re.search(r"\| baseline \(standard material\) \| " + NUMBER + r" s \| \d+ ms \|", out), out
    assert re.search(r"\| app \(toon3 material\) \| " + NUMBER + r" s \| \d+ ms \|", out), out
    assert re.search(r"baseline / app: " + NUMBER + r"x the wait, " + NUMBER + r"x the longest task", out), out
