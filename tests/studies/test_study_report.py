"""The study report: the paper's Table 3 means, charts and the long CSV."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pytest
from study_fixtures import run_participant
from support import on_savefig

from app.study_report import CSV_COLUMNS, study_report

# Scenario sums of 20 participants' ratings, one list entry per Likert scenario.
# The paper reports only the overall means (RRT* 3.36, NN-RRT* 3.6, GAN-RRT*
# 4.18, Table 3); its per-scenario values could not be found in any stored
# copy of the paper, so these per-scenario sums are chosen by us such that the
# overall means come out exactly at the paper's values (336, 360 and 418 of 100
# ratings). They are not the paper's per-scenario scores.
SCENARIO_SUMS = {
    "rrt*": [64, 70, 66, 68, 68],       # means 3.20 3.50 3.30 3.40 3.40 -> 3.36
    "nn-rrt*": [70, 74, 72, 70, 74],    # means 3.50 3.70 3.60 3.50 3.70 -> 3.60
    "gan-rrt*": [82, 86, 80, 84, 86],   # means 4.10 4.30 4.00 4.20 4.30 -> 4.18
}
N_PARTICIPANTS = 20


def spread(total: int, n: int, rng) -> list[int]:
    """n ratings in 1-5 with the given sum, not all equal."""
    r = [total // n + (i < total % n) for i in range(n)]
    for _ in range(3 * n):
        i, j = rng.integers(n, size=2)
        if i != j and r[i] < 5 and r[j] > 1:
            r[i] += 1
            r[j] -= 1
    assert sum(r) == total and all(1 <= v <= 5 for v in r)
    return r


@pytest.fixture
def table3_study(study_store):
    """20 valid participants rating the Likert scenarios as SCENARIO_SUMS says, 2 invalid ones
    rating the other way round, and one who stopped after stage 2."""
    store, study = study_store
    rng = np.random.default_rng(0)
    ratings = {p: [spread(s, N_PARTICIPANTS, rng) for s in sums] for p, sums in SCENARIO_SUMS.items()}
    index = {sid: k for k, sid in enumerate(study.likert_scenarios)}
    first_turing = study.turing_scenarios[0]
    for i in range(N_PARTICIPANTS):
        valid_pair = ("2b", "demo") if i % 2 else ("2a", "rrt")
        run_participant(
            store, study, f"v{i:02d}", q2=valid_pair[0], q4=valid_pair[1], complete=True,
            turing=lambda sid, i=i: "gan-rrt*" if (sid != first_turing or i < 10) else "demo",
            ratings=lambda sid, i=i: {p: ratings[p][index[sid]][i] for p in SCENARIO_SUMS})
    for pid in ("x1", "x2"):
        run_participant(store, study, pid, q2="2a", q4="demo", complete=True, turing=lambda sid: "rrt",
                        ratings=lambda sid: {"rrt*": 5, "nn-rrt*": 1, "gan-rrt*": 1})
    run_participant(store, study, "gone", until="q4")
    return store, study, ratings


def test_report_reproduces_the_papers_table_3_means(table3_study, tmp_path):
    store, study, _ = table3_study
    rep = study_report(store, study.code, out_dir=tmp_path / "out")
    lt = rep.stats.likert
    assert lt.n_participants == N_PARTICIPANTS
    assert lt.scenarios == study.likert_scenarios
    assert lt.overall == pytest.approx({"rrt*": 3.36, "nn-rrt*": 3.6, "gan-rrt*": 4.18}, abs=1e-12)
    for k, sid in enumerate(lt.scenarios):
        assert lt.means[sid] == pytest.approx({p: s[k] / N_PARTICIPANTS for p, s in SCENARIO_SUMS.items()})
        assert lt.counts[sid] == N_PARTICIPANTS
    assert "| RRT* | 3.20 | 3.50 | 3.30 | 3.40 | 3.40 | 3.36 |" in rep.markdown
    assert "| NN-RRT* | 3.50 | 3.70 | 3.60 | 3.50 | 3.70 | 3.60 |" in rep.markdown
    assert "| GAN-RRT* | 4.10 | 4.30 | 4.00 | 4.20 | 4.30 | 4.18 |" in rep.markdown
    assert "Friedman test" in rep.text and rep.stats.friedman.n == N_PARTICIPANTS
    assert [(q.first, q.second) for q in rep.stats.pairs][-1] == ("nn-rrt*", "gan-rrt*")


def test_report_counts_and_turing(table3_study):
    store, study, _ = table3_study
    rep = study_report(store, study)
    st = rep.stats
    assert (rep.participants_started, rep.participants_finished) == (N_PARTICIPANTS + 3, N_PARTICIPANTS + 2)
    assert sorted(st.invalid) == ["x1", "x2"] and len(st.valid) == N_PARTICIPANTS + 1  # "gone" answered q4
    trials = N_PARTICIPANTS * len(study.turing_scenarios)  # "gone" stopped before stage 3
    assert len(st.turing.participants) == N_PARTICIPANTS
    # every valid participant picks GAN-RRT* except ten in the first scenario
    assert (st.turing.f_ac.k, st.turing.f_ac.n) == (trials - 10, trials)
    assert st.turing.by_role["demo"].k == 10 and st.turing.by_role["rrt"].k == 0
    assert f"F_ac (anthropomorphic confidence) = {100 * (trials - 10) / trials:.2f}%" in rep.text
    # "gone" is valid and did not finish: the report says that such answers count (it did not)
    assert f"finished or not: 1 of the {N_PARTICIPANTS + 1} did not finish, and the answers they gave count" \
        in rep.markdown


def test_a_report_whose_valid_participants_all_finished_says_so(study_store):
    store, study = study_store
    run_participant(store, study, "v01", q2="2a", q4="rrt", complete=True, turing=lambda sid: "gan-rrt*",
                    ratings=lambda sid: {"rrt*": 3, "nn-rrt*": 4, "gan-rrt*": 5})
    assert "counts valid participants only, every one of whom finished." in study_report(store, study).markdown


def test_charts_and_long_csv(table3_study, tmp_path):
    store, study, ratings = table3_study
    out = tmp_path / "report"
    rep = study_report(store, study, out_dir=out)
    names = sorted(f.name for f in rep.files)
    assert names == ["answers.csv", "likert_by_scenario.png", "report.md", "turing_picks.png"]
    import matplotlib.image

    for png in ("likert_by_scenario.png", "turing_picks.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = matplotlib.image.imread(out / png)
        assert img.shape[0] > 200 and img.shape[1] > 300 and img.std() > 0.05
    # the report's file shows its charts (they lay beside it, named nowhere in it); the page's text stays as it was
    md = (out / "report.md").read_text()
    assert md.startswith(rep.markdown) and md.endswith(
        "## Charts\n\n![Likert ratings by scenario](likert_by_scenario.png)\n\n"
        "![Turing-like test: picked as driven by a person](turing_picks.png)\n")
    assert "## Charts" not in rep.markdown

    rows = list(csv.DictReader(io.StringIO((out / "answers.csv").read_text())))
    assert list(rows[0]) == CSV_COLUMNS
    per_full = 1 + 3 + 1 + len(study.turing_scenarios) + 3 * len(study.likert_scenarios)
    assert len(rows) == (N_PARTICIPANTS + 2) * per_full + 5
    assert {r["valid"] for r in rows if r["participant"] in ("x1", "x2")} == {"0"}
    assert {r["completed"] for r in rows if r["participant"] == "gone"} == {"0"}
    v03 = [r for r in rows if r["participant"] == "v03" and r["stage"] == "stage4"]
    assert len(v03) == 15
    for r in v03:
        k = study.likert_scenarios.index(r["scenario"])
        assert int(r["answer"]) == ratings[r["rating_planner"]][k][3]
        assert r["shown_order"].split("|")[int(r["position"]) - 1] == r["rating_planner"]
    picks = [r for r in rows if r["stage"] == "stage3" and r["participant"] == "x1"]
    assert {r["picked_planner"] for r in picks} == {"rrt"} and all(r["scenario"] for r in picks)
    from app.studies import participant_plan

    plan = participant_plan(study, "v03")  # the number the page showed, beside the trial's name
    assert {(r["trial"], int(r["question"])) for r in rows if r["participant"] == "v03"} == \
        {(st.trial, st.index) for st in plan}
    assert [r["question"] for r in rows if r["participant"] == "v03" and r["trial"] == "consent"] == ["0"]
    q4 = [r for r in rows if r["trial"] == "q4" and r["participant"] == "v01"][0]
    assert q4["picked_planner"] == "demo" and q4["scenario"] == study.validity_scenario
    assert all(1.5 < float(r["seconds"]) < 60 for r in rows)
    assert all(r["shown_at"] < r["answered_at"] for r in rows)


def test_a_bars_value_is_written_where_it_can_be_read():
    """A 0% bar's white label stood on the white page: a low bar's value goes above it, in black."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from app.study_report import label_bar

    fig, ax = plt.subplots()
    low, high = ax.bar(["rrt", "demo"], [0.0, 40.0])
    a, b = label_bar(ax, low, "0.0%", inside_from=8.0, pad=1.5), label_bar(ax, high, "40.0%", inside_from=8.0, pad=1.5)
    plt.close(fig)
    assert (a.get_color(), a.get_position()[1]) == ("black", 1.5)
    assert (b.get_color(), b.get_position()[1]) == ("white", 1.5)
    assert label_bar(ax, ax.bar(["x"], [5.0])[0], "5", inside_from=8.0, pad=1.5).get_position()[1] == 6.5


