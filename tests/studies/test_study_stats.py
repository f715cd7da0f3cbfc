"""The study statistics on hand-made answer sets and on data with known
results, checked against scipy and against the formulas by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from app.study_stats import (
    binomial_share,
    friedman,
    holm,
    likert_ratings,
    likert_table,
    paired_differences,
    participant_means,
    signed_rank_z,
    study_stats,
    turing,
    validity,
    wilcoxon_pairs,
)


def row(p, stage, trial, answer, shown):
    return {"participant": p, "stage": stage, "trial": trial, "answer": answer, "shown": list(shown),
            "shown_at": None, "answered_at": 0.0}


def screening(p, q2, picked, order=("demo", "rrt")):
    return [row(p, "stage1", "q2", {"choice": q2}, ("2a", "2b")),
            row(p, "stage2", "q4", {"position": list(order).index(picked) + 1}, order)]


def pick(p, sid, picked, order):
    return row(p, "stage3", f"q5:{sid}", {"position": list(order).index(picked) + 1}, order)


def rate(p, sid, ratings: dict, order=("rrt*", "nn-rrt*", "gan-rrt*")):
    return row(p, "stage4", f"q6:{sid}", {"ratings": [ratings[r] for r in order]}, order)


def test_validity_rule():
    answers = (screening("A", "2a", "rrt") + screening("B", "2b", "demo", order=("rrt", "demo"))
               + screening("C", "2a", "demo") + screening("D", "2b", "rrt", order=("rrt", "demo"))
               + screening("E", "2b", "demo")[:1] + screening("F", "2a", "rrt")[1:])
    assert validity(answers) == {"A": True, "B": True, "C": False, "D": False, "E": None, "F": None}


def test_f_ac_counts_valid_participants_only():
    o1, o2, o3 = ("demo", "rrt", "gan-rrt*"), ("gan-rrt*", "demo", "rrt"), ("rrt", "gan-rrt*", "demo")
    answers = screening("A", "2a", "rrt") + screening("B", "2b", "demo") + screening("C", "2a", "demo")
    answers += [pick("A", "s1", "gan-rrt*", o1), pick("A", "s2", "gan-rrt*", o2), pick("A", "s3", "demo", o3),
                pick("A", "s4", "rrt", o1)]
    answers += [pick("B", "s1", "gan-rrt*", o2), pick("B", "s2", "gan-rrt*", o3), pick("B", "s3", "gan-rrt*", o1),
                pick("B", "s4", "demo", o2)]
    answers += [pick("C", s, "rrt", o3) for s in ("s1", "s2", "s3", "s4")]  # invalid: left out
    st = study_stats(answers)
    assert st.valid == ["A", "B"] and st.invalid == ["C"]
    tur = st.turing
    assert tur.trials == 8
    assert (tur.f_ac.k, tur.f_ac.n, tur.f_ac.share) == (5, 8, 0.625)
    assert (tur.by_role["demo"].k, tur.by_role["rrt"].k) == (2, 1)
    assert tur.per_scenario["s3"] == {"demo": 1, "rrt": 0, "gan-rrt*": 1}
    assert tur.per_participant["A"] == {"demo": 1, "rrt": 1, "gan-rrt*": 2}
    ref = stats.binomtest(5, 8, 1 / 3)
    assert tur.f_ac.p_value == pytest.approx(ref.pvalue) and tur.f_ac.alternative == "two-sided"
    # Clopper-Pearson from the beta quantiles, by hand
    assert tur.f_ac.ci_low == pytest.approx(stats.beta.ppf(0.025, 5, 4))
    assert tur.f_ac.ci_high == pytest.approx(stats.beta.ppf(0.975, 6, 3))


def test_f_ac_of_the_paper():
    """80.77% = 210 of 260 trials: 26 valid participants in 10 scenarios."""
    order = ("rrt", "demo", "gan-rrt*")
    answers = []
    k = 0
    for i in range(26):
        p = f"p{i}"
        answers += screening(p, "2b", "demo")
        for s in range(10):
            picked = "gan-rrt*" if k < 210 else ("demo" if k % 2 else "rrt")
            answers.append(pick(p, f"s{s}", picked, order))
            k += 1
    f_ac = turing(answers, [f"p{i}" for i in range(26)]).f_ac
    assert round(100 * f_ac.share, 2) == 80.77
    assert f_ac.ci_low > 1 / 3 and f_ac.p_value < 1e-40
    assert f_ac.p_value == pytest.approx(stats.binomtest(210, 260, 1 / 3).pvalue)


def test_binomial_share_without_trials():
    s = binomial_share("gan-rrt*", 0, 0)
    assert s.n == 0 and math.isnan(s.share) and math.isnan(s.p_value)


def test_friedman_by_hand_and_against_scipy():
    # no ties: rank sums 5, 10, 9 -> chi2 = 12 / (4*3*4) * 206 - 3*4*4 = 3.5
    blocks = np.array([[1, 2, 3], [2, 3, 1], [1, 3, 2], [1, 2, 3]], dtype=float)
    fr = friedman(blocks)
    assert fr.statistic == pytest.approx(3.5) and fr.p_value == pytest.approx(math.exp(-1.75))
    assert fr.kendall_w == pytest.approx(3.5 / (4 * 2)) and (fr.n, fr.k) == (4, 3)
    rng = np.random.default_rng(4)
    blocks = rng.integers(1, 6, size=(20, 3)).astype(float)  # with ties
    ref = stats.friedmanchisquare(*blocks.T)
    fr = friedman(blocks)
    assert fr.statistic == pytest.approx(ref.statistic) and fr.p_value == pytest.approx(ref.pvalue)
    assert friedman(blocks[:1]) is None
    assert friedman(np.full((5, 3), 4.0)).p_value == 1.0


def test_wilcoxon_on_the_scipy_documentation_example():
    """d from scipy's docs: T = 24, exact p = 0.0413; by hand W+ = 96, Z = (96 - 60) / sqrt(310)."""
    d = np.array([6, 8, 14, 16, 23, 24, 28, 29, 41, -48, 49, 56, 60, -67, 75], dtype=float)
    (pair,) = wilcoxon_pairs(np.c_[np.zeros_like(d), d], planners=("a", "b"))
    assert pair.statistic == 24 and pair.p_value == pytest.approx(0.04126, abs=1e-5)
    assert pair.p_holm == pair.p_value
    assert pair.z == pytest.approx(36 / math.sqrt(310))
    assert pair.r == pytest.approx(pair.z / math.sqrt(15)) and pair.n == 15 and pair.n_nonzero == 15


