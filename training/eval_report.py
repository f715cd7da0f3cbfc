"""What an evaluation (``training.evaluate``) is shown as: the markdown table, the CSVs, the bar
charts for print and for the researcher page, the overlay sheet, and the folder they go to."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from app.palette import PANEL_CHART_POINTS, PLANNER_COLOURS, bgr, slant_tick_labels
from app.wording import count_of
from planner.scenario import Scenario
from training.evaluate import METRIC_LABELS, METRICS, PERCENT_METRICS, EvalResult


def planner_label(res: EvalResult, planner: str, sep: str = " ") -> str:
    """The planner, and for a learned one the model it planned with: "gan-rrt* (gan-rtirl:3)"."""
    model = res.params.get("models", {}).get(planner)
    return f"{planner}{sep}({model})" if model else planner


FAILURE_WARN_SHARE = 0.1
"""A planner whose plans failed more often than this (per run) is named under the table."""


def failure_warning(res: EvalResult, share: float = FAILURE_WARN_SHARE) -> str | None:
    """What to say under the table when planners failed on more than ``share`` of the scenarios
    per run: their distances (dissimilarity, F_fd, ...) are over the plans that found a path, so
    a budget too small to find most paths can look better than one that finds them all; None if
    none did."""
    n = len(res.params.get("scenarios", [])) or 1
    bad = {p: row["failures"][0] for p, row in res.table.items() if row["failures"][0] > share * n}
    if not bad:
        return None
    return (f"Many plans failed (per run: {_per_run_counts(bad, n)}). A failed plan counts as a miss in the homotopy rate, but "
            "the distances (dissimilarity, F_fd and the rest) are over the plans that found a path, so they can "
            "look better than with every path found: raise the RRT node budget.")


NO_VALUE = "-"
"""A table cell with no value: every plan of the planner failed (no path to measure), or, for the
closest approach, no scenario had people."""


def format_table(res: EvalResult, metrics=METRICS) -> str:
    """A Markdown table: one row per planner (and its model), mean ± std over runs."""
    head = "| planner | " + " | ".join(METRIC_LABELS[m] for m in metrics) + " |"
    sep = "|---|" + "---|" * len(metrics)
    lines = [head, sep]
    for p, row in res.table.items():
        cells = []
        for m in metrics:
            mean, std = row[m]
            if m == "failures":  # "2 of 25": a count per run of the scenarios (A* runs once)
                cells.append(f"{round(mean, 1):g} of {len(res.params['scenarios'])}")
            elif m == "time_s":
                cells.append(f"{mean * 1000:.1f} ms")
            elif not math.isfinite(mean):
                cells.append(NO_VALUE)
            elif m in PERCENT_METRICS:
                cells.append(f"{100 * mean:.1f}% ± {100 * std:.1f}")
            else:
                cells.append(f"{mean:.3f} ± {std:.3f}")
        lines.append(f"| {planner_label(res, p)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_csv(res: EvalResult, path: Path) -> None:
    with open(path, "w", newline="") as fh:
        fh.write(table_csv(res))


def table_csv(res: EvalResult) -> str:
    """The table as CSV: one row per planner, every metric's mean and sd over runs."""
    fh = io.StringIO(newline="")
    w = csv.writer(fh)
    w.writerow(["planner", "model"] + [f"{m}_{s}" for m in METRICS for s in ("mean", "std")])
    models = res.params.get("models", {})
    for p, row in res.table.items():
        w.writerow([p, models.get(p, "")] + [f"{v:.6g}" for m in METRICS for v in row[m]])
    return fh.getvalue()


def write_per_scenario_csv(res: EvalResult, path: Path) -> None:
    with open(path, "w", newline="") as fh:
        fh.write(per_scenario_csv(res))


def per_scenario_csv(res: EvalResult) -> str:
    """One row per planner, scenario and planning run: what the table's means are over."""
    keys = ["planner", "scenario", "run", "ok", "homotopy", "search_miss", "dissimilarity", "mean_separation", "feature_abs_diff",
            "length", "min_ped_distance", "intimate_share", "personal_share", "time_s", "error"]
    fh = io.StringIO(newline="")
    w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
    w.writeheader()
    for row in res.per_scenario:
        w.writerow(row)
    return fh.getvalue()


def _rgb(p):
    return tuple(v / 255 for v in PLANNER_COLOURS.get(p, (0, 0, 0)))


CHART_YLABELS = {
    "dissimilarity": "m² per 0.1 m step",
    "feature_difference": "mean |difference| per feature",
}


def failed_per_run(res: EvalResult) -> dict[str, float]:
    """Each planner's failed plans per run (a mean over runs) where any failed."""
    return {p: row["failures"][0] for p, row in res.table.items() if row.get("failures", (0.0,))[0] > 0}