def test_report_of_a_study_without_answers(study_store, tmp_path):
    store, study = study_store
    rep = study_report(store, study.id, out_dir=tmp_path)
    assert "No Turing trials" in rep.text and "No Likert answers" in rep.text
    assert "counts valid participants only, and there are none yet." in rep.text
    assert sorted(f.name for f in rep.files) == ["answers.csv", "report.md"]
    assert rep.csv_text().strip() == ",".join(CSV_COLUMNS)


def test_a_study_name_reads_as_typed_in_the_report(study_store):
    """The page shows the report's markdown: a name with markdown in it made bold lines there."""
    from dataclasses import replace

    from app.study_report import _sections
    from app.study_stats import study_stats

    store, study = study_store
    named = replace(study, name="__pilot__ *2* & <b>")
    md = _sections(named, study_stats([]), 0, 0, markdown=True)
    assert md.splitlines()[0] == rf"# Study {study.code}: \_\_pilot\_\_ \*2\* &amp; <b>"
    assert _sections(named, study_stats([]), 0, 0, markdown=False).startswith(
        f"Study {study.code}: __pilot__ *2* & <b>\n")


def _likert_figure(store, study, tmp_path, monkeypatch, panel=False):
    seen = {}

    def look(fig, path, kw):
        if "likert" in Path(path).name:
            fig.canvas.draw()
            ax = fig.axes[0]
            seen.update(title=ax.get_title(), ylim=ax.get_ylim(), ticks=[t.get_text() for t in ax.get_xticklabels()],
                        xlim=ax.get_xlim(), yticks=[t.get_text() for t in ax.get_yticklabels()],
                        ytick_at=list(ax.get_yticks()),
                        text_x=sorted(t.get_position()[0] for t in ax.texts),
                        lefts={round(b.get_x(), 6) for b in ax.patches},
                        font=min(t.get_fontsize() for t in [*ax.get_yticklabels(), *ax.texts]),
                        bottoms={round(b.get_y(), 6) for b in ax.patches},
                        tops=sorted({round(b.get_y() + b.get_height(), 6) for b in ax.patches}),
                        caps=sum(len(c.lines[1]) for c in ax.containers if hasattr(c, "lines") and c.lines[1]))

    on_savefig(monkeypatch, look)
    study_report(store, study, out_dir=tmp_path / "report", panel=panel)
    return seen