def test_signed_rank_z_matches_scipy_with_ties_and_zeros():
    rng = np.random.default_rng(11)
    for _ in range(20):
        a = rng.integers(1, 6, size=25).astype(float)
        b = np.clip(a + rng.integers(-2, 3, size=25), 1, 5)
        z, n = signed_rank_z(a, b)
        ref = stats.wilcoxon(b, a, zero_method="wilcox", correction=False, method="asymptotic")
        assert n == int(np.count_nonzero(b - a))
        assert abs(z) == pytest.approx(abs(ref.zstatistic))
        d = (b - a)[b != a]
        ranks = stats.rankdata(np.abs(d))
        assert np.sign(z) == np.sign(ranks[d > 0].sum() - ranks[d < 0].sum())  # Z > 0: b rated higher
    assert signed_rank_z([1, 2], [1, 2]) == (0.0, 0)



def test_differences_equal_as_fractions_are_ties():
    """Per-participant means of three ratings: +1/3 and -1/3 (3,3,3 -> 3,3,4 and
    4,4,3 -> 3,3,4) tie in |difference| although their floats differ in the last
    bit; the test must see the tie (midranks), as it does on the integer sums
    (the signed-rank test is scale-free). Before: W = 1, p = 0.125 (sums: 1.5, 0.1875)."""
    rated = {"A": ([3, 3, 3], [3, 3, 4]), "B": ([4, 4, 3], [3, 3, 4]), "C": ([2, 2, 2], [3, 3, 3]),
             "D": ([3, 3, 3], [4, 4, 4]), "E": ([1, 1, 1], [3, 3, 3])}
    means = np.array([[np.mean(a), np.mean(b), 3.0] for a, b in rated.values()])
    sums = np.array([[sum(a), sum(b), 9.0] for a, b in rated.values()])
    assert abs(means[0, 1] - means[0, 0]) != abs(means[1, 1] - means[1, 0])  # the float trap is real
    on_means = wilcoxon_pairs(means, planners=("a", "b", "c"))[0]
    on_sums = wilcoxon_pairs(sums, planners=("a", "b", "c"))[0]
    assert on_means.statistic == on_sums.statistic == 1.5
    assert on_means.p_value == pytest.approx(on_sums.p_value) and on_means.p_value == pytest.approx(0.1875)
    assert on_means.z == pytest.approx(on_sums.z)
    # and Z's tie term: |d| = 1/3, 1/3, 1, 1, 2 -> ranks 1.5 1.5 3.5 3.5 5, W+ = 13.5
    assert on_means.z == pytest.approx((13.5 - 7.5) / math.sqrt(55 / 4 - 12 / 48))
    assert 10 / 3 - 14 / 3 != 3.0 - 13 / 3  # the reporter's example, in floats
    assert paired_differences([14 / 3], [10 / 3])[0] == paired_differences([13 / 3], [3.0])[0] == -4 / 3