def failure_caption(res: EvalResult) -> str:
    """What a chart says under it about failed plans ("" when none failed)."""
    failed = failed_per_run(res)
    if not failed:
        return ""
    n = len(res.params.get("scenarios", [])) or 1
    return "failed plans per run (each a miss in the homotopy rate): " + _per_run_counts(failed, n)


def _chart_caption(caption: str, narrow: bool) -> str:
    """``caption`` as a chart wraps it: each count kept whole (wrapped at any space, "rrt 2" ended
    a line and "of 25" began the next), and for a ``narrow`` chart the counts on a line of their own."""
    head, sep, counts = caption.partition(": ")
    if not sep:
        return caption
    return head + (":\n" if narrow else ": ") + ", ".join(c.replace(" ", "\u00a0") for c in counts.split(", "))


def _per_run_counts(failed: dict[str, float], n: int) -> str:
    """"rrt 21 of 25, rrt* 2 of 25": failed plans per run of ``n`` scenarios, as the table counts them."""
    return ", ".join(f"{p} {round(f, 1):g} of {n}" for p, f in failed.items())


PRINT_DPI = 200
"""Resolution of ganrrt eval's charts (figures for a paper; the panel's are drawn at 110)."""


def evaluations_folder(db) -> Path:
    """Where a database's evaluations keep their files: ``<db>-evaluations/`` beside it
    (``ganrrt eval``'s ``eval-<id>`` folders, the Evaluation tab's runs and logs), as its
    training runs keep theirs in ``<db>-training/``."""
    from storage.store import folder_beside

    return folder_beside(Path(db).resolve(), "evaluations")


ONE_RUN_NOTE = "One planning run: no spread is measured (the ± 0 says nothing)."


def spread_note(res: EvalResult) -> str:
    """What a table's ± means here: ONE_RUN_NOTE for one planning run (the Evaluation tab said so,
    ``ganrrt eval``'s printed table and table.md did not), else the spread's source."""
    return ONE_RUN_NOTE if int(res.params.get("runs", 0)) == 1 else "Mean ± sd over the runs."


def write_tables_and_charts(res: EvalResult, folder: Path) -> list[str]:
    """Write ``ganrrt eval``'s files that the stored result alone makes (the tables and the two
    charts, for print; the overlay sheet needs the planned paths, which are not stored) into
    ``folder``; their names. The command writes them so, and the Evaluation tab's download makes
    them again for an evaluation whose folder is elsewhere or gone."""
    write_csv(res, folder / "table.csv")
    write_per_scenario_csv(res, folder / "per_scenario.csv")
    (folder / "table.md").write_text(format_table(res) + "\n\n" + spread_note(res) + "\n")
    return ["table.csv", "per_scenario.csv", "table.md", *(c.name for c in plot_bars(res, folder))]