def test_the_likert_chart_stands_on_the_scales_1_names_its_scenarios_and_shows_no_spread_of_one(
        study_store, tmp_path, monkeypatch):
    """With one valid participant the chart said "± 1 s.e." and drew caps of nothing; its axis
    began at 0 on a 1-5 scale, and its scenarios were "Scenario 1", named only in the report
    (a QA pass of the pictures)."""
    store, study = study_store
    run_participant(store, study, "v01", q2="2a", q4="rrt", complete=True, turing=lambda sid: "gan-rrt*",
                    ratings=lambda sid: {"rrt*": 2, "nn-rrt*": 4, "gan-rrt*": 5})
    seen = _likert_figure(store, study, tmp_path, monkeypatch)
    assert "no spread to show" in seen["title"] and "s.e." not in seen["title"]
    assert seen["caps"] == 0
    assert seen["ylim"][0] == 1.0 and seen["bottoms"] == {1.0} and seen["tops"] == [2.0, 4.0, 5.0]
    assert seen["ticks"] == [f"{i + 1}: {s}" for i, s in enumerate(study.likert_scenarios)] + ["Average"]

    run_participant(store, study, "v02", q2="2b", q4="demo", complete=True, turing=lambda sid: "demo",
                    ratings=lambda sid: {"rrt*": 3, "nn-rrt*": 3, "gan-rrt*": 4})
    seen = _likert_figure(store, study, tmp_path, monkeypatch)
    assert seen["title"].endswith("2 valid participants (± 1 s.e.)") and seen["caps"] > 0

    # the Studies tab shows it about 360 px wide: the bars across, one scenario under the other, larger text
    from app.palette import PANEL_CHART_POINTS

    seen = _likert_figure(store, study, tmp_path, monkeypatch, panel=True)
    assert seen["xlim"][0] == 1.0 and seen["lefts"] == {1.0}
    assert seen["yticks"] == [f"{i + 1}: {s}" for i, s in enumerate(study.likert_scenarios)] + ["Average"]
    assert seen["ytick_at"] == sorted(seen["ytick_at"], reverse=True)  # the first on top, "Average" at the foot
    assert seen["font"] >= 0.8 * PANEL_CHART_POINTS >= 12
    # each mean's number stands beyond its whisker (RRT*: mean 2.5, one s.e. 0.5), not on it
    assert seen["text_x"][0] > 3.0