def test_pairs_zero_differences_and_direction():
    blocks = np.array([[3, 4, 5], [3, 4, 5], [2, 2, 4], [3, 5, 5], [1, 3, 4], [2, 3, 3]], dtype=float)
    pairs = wilcoxon_pairs(blocks)
    assert [(q.first, q.second) for q in pairs] == [("rrt*", "nn-rrt*"), ("rrt*", "gan-rrt*"),
                                                     ("nn-rrt*", "gan-rrt*")]
    assert all(q.z > 0 for q in pairs)  # the second planner is rated higher in each pair
    assert pairs[0].n == 6 and pairs[0].n_nonzero == 5  # one zero difference dropped, N still counts it
    raw = [stats.wilcoxon(blocks[:, j], blocks[:, i], zero_method="wilcox").pvalue
           for i, j in ((0, 1), (0, 2), (1, 2))]
    assert [q.p_value for q in pairs] == pytest.approx(raw)
    assert [q.p_holm for q in pairs] == pytest.approx(holm(raw))
    same = wilcoxon_pairs(np.full((4, 3), 3.0))
    assert all(q.p_value == 1.0 and q.z == 0.0 for q in same)


def test_holm_by_hand():
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, 0.01, 0.9]) == pytest.approx([1.0, 0.03, 1.0])
    out = holm([0.02, float("nan"), 0.04])
    assert out[0] == pytest.approx(0.04) and math.isnan(out[1]) and out[2] == pytest.approx(0.04)


def test_likert_table_and_blocks():
    o2 = ("gan-rrt*", "rrt*", "nn-rrt*")
    answers = screening("A", "2b", "demo") + screening("B", "2a", "rrt") + screening("X", "2a", "demo")
    answers += [rate("A", "s1", {"rrt*": 2, "nn-rrt*": 3, "gan-rrt*": 5}),
                rate("A", "s2", {"rrt*": 4, "nn-rrt*": 3, "gan-rrt*": 4}, o2),
                rate("B", "s1", {"rrt*": 3, "nn-rrt*": 4, "gan-rrt*": 4}, o2),
                rate("X", "s1", {"rrt*": 5, "nn-rrt*": 5, "gan-rrt*": 1})]  # invalid
    ratings = likert_ratings(answers, ["A", "B"])
    assert ratings["A"]["s2"] == {"rrt*": 4, "nn-rrt*": 3, "gan-rrt*": 4}
    table = likert_table(ratings, ["s1", "s2"])
    assert table.means["s1"] == {"rrt*": 2.5, "nn-rrt*": 3.5, "gan-rrt*": 4.5}
    assert table.means["s2"] == {"rrt*": 4.0, "nn-rrt*": 3.0, "gan-rrt*": 4.0}
    assert table.counts == {"s1": 2, "s2": 1}
    assert table.overall == pytest.approx({"rrt*": 3.0, "nn-rrt*": 10 / 3, "gan-rrt*": 13 / 3})  # all ratings
    who, blocks = participant_means(ratings)
    assert who == ["A", "B"]
    np.testing.assert_allclose(blocks, [[3.0, 3.0, 4.5], [3.0, 4.0, 4.0]])
    st = study_stats(answers, likert_scenarios=["s1", "s2"])
    assert st.likert.means == table.means and st.likert_participants == ["A", "B"]
