"""A study's results: tables (plain text and markdown), charts (PNG) and a
long-format CSV, as ``ganrrt study-report`` writes them.

:func:`study_report` reads the study and its answers from the store, runs
:func:`app.study_stats.study_stats` and lays the results out:

* participants: started, finished, valid / invalid / undetermined (stage-2 rule);
* the Turing-like test: picks of each path with an exact 95% CI and a
  two-sided binomial test against chance (1/3); F_ac is the GAN-RRT* share;
* the Likert table in the layout of the paper's Table 3 (a row per
  planner, a column per scenario and the average), the Friedman test and
  the Holm-corrected pairwise Wilcoxon tests with r = Z / sqrt(N);
* ``likert_by_scenario.png`` (the paper's Fig. 12: mean rating per scenario
  and planner) and ``turing_picks.png`` (share picked per path, CI bars,
  the chance line);
* ``answers.csv``: one row per answer; a Likert answer (three ratings) is
  one row per rated path, so every row holds one value.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from app.markdown_guard import text as markdown_text
from app.palette import PANEL_CHART_POINTS, hex_colour, slant_tick_labels
from app.studies import TURING_ROLES, Study, alike_likert_paths, load_study
from app.study_stats import CHANCE, PLANNER_LABELS, StudyStats, picked_role, study_stats
from app.wording import count_of

CSV_COLUMNS = ["study", "participant", "valid", "completed", "stage", "trial", "question", "scenario", "shown_order",
               "position", "answer", "picked_planner", "rating_planner", "shown_at", "answered_at", "seconds",
               "times_shown", "first_shown_at", "seconds_since_first"]
"""``shown_at`` and ``seconds`` time the step from its last showing; a page reloaded on a step
shows it again (``times_shown`` > 1), and ``seconds_since_first`` then counts from the first
showing, the time away included (empty for answers stored before ganrrt recorded it; a showing
before a server restart counts since the store keeps them, migration 10, and was not counted by
answers stored before it)."""


@dataclass
class Report:
    study: Study
    stats: StudyStats
    participants_started: int
    participants_finished: int
    text: str
    markdown: str
    rows: list[dict]
    files: list[Path] = field(default_factory=list)

    def csv_text(self) -> str:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
        w.writeheader()
        for row in self.rows:
            w.writerow(row)
        return buf.getvalue()


# ------------------------------------------------------------------ formatting


def _f(x: float, digits: int = 2) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _p(p: float) -> str:
    if p is None or math.isnan(p):
        return "-"
    return "<0.001" if p < 0.001 else f"{p:.3f}"


def _pct(x: float) -> str:
    return "-" if math.isnan(x) else f"{100 * x:.2f}%"


def _table(header: list[str], rows: list[list[str]], markdown: bool) -> str:
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines)
    widths = [max(len(str(c)) for c in col) for col in zip(header, *rows)]
    fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
    return "\n".join([fmt.format(*header), fmt.format(*["-" * w for w in widths])] + [fmt.format(*r) for r in rows])


def _scale_note(study: Study) -> str:
    scale = study.questions.get("q6", {}).get("scale")
    if not scale:
        return ""
    return f"Ratings {scale[0][0]} ({scale[0][1]}) to {scale[-1][0]} ({scale[-1][1]})."


def _sections(study: Study, st: StudyStats, started: int, finished: int, markdown: bool,
              closed_at: float | None = None, withdrawn: int = 0, completed: frozenset[str] = frozenset(),
              alike: tuple[str, ...] = ()) -> str:
    h = (lambda s: f"## {s}") if markdown else (lambda s: f"{s}\n{'=' * len(s)}")
    out = []
    title = f"Study {study.code}: {markdown_text(study.name) if markdown else study.name}"
    out.append(f"# {title}" if markdown else f"{title}\n{'#' * len(title)}")
    cfg = study.config
    models = ", ".join(f"{p} = {m['ref']}" for p, m in cfg["models"].items() if m) or "none"
    out.append(f"Demonstrations: {cfg['demo_source']}; models: {models}; paths planned once with seed "
               f"{cfg['seed']} and {cfg['nodes']} nodes.")
    # to the minute, in UTC (the Studies tab's line says it in the server's zone; the CSV keeps _iso's
    # milliseconds)
    out.append(f"Closed to new participants since {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime(closed_at))}."
               if closed_at is not None
               else "Open to new participants (close it on the Studies tab or with `ganrrt study close`).")

    out.append(h("Participants"))
    out.append(_table(["", "count"], [
        ["started", str(started)], ["finished", str(finished)],
        *([["withdrew (answers deleted, not counted above)", str(withdrawn)]] if withdrawn else []),
        ["valid (stage-2 rule)", str(len(st.valid))], ["invalid", str(len(st.invalid))],
        ["undetermined (q2 or q4 unanswered)", str(len(st.undetermined))]], markdown))
    unfinished = sum(p not in completed for p in st.valid)
    out.append("Valid: answered 2a to question 2 and picked the RRT path in question 4, or answered 2b and "
               "picked the demonstration. Everything below counts valid participants only, "
               + (f"finished or not: {unfinished} of the {len(st.valid)} did not finish, and the answers they gave "
                  "count (a Likert block is the mean over the scenarios they rated; the CSV's `completed` "
                  "column tells them apart)." if unfinished else
                  "every one of whom finished." if st.valid else "and there are none yet."))
    if st.stage1:
        rows = []
        for q in ("q1", "q2", "q3"):
            for opt, n in st.stage1.get(q, {}).items():
                rows.append([f"{q}: {opt}", str(n)])
        out.append(_table(["stage 1 answer", "valid participants"], rows, markdown))

    out.append(h("Turing-like test (stage 3)"))
    tur = st.turing
    if not study.turing_scenarios:
        out.append("This study has no Turing-like stage.")
    elif tur.trials == 0:
        out.append("No Turing trials from valid participants yet.")
    else:
        rows = [[PLANNER_LABELS[r], str(tur.by_role[r].k), str(tur.by_role[r].n), _pct(tur.by_role[r].share),
                 f"{_pct(tur.by_role[r].ci_low)} - {_pct(tur.by_role[r].ci_high)}", _p(tur.by_role[r].p_value)]
                for r in ("gan-rrt*", "demo", "rrt")]
        out.append(_table(["path picked as human-driven", "k", "trials", "share", "95% CI (exact)",
                           "p vs 1/3 (two-sided)"], rows, markdown))
        out.append(f"F_ac (anthropomorphic confidence) = {_pct(tur.f_ac.share)} over {len(tur.participants)} "
                   f"valid participant(s) and {tur.trials} trial(s); chance is {_pct(CHANCE)}. Clopper-Pearson "
                   f"interval and exact binomial test, treating trials as independent.")
        rows = [[sid] + [str(c[r]) for r in TURING_ROLES] for sid, c in tur.per_scenario.items()]
        out.append(_table(["scenario"] + [PLANNER_LABELS[r] for r in TURING_ROLES], rows, markdown))
        rows = [[p] + [str(c[r]) for r in TURING_ROLES] for p, c in tur.per_participant.items()]
        out.append(_table(["participant"] + [PLANNER_LABELS[r] for r in TURING_ROLES], rows, markdown))

    out.append(h("Likert (stage 4), laid out as the paper's Table 3"))
    lt = st.likert
    if not study.likert_scenarios:
        out.append("This study has no Likert stage.")
    elif lt.n_participants == 0:
        out.append("No Likert answers from valid participants yet.")
    else:
        header = ["planner"] + [f"Scenario {i + 1}" for i in range(len(lt.scenarios))] + ["Average"]
        rows = [[PLANNER_LABELS[p]] + [_f(lt.means[s][p]) for s in lt.scenarios] + [_f(lt.overall[p])]
                for p in lt.planners]
        out.append(_table(header, rows, markdown))
        out.append("Scenarios: " + ", ".join(f"{i + 1} = {s} ({lt.counts[s]} rating(s))"
                                             for i, s in enumerate(lt.scenarios))
                   + f"; {lt.n_participants} valid participant(s). {_scale_note(study)}")
        if alike:  # a tie there is one path rated twice, not two planners rated alike
            out.append(f"Paths that look the same: {'; '.join(alike)}. Their ratings there compare one path with "
                       "itself.")
        fr = st.friedman
        if fr is None:
            out.append("Friedman test: needs at least 2 participants.")
        else:
            out.append(f"Friedman test over the three planners, one block per participant (mean rating over the "
                       f"scenarios): chi2({fr.k - 1}) = {_f(fr.statistic, 3)}, p = {_p(fr.p_value)}, N = {fr.n}, "
                       f"Kendall's W = {_f(fr.kendall_w, 3)}.")
        if st.pairs:
            rows = [[f"{PLANNER_LABELS[q.first]} vs {PLANNER_LABELS[q.second]}", str(q.n), str(q.n_nonzero),
                     _f(q.median_difference), _f(q.statistic, 1), _p(q.p_value), _p(q.p_holm), _f(q.z, 3),
                     _f(q.r, 3)] for q in st.pairs]
            out.append(_table(["pair", "N", "non-zero", "median diff (2nd - 1st)", "W", "p", "p (Holm)", "Z",
                               "r = Z/sqrt(N)"], rows, markdown))
            out.append("Wilcoxon signed-rank on per-participant means; zero differences dropped before ranking; "
                       "Z from the normal approximation (tie-corrected, no continuity correction), positive when "
                       "the second planner is rated higher; N counts participants.")
    return "\n\n".join(out) + "\n"


# ------------------------------------------------------------------ CSV rows


def _iso(t: float | None) -> str:
    if t is None:
        return ""
    return _dt.datetime.fromtimestamp(float(t), tz=_dt.UTC).isoformat(timespec="milliseconds")


def answer_rows(study: Study, answers, validity: dict, completed: set[str]) -> list[dict]:
    """The long-format rows: one per answer, one per rated path for Likert answers.

    ``question``: the number the participant's page showed ("Question 5 of 7"; the consent is
    0). ``trial`` names what was asked (``q5:SCENARIO`` is the Turing question about that
    scenario, asked once per room), so the two differ; both are given."""
    from app.studies import StudyError, participant_plan

    numbers: dict[str, dict[str, int]] = {}

    def question_of(pid: str, trial: str):
        if pid not in numbers:
            try:
                numbers[pid] = {st.trial: st.index for st in participant_plan(study, pid)}
            except StudyError:
                numbers[pid] = {}
        return numbers[pid].get(trial, "")

    rows = []
    for a in answers:
        scenario = a["trial"].split(":", 1)[1] if ":" in a["trial"] else (
            study.validity_scenario if a["stage"] == "stage2" else "")
        v = validity.get(a["participant"])
        base = {"study": study.code, "participant": a["participant"], "valid": "" if v is None else int(v),
                "completed": int(a["participant"] in completed), "stage": a["stage"], "trial": a["trial"],
                "question": question_of(a["participant"], a["trial"]), "scenario": scenario,
                "shown_order": "|".join(a["shown"]), "position": "", "answer": "",
                "picked_planner": "", "rating_planner": "", "shown_at": _iso(a["shown_at"]),
                "answered_at": _iso(a["answered_at"]),
                "seconds": "" if a["shown_at"] is None else round(a["answered_at"] - a["shown_at"], 3),
                "times_shown": "" if a.get("times_shown") is None else int(a["times_shown"]),
                "first_shown_at": _iso(a.get("first_shown_at")),
                "seconds_since_first": "" if a.get("first_shown_at") is None
                else round(a["answered_at"] - a["first_shown_at"], 3)}
        ans = a["answer"]
        if "ratings" in ans:
            for i, (role, r) in enumerate(zip(a["shown"], ans["ratings"])):
                rows.append(dict(base, position=i + 1, answer=r, rating_planner=role))
        elif "position" in ans:
            rows.append(dict(base, position=ans["position"], answer=ans["position"], picked_planner=picked_role(a)))
        elif "choice" in ans:
            rows.append(dict(base, answer=ans["choice"]))
        else:
            rows.append(dict(base, answer="yes" if ans.get("consent") else ""))
    return rows


# ------------------------------------------------------------------ charts


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


MEAN_MARK_PT = 5.0
"""Line width (points) of the mark a Likert chart draws across each bar at its mean."""


def plot_likert(st: StudyStats, out: Path, panel: bool = False) -> Path:
    """Fig. 12-like grouped bars: mean rating per scenario (its number in the table and its id)
    and planner, standing on the scale's 1. ``panel``: for the researcher page's narrow panel,
    the bars across (the scenarios one under the other) and the text larger.

    Error bars are one standard error: over the participants who rated the scenario for a
    scenario, over the per-participant means for the average; where fewer than two rated there is
    no spread to show, and the title says so rather than drawing a bar of nothing."""
    import matplotlib
    import numpy as np

    plt = _plt()
    lt = st.likert
    groups = [f"{i + 1}: {s}" for i, s in enumerate(lt.scenarios)] + ["Average"]
    series = []  # (planner, means, standard errors) over the groups
    for j, p in enumerate(lt.planners):
        means = [lt.means[s][p] for s in lt.scenarios] + [lt.overall[p]]
        per_participant = st.likert_blocks[:, j]
        ns = [lt.counts[s] for s in lt.scenarios] + [len(per_participant)]
        sds = [lt.sds[s][p] for s in lt.scenarios] + [
            float(np.std(per_participant, ddof=1)) if len(per_participant) > 1 else math.nan]
        series.append((p, means, [sd / math.sqrt(n) if n > 1 and not math.isnan(sd) else math.nan
                                  for sd, n in zip(sds, ns)]))
    spread_shown = any(math.isfinite(v) for _, _, se in series for v in se)
    width = 0.8 / len(lt.planners)
    with matplotlib.rc_context({"font.size": PANEL_CHART_POINTS if panel else 10.0}):
        if panel:
            fig, ax = plt.subplots(figsize=(5.5, 0.95 * len(groups) + 2.2))
            at = np.arange(len(groups))[::-1]  # the first scenario on top
        else:
            fig, ax = plt.subplots(figsize=(1.5 * len(groups) + 2, 4.2))
            at = np.arange(len(groups))
        for j, (p, means, se) in enumerate(series):
            offset = (j - (len(series) - 1) / 2) * width
            errors = [v if math.isfinite(v) else 0.0 for v in se]
            kw = dict(color=hex_colour(p), label=PLANNER_LABELS[p], capsize=2 if spread_shown else 0)
            # Each mean is also a thick mark across its bar, centred on it and drawn over the axis'
            # line: a mean of 1 is a bar of no height on the scale's 1, which showed nothing but its label.
            if panel:
                bars = ax.barh(at - offset, [m - 1.0 for m in means], width, left=1.0, xerr=errors, **kw)
                for b, m, e in zip(bars, means, errors):
                    if not math.isnan(m):
                        ax.vlines(m, b.get_y(), b.get_y() + b.get_height(), colors=kw["color"], linewidth=MEAN_MARK_PT,
                                  clip_on=False, zorder=3)
                        # beyond the error bar's whisker, which ran through the number
                        ax.text(m + e + 0.06, b.get_y() + b.get_height() / 2, f"{m:.2f}", va="center",
                                fontsize="small")
            else:
                bars = ax.bar(at + offset, [m - 1.0 for m in means], width, bottom=1.0, yerr=errors, **kw)
                for b, m in zip(bars, means):
                    if not math.isnan(m):
                        ax.hlines(m, b.get_x(), b.get_x() + b.get_width(), colors=kw["color"], linewidth=MEAN_MARK_PT,
                                  clip_on=False, zorder=3)
                        label_bar(ax, b, f"{m:.2f}", inside_from=0.9, pad=0.08, fontsize=7, rotation=90, base=1.0)
        scale_axis = ax.xaxis if panel else ax.yaxis
        (ax.set_yticks if panel else ax.set_xticks)(at, groups, fontsize="small" if panel else 8)
        (ax.set_xlim if panel else ax.set_ylim)(1.0, 5.75 if panel else 5.45)  # the scale is 1-5: bars stand on 1
        scale_axis.set_ticks(range(1, 6))
        scale_axis.set_label_text("mean rating (1-5)")
        n = lt.n_participants
        ax.set_title(f"Likert ratings, {n} valid participant{'s' if n != 1 else ''}"
                     + (" (± 1 s.e.)" if spread_shown else "\n(one rating each: no spread to show)"),
                     fontsize="medium")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.25 if panel else -0.14), fontsize="small",
                  ncol=len(lt.planners), frameon=False)
        ax.grid(axis="x" if panel else "y", alpha=0.3)
        fig.tight_layout()
        fig.savefig(out, dpi=110, bbox_inches="tight" if panel else None)  # the legend under the axis label
    plt.close(fig)
    return out


def label_bar(ax, bar, text: str, *, inside_from: float, pad: float, base: float = 0.0, **kw):
    """The bar's value written in white inside it, at its foot, or in black just above it when
    the bar is lower than ``inside_from`` (a 0% bar's white label stood on the white page).
    ``base``: where the bar stands."""
    inside = bar.get_height() >= inside_from
    y = base + (pad if inside else bar.get_height() + pad)
    return ax.text(bar.get_x() + bar.get_width() / 2, y, text, ha="center", va="bottom",
                   color="white" if inside else "black", **kw)


def plot_turing(st: StudyStats, out: Path, panel: bool = False) -> Path:
    """Share of Turing trials in which each path was picked as human-driven, exact 95% CIs, chance
    line. ``panel``: larger text, for the researcher page's narrow panel."""
    import matplotlib

    with matplotlib.rc_context({"font.size": PANEL_CHART_POINTS if panel else 10.0}):
        return _plot_turing(st, out, panel)


def _plot_turing(st: StudyStats, out: Path, panel: bool) -> Path:
    plt = _plt()
    tur = st.turing
    roles = ["gan-rrt*", "demo", "rrt"]
    shares = [100 * tur.by_role[r].share for r in roles]
    lo = [100 * (tur.by_role[r].share - tur.by_role[r].ci_low) for r in roles]
    hi = [100 * (tur.by_role[r].ci_high - tur.by_role[r].share) for r in roles]
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    bars = ax.bar([PLANNER_LABELS[r] for r in roles], shares, yerr=[lo, hi], capsize=4,
                  color=[hex_colour(r) for r in roles])
    if panel:  # "Demonstration" ran into its neighbours at this size
        slant_tick_labels(ax, 20)
    for b, s, h in zip(bars, shares, hi):
        # above the interval's top, as the evaluation's homotopy chart: at the bar's foot a wide
        # interval's whisker ran through the number (few participants, a QA pass)
        ax.text(b.get_x() + b.get_width() / 2, s + h + 1.5, f"{s:.1f}%", ha="center", va="bottom", fontsize="small")
    ax.axhline(100 * CHANCE, color="black", linestyle="--", linewidth=1, label="chance (1/3)")
    ax.set_ylim(0, max(106.0, max(s + h for s, h in zip(shares, hi)) + 16.0))  # room for the top's number
    ax.set_yticks(range(0, 101, 20))
    ax.set_ylabel("picked as driven by a person (%)")
    ax.set_title(f"Turing-like test: {count_of(tur.trials, 'trial')},\n"
                 f"{count_of(len(tur.participants), 'valid participant')}", fontsize="medium")
    # under the axis, not in the plot: a wide interval's whisker ran up through it (few participants)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.3 if panel else -0.22), fontsize="small", frameon=False)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110, bbox_inches="tight")  # the legend under the tick labels
    plt.close(fig)
    return out


# ------------------------------------------------------------------ the report


def study_report(store, study, out_dir=None, panel: bool = False) -> Report:
    """The study's results; with ``out_dir``, also writes report.md, answers.csv and the charts there
    (``panel``: drawn for the researcher page's narrow panel)."""
    study = load_study(store, study)
    answers = store.answers(study.id)
    parts = store.study_participants(study.id)
    completed = {p["participant"] for p in parts if p["completed_at"] is not None}
    st = study_stats(answers, turing_scenarios=study.turing_scenarios, likert_scenarios=study.likert_scenarios)
    started, finished = len(parts), len(completed)
    closed_at = store.study(study.id)["closed_at"]
    withdrawn = store.withdrawal_count(study.id)
    alike = tuple(alike_likert_paths(store, study))
    rep = Report(study=study, stats=st, participants_started=started, participants_finished=finished,
                 text=_sections(study, st, started, finished, markdown=False, closed_at=closed_at,
                                withdrawn=withdrawn, completed=frozenset(completed), alike=alike),
                 markdown=_sections(study, st, started, finished, markdown=True, closed_at=closed_at,
                                    withdrawn=withdrawn, completed=frozenset(completed), alike=alike),
                 rows=answer_rows(study, answers, st.validity, completed))
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        charts = []
        if st.likert.n_participants:
            charts.append(("Likert ratings by scenario", plot_likert(st, out / "likert_by_scenario.png", panel)))
        if st.turing.trials:
            charts.append(("Turing-like test: picked as driven by a person", plot_turing(st, out / "turing_picks.png",
                                                                                           panel)))
        # the report's file shows its charts (they lay beside it, named nowhere in it: a QA pass)
        shown = "".join(f"\n\n![{title}]({path.name})" for title, path in charts)
        (out / "report.md").write_text(rep.markdown + (f"\n\n## Charts{shown}\n" if charts else ""), encoding="utf-8")
        (out / "answers.csv").write_text(rep.csv_text(), encoding="utf-8")
        rep.files += [out / "report.md", out / "answers.csv", *(path for _, path in charts)]
    return rep