def test_a_likert_mean_of_1_shows_as_a_mark_on_the_scales_1(study_store, tmp_path, monkeypatch):
    """A mean of 1 was a bar of no height standing on the scale's 1: nothing drawn but its label
    (the pictures' QA pass). Every mean is a mark across its bar in the planner's colour."""
    import cv2

    from app.palette import PLANNER_COLOURS

    store, study = study_store
    run_participant(store, study, "v01", q2="2a", q4="rrt", complete=True, turing=lambda sid: "gan-rrt*",
                    ratings=lambda sid: {"rrt*": 1, "nn-rrt*": 4, "gan-rrt*": 5})
    marks = {}

    def look(fig, path, kw):
        if "likert" in Path(path).name:
            fig.canvas.draw()
            ax = fig.axes[0]
            zoom = kw.get("dpi", fig.dpi) / fig.dpi
            height = fig.get_size_inches()[1] * kw.get("dpi", fig.dpi)
            # the rrt* bars: each bar of the planner's colour, its centre at the scale's 1
            rrt = np.array(PLANNER_COLOURS["rrt*"]) / 255.0
            for b in ax.patches:
                if np.allclose(b.get_facecolor()[:3], rrt, atol=0.01):
                    x, y = ax.transData.transform((b.get_x() + b.get_width() / 2, 1.0))
                    marks.setdefault(Path(path), []).append((int(round(x * zoom)), int(round(height - y * zoom))))

    on_savefig(monkeypatch, look)
    study_report(store, study, out_dir=tmp_path / "report")
    (path, at), = marks.items()
    assert len(at) == len(study.likert_scenarios) + 1  # every scenario and the average
    rgb = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB).astype(int)
    for u, v in at:
        window = rgb[v - 3:v + 1, u - 2:u + 3].reshape(-1, 3)  # just above the axis' line at 1
        near = np.abs(window - np.array(PLANNER_COLOURS["rrt*"])).sum(axis=1) < 60
        assert near.any(), f"no mark of RRT*'s colour at ({u}, {v}): {window.tolist()}"


def test_the_study_charts_show_every_word_whole_and_apart(study_store, tmp_path, monkeypatch):
    """The report's charts and the Studies tab's (``panel``): no title, name, number or legend
    entry off the picture or on another (the panel's are saved tight, growing to hold them)."""
    import os

    from support import chart_word_problems

    store, study = study_store
    for pid, rating in (("v01", 2), ("v02", 4)):
        run_participant(store, study, pid, q2="2a", q4="rrt", complete=True, turing=lambda sid: "gan-rrt*",
                        ratings=lambda sid, r=rating: {"rrt*": r, "nn-rrt*": 3, "gan-rrt*": 5})
    seen = {}

    def look(fig, path, kw):
        fig.set_dpi(kw.get("dpi", fig.dpi))
        seen[os.path.basename(path)] = chart_word_problems(fig, inside=kw.get("bbox_inches") != "tight")

    on_savefig(monkeypatch, look)
    for panel in (False, True):
        seen.clear()
        study_report(store, study, out_dir=tmp_path / f"report-{panel}", panel=panel)
        assert seen == {"likert_by_scenario.png": [], "turing_picks.png": []}, f"panel={panel}"


def test_the_turing_charts_numbers_and_legend_keep_off_the_intervals(study_store, tmp_path, monkeypatch):
    """With one participant the intervals are wide: a whisker ran through each number (written at
    the bar's foot) and up through the "chance" legend in the plot's corner (a QA pass). The
    numbers stand above their interval, the legend under the axis."""
    store, study = study_store
    run_participant(store, study, "v01", q2="2a", q4="rrt", complete=True, turing=lambda sid: "demo")
    seen = {}

    def look(fig, path, kw):
        if "turing" in Path(path).name:
            fig.canvas.draw()
            ax = fig.axes[0]
            renderer = fig.canvas.get_renderer()
            (bars,) = [c for c in ax.containers if hasattr(c, "lines")]
            upper = np.max([line.get_ydata() for line in bars.lines[1]], axis=0)  # each interval's top cap
            seen[kw.get("bbox_inches")] = dict(
                numbers=[(t.get_text(), t.get_position()[1]) for t in ax.texts],
                caps_top=list(upper),
                legend_in_plot=ax.get_legend().get_window_extent(renderer).overlaps(ax.get_window_extent(renderer)))

    on_savefig(monkeypatch, look)
    for panel in (False, True):
        study_report(store, study, out_dir=tmp_path / f"report-{panel}", panel=panel)
        (got,) = seen.values()
        seen.clear()
        assert not got["legend_in_plot"], f"panel={panel}"
        assert [text[-1] for text, _ in got["numbers"]] == ["%"] * 3
        assert all(y > top for (_, y), top in zip(got["numbers"], got["caps_top"])), got  # each above its interval