def plot_bars(res: EvalResult, out_dir: Path, stacked: bool = False) -> list[Path]:
    """Fig. 7-like bars (dissimilarity, feature difference) and the homotopy rate, written as
    ``dissimilarity_feature_difference.png`` and ``homotopy_rate.png``. ``stacked``: for a narrow
    column (the researcher page's panel, about 360 px wide): the two metrics one above the other,
    the bars across (the planners' names beside them: slanted under the bars they ran into each
    other and left the homotopy rate's plot 85 px high) and the text half as large again (shown
    there, 10-point text came out 6-7 px high)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    with matplotlib.rc_context({"font.size": PANEL_CHART_POINTS if stacked else 10.0}):
        for make, name in ((lambda: distance_figure(res, stacked), "dissimilarity_feature_difference.png"),
                           (lambda: homotopy_figure(res, stacked), "homotopy_rate.png")):
            fig = make()
            files.append(out_dir / name)
            # the panel's at the size it is shown; ganrrt eval's sharp enough for print
            fig.savefig(files[-1], dpi=110 if stacked else PRINT_DPI)
            plt.close(fig)
    return files



def _no_path_marks(ax, bars, planners, which, across: bool = False) -> None:
    """ "no path" on the place of each planner in ``which``, a little off the axis (``across``:
    bars drawn across, the planners one under the other)."""
    from matplotlib.transforms import blended_transform_factory

    for b, p in zip(bars, planners):
        if p not in which:
            continue
        if across:  # x in the axes, y in data
            ax.text(0.03, b.get_y() + b.get_height() / 2, "no path", ha="left", va="center", fontsize="small",
                    transform=blended_transform_factory(ax.transAxes, ax.transData), color="#444444")
        else:  # x in data, y in the axes
            ax.text(b.get_x() + b.get_width() / 2, 0.03, "no path", ha="center", va="bottom", fontsize="small",
                    rotation=90, transform=blended_transform_factory(ax.transData, ax.transAxes), color="#444444")


def _bars(ax, planners, labels, values, errors, across: bool, caps: bool = True):
    """One bar per planner in its colour, with its error bar: up from the axis, or (``across``)
    from the left, the first planner on top and its label beside it, where a long label (a
    learned planner's model) needs no slant. ``caps``: error bars' caps (none where one run
    measured no spread: they were drawn as ticks of nothing)."""
    colours = [_rgb(p) for p in planners]
    capsize = 3 if caps else 0
    if across:
        at = np.arange(len(planners))[::-1]
        bars = ax.barh(at, values, xerr=errors, capsize=capsize, color=colours)
        ax.set_yticks(at, labels)
        return bars
    bars = ax.bar(labels, values, yerr=errors, capsize=capsize, color=colours)
    slant_tick_labels(ax, 45)  # a model's name under a learned planner's
    return bars


def _beside(ax, b, value: float, text: str, across: bool, **kw) -> None:
    """``text`` just past the end of bar ``b`` (at ``value``: its error bar's end)."""
    if across:
        pad = 0.015 * ax.get_xlim()[1]
        ax.text(value + pad, b.get_y() + b.get_height() / 2, text, ha="left", va="center", **kw)
    else:
        pad = 0.015 * ax.get_ylim()[1]
        ax.text(b.get_x() + b.get_width() / 2, value + pad, text, ha="center", va="bottom", **kw)


def distance_figure(res: EvalResult, stacked: bool = False):
    """Dissimilarity and F_fd per planner (mean ± sd over runs), over the plans that found a
    path; a planner with none has "no path" in its place, and the bar of one whose plans failed in
    part is hatched with how many found a path on it ("1 of 25": it looked like a bar of 25).
    ``stacked``: for the researcher page's narrow panel, the two charts one above the other and
    their bars across."""
    import matplotlib.pyplot as plt

    planners = list(res.table)
    ticks = [planner_label(res, p, sep="\n") for p in planners]  # a learned planner's model under its name
    n, runs = len(res.params["scenarios"]), int(res.params["runs"])
    caption = _chart_caption(failure_caption(res), stacked)
    partly = {p: f for p, f in failed_per_run(res).items() if f < n}
    fig, axes = plt.subplots(*((2, 1) if stacked else (1, 2)),
                             figsize=(5.5, 2 * (0.62 * len(planners) + 1.3) + 1.6) if stacked else (9, 3.8))
    for ax, m in zip(axes, ("dissimilarity", "feature_difference")):
        means = [res.table[p][m][0] for p in planners]
        stds = [res.table[p][m][1] for p in planners]
        # a planner with no path has no value: drawn as an empty place with its tick, and said
        # (NaN bars took their ticks with them: with every plan failed only the first showed)
        bars = _bars(ax, planners, ticks, np.nan_to_num(means), np.nan_to_num(stds), stacked, caps=runs > 1)
        _no_path_marks(ax, bars, planners, {p for p, v in zip(planners, means) if not math.isfinite(v)}, stacked)
        ends = [v + (s if math.isfinite(s) else 0.0) for v, s in zip(means, stds) if math.isfinite(v)]
        if ends:  # room past the longest error bar for its value (and "1 of 25")
            (ax.set_xlim if stacked else ax.set_ylim)(0.0, max(ends) * (1.55 if stacked else 1.25) or 1.0)
        for b, p, v, s in zip(bars, planners, means, stds):
            if not math.isfinite(v):
                continue
            # each bar's value past it (only the "1 of 25" was written, the values nowhere)
            label = f"{v:.3g}"
            if p in partly:
                b.set_hatch("//")
                b.set_edgecolor("white")
                label += f"\n({round(n - partly[p], 1):g} of {n})"
            _beside(ax, b, v + (s if math.isfinite(s) else 0.0), label, stacked, fontsize="small")
        ax.set_title(METRIC_LABELS[m])
        (ax.set_xlabel if stacked else ax.set_ylabel)(CHART_YLABELS[m])
        ax.grid(axis="x" if stacked else "y", alpha=0.3)
    fig.suptitle(f"{count_of(n, 'scenario')}, {count_of(runs, 'run')}" + ("\n" if stacked else " ")
                 + ("(one run: no spread)" if runs == 1 else "(mean ± sd over runs)")
                 # (the hatching was said nowhere: a QA pass)
                 + (("\n" if stacked else "; ") + "over the plans that found a path" + ("\n" if stacked else " ")
                    + "(hatched: not every plan did)" if caption else ""))
    if caption:
        fig.text(0.5, 0.005, caption, ha="center", va="bottom", fontsize="small", color="#444444", wrap=True)
    fig.tight_layout(rect=(0, (0.05 if stacked else 0.035) if caption else 0, 1, 1))
    return fig


def homotopy_figure(res: EvalResult, stacked: bool = False):
    """The homotopy rate per planner (mean ± sd over runs), its value past each bar. A planner
    whose every plan failed has "no path" in its place (its 0% is not a measurement of its
    paths); where some failed, a line under the chart says how many (a failed plan counts as a
    miss). ``stacked``: for the researcher page's narrow panel, the bars across."""
    import matplotlib.pyplot as plt

    planners = list(res.table)
    ticks = [planner_label(res, p, sep="\n") for p in planners]
    n, runs = len(res.params["scenarios"]), int(res.params["runs"])
    none_found = {p for p, f in failed_per_run(res).items() if f >= n}
    caption = _chart_caption(failure_caption(res), stacked)
    fig, ax = plt.subplots(figsize=(5.5, 0.62 * len(planners) + 2.8) if stacked else (5.5, 3.9))
    means = [100 * res.table[p]["homotopy_rate"][0] for p in planners]
    stds = [100 * res.table[p]["homotopy_rate"][1] for p in planners]
    bars = _bars(ax, planners, ticks, [0.0 if p in none_found else v for p, v in zip(planners, means)],
                 [0.0 if p in none_found else s for p, s in zip(planners, stds)], stacked, caps=runs > 1)
    (ax.set_xlim if stacked else ax.set_ylim)(0, max(110.0, max(v + s for v, s in zip(means, stds)) + 9.0)
                                              + (14.0 if stacked else 0.0))  # across: room for "100%"
    for b, p, v, s in zip(bars, planners, means, stds):
        if p not in none_found:  # the label past the error bar, not across it
            _beside(ax, b, v + s, f"{v:.0f}%", stacked, fontsize="small")
    _no_path_marks(ax, bars, planners, none_found, stacked)
    (ax.set_xticks if stacked else ax.set_yticks)(range(0, 101, 20))
    (ax.set_xlabel if stacked else ax.set_ylabel)("homotopy rate (%)")
    title = f"same homotopy class as the demonstration\n{count_of(n, 'scenario')}, {count_of(runs, 'run')}"
    if stacked:  # over the whole width, the labels' too: over the axes alone it ran off the picture
        fig.suptitle(title, fontsize="medium")
    else:
        ax.set_title(title, fontsize="medium")
    ax.grid(axis="x" if stacked else "y", alpha=0.3)
    if caption:
        fig.text(0.5, 0.005, caption, ha="center", va="bottom", fontsize="small", color="#444444", wrap=True)
    fig.tight_layout(rect=(0, (0.1 if stacked else 0.05) if caption else 0, 1, 1))
    return fig


def overlay_sheet(res: EvalResult, scenarios: list[Scenario], demos: dict, out: Path, columns: int = 3,
                  limit: int = 12) -> Path:
    """Fig. 8-like sheet: each planner's first-run path and the demonstrations on the map."""
    import cv2

    from app.render import caption_strip, render_scenario, save_png

    tiles = []
    for scn in scenarios[:limit]:
        paths = [(p, res.paths[(p, scn.id, 0)], bgr(p))
                 for p in res.table if (p, scn.id, 0) in res.paths]
        missing = [(p, bgr(p)) for p in res.table if (p, scn.id, 0) not in res.paths]
        tiles.append(render_scenario(scn, demos=demos.get(scn.id, []), paths=paths, scale=2, missing=missing))
    h = max(t.shape[0] for t in tiles)
    w = max(t.shape[1] for t in tiles)
    tiles = [cv2.copyMakeBorder(t, 0, h - t.shape[0], 0, w - t.shape[1], cv2.BORDER_CONSTANT, value=(255, 255, 255))
             for t in tiles]
    columns = max(1, min(columns, len(tiles)))  # two scenarios: two columns, not a blank third
    while len(tiles) % columns:
        tiles.append(np.full_like(tiles[0], 255))
    rows = [np.hstack(tiles[i:i + columns]) for i in range(0, len(tiles), columns)]
    shown, n = min(limit, len(scenarios)), len(scenarios)
    title = (f"Each planner's path of its first planning run (seed {res.params.get('seed', '?')}, "
             f"{res.params.get('nodes', '?')} RRT nodes) and the demonstrations; "
             + (f"the first {shown} of {n} scenarios" if shown < n else count_of(n, "scenario"))
             + ". A planner that found no path is named in the legend.")
    return save_png(np.vstack([caption_strip(title, rows[0].shape[1]), *rows]), out)
