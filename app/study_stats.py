"""Statistics of a study's answers (paper Section IV-B), on scipy.stats.

Everything here is a pure function of the stored answers (the rows of
``Store.answers``: ``participant``, ``stage``, ``trial``, ``answer``,
``shown``, ...). What was picked or rated is read from the order stored with
each answer, never recomputed from the plan.

Choices, and why:

* **Validity** (design.md): a participant is valid iff they answered 2a to
  question 2 and picked the RRT path in question 4, or answered 2b and picked
  the demonstration. Until both are answered validity is undetermined
  (None); undetermined and invalid participants are left out of every
  statistic below.
* **Turing-like test**: over the valid participants' stage-3 trials, the
  share of trials in which each path (GAN-RRT*, the demonstration, RRT) was
  picked. F_ac is the GAN-RRT* share. Each share gets an exact
  (Clopper-Pearson) confidence interval and an exact **two-sided** binomial
  test against chance 1/3 (``scipy.stats.binomtest``): two-sided because the
  same test is run for all three paths and the RRT share is expected below
  chance, not above. The binomial model treats trials as independent; trials
  of one participant are not quite, so the report also lists the per-
  participant shares.
* **Likert**: the Table 3 layout is the mean rating per scenario and planner
  and the overall mean per planner (the mean of all ratings; with every
  participant rating every scenario it equals the mean of the scenario
  means, as in the paper).
* **Friedman test** across the three planners with one block per
  participant (the participant's mean rating of each planner over the Likert
  scenarios they rated). Participants are the independent units; blocks per
  (participant, scenario) would count each person five times and overstate
  the evidence. Kendall's W = chi2 / (N (k - 1)) is given as its effect size.
* **Pairwise Wilcoxon signed-rank tests** on the same per-participant means,
  ``zero_method="wilcox"`` (zero differences are dropped before ranking),
  p-values from ``scipy.stats.wilcoxon`` with ``method="auto"`` (exact for
  up to 50 pairs without ties or zeros, else permutation up to 13 pairs,
  else the normal approximation), Holm-corrected over the three pairs.
  Effect size r = Z / sqrt(N): Z from the normal approximation of the signed
  rank sum of the non-zero differences, W+ - n(n+1)/4 over
  sqrt(n(n+1)(2n+1)/24 - sum(t^3 - t)/48) (midranks for ties, the tie term
  over groups of equal |difference|, no continuity correction); signed so
  that Z > 0 when the second planner of the pair is rated higher; N is the
  number of participants in the comparison (pairs, zero differences
  included), not the 2N observations some texts use. With every difference
  zero, Z = 0 and p = 1. Differences equal as fractions are equal as numbers
  (``paired_differences``), so ties are ties whatever the floating point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
from scipy import stats

from app.palette import PLANNER_NAMES
from app.studies import DEMO, LIKERT_PLANNERS, TURING_ROLES

CHANCE = 1.0 / 3.0
CONFIDENCE = 0.95
PLANNER_LABELS = {"demo": "Demonstration", **PLANNER_NAMES}
"""A study's paths: a trial shows one demonstration."""


# ------------------------------------------------------------------ reading answers


def _scenario_of(trial: str) -> str:
    return trial.split(":", 1)[1] if ":" in trial else ""


def picked_role(row: dict) -> str | None:
    """The role picked in a stage-2 or stage-3 answer (from the stored order), else None."""
    pos = row["answer"].get("position") if isinstance(row["answer"], dict) else None
    if pos is None:
        return None
    return row["shown"][int(pos) - 1]


def validity(answers) -> dict[str, bool | None]:
    """Per participant: True / False by the stage-2 rule, None while q2 or q4 is unanswered."""
    q2, q4, seen = {}, {}, []
    for a in answers:
        p = a["participant"]
        if p not in seen:
            seen.append(p)
        if a["stage"] == "stage1" and a["trial"] == "q2":
            q2[p] = a["answer"].get("choice")
        elif a["stage"] == "stage2" and a["trial"] == "q4":
            q4[p] = picked_role(a)
    out = {}
    for p in seen:
        if p not in q2 or p not in q4:
            out[p] = None
        else:
            out[p] = (q2[p] == "2a" and q4[p] == "rrt") or (q2[p] == "2b" and q4[p] == DEMO)
    return out


# ------------------------------------------------------------------ binomial shares


@dataclass(frozen=True)
class BinomialShare:
    """k of n trials, with an exact CI and an exact two-sided binomial test against ``chance``."""

    role: str
    k: int
    n: int
    share: float
    ci_low: float
    ci_high: float
    p_value: float
    chance: float = CHANCE
    confidence: float = CONFIDENCE
    alternative: str = "two-sided"


def binomial_share(role: str, k: int, n: int, chance: float = CHANCE, confidence: float = CONFIDENCE) -> BinomialShare:
    if n == 0:
        return BinomialShare(role, 0, 0, math.nan, math.nan, math.nan, math.nan, chance, confidence)
    res = stats.binomtest(int(k), int(n), chance, alternative="two-sided")
    ci = res.proportion_ci(confidence_level=confidence, method="exact")
    return BinomialShare(role, int(k), int(n), k / n, float(ci.low), float(ci.high), float(res.pvalue),
                         chance, confidence)


@dataclass(frozen=True)
class TuringResult:
    participants: list[str]
    """The valid participants with at least one Turing trial."""
    trials: int
    by_role: dict[str, BinomialShare]
    per_scenario: dict[str, dict[str, int]]
    """scenario -> role -> times picked."""
    per_participant: dict[str, dict[str, int]]
    """participant -> role -> times picked."""

    @property
    def f_ac(self) -> BinomialShare:
        """Anthropomorphic confidence: the GAN-RRT* share."""
        return self.by_role["gan-rrt*"]


def turing(answers, participants, scenarios=None) -> TuringResult:
    """Stage-3 picks of ``participants`` (normally the valid ones)."""
    keep = set(participants)
    rows = [a for a in answers if a["stage"] == "stage3" and a["participant"] in keep]
    order = list(scenarios) if scenarios is not None else []
    for a in rows:
        sid = _scenario_of(a["trial"])
        if sid not in order:
            order.append(sid)
    per_scenario = {sid: {r: 0 for r in TURING_ROLES} for sid in order}
    per_participant: dict[str, dict[str, int]] = {}
    for a in rows:
        role = picked_role(a)
        per_scenario[_scenario_of(a["trial"])][role] += 1
        per_participant.setdefault(a["participant"], {r: 0 for r in TURING_ROLES})[role] += 1
    n = len(rows)
    by_role = {r: binomial_share(r, sum(c[r] for c in per_scenario.values()), n) for r in TURING_ROLES}
    who = [p for p in participants if p in per_participant]
    return TuringResult(who, n, by_role, per_scenario, {p: per_participant[p] for p in who})


# ------------------------------------------------------------------ Likert


def likert_ratings(answers, participants) -> dict[str, dict[str, dict[str, int]]]:
    """participant -> scenario -> planner -> rating, for the stage-4 answers of ``participants``."""
    keep = set(participants)
    out: dict[str, dict[str, dict[str, int]]] = {}
    for a in answers:
        if a["stage"] != "stage4" or a["participant"] not in keep:
            continue
        ratings = a["answer"]["ratings"]
        out.setdefault(a["participant"], {})[_scenario_of(a["trial"])] = {
            role: int(r) for role, r in zip(a["shown"], ratings)}
    return out


@dataclass(frozen=True)
class LikertTable:
    """The paper's Table 3: mean rating per scenario and planner, and overall."""

    scenarios: list[str]
    planners: tuple[str, ...]
    means: dict[str, dict[str, float]]
    sds: dict[str, dict[str, float]]
    counts: dict[str, int]
    """Ratings per scenario (participants who rated it)."""
    overall: dict[str, float]
    overall_sd: dict[str, float]
    n_participants: int


def likert_table(ratings, scenarios=None, planners=LIKERT_PLANNERS) -> LikertTable:
    order = list(scenarios) if scenarios is not None else []
    for per in ratings.values():
        for sid in per:
            if sid not in order:
                order.append(sid)
    means, sds, counts = {}, {}, {}
    allv: dict[str, list[int]] = {p: [] for p in planners}
    for sid in order:
        vals = {p: [per[sid][p] for per in ratings.values() if sid in per] for p in planners}
        counts[sid] = len(vals[planners[0]])
        means[sid] = {p: float(np.mean(v)) if v else math.nan for p, v in vals.items()}
        sds[sid] = {p: float(np.std(v, ddof=1)) if len(v) > 1 else math.nan for p, v in vals.items()}
        for p in planners:
            allv[p].extend(vals[p])
    overall = {p: float(np.mean(v)) if v else math.nan for p, v in allv.items()}
    overall_sd = {p: float(np.std(v, ddof=1)) if len(v) > 1 else math.nan for p, v in allv.items()}
    return LikertTable(order, tuple(planners), means, sds, counts, overall, overall_sd, len(ratings))


def participant_means(ratings, planners=LIKERT_PLANNERS) -> tuple[list[str], np.ndarray]:
    """(participants, (P, k) array): each participant's mean rating of each planner over their scenarios."""
    who = [p for p, per in ratings.items() if per]
    arr = np.array([[np.mean([per[sid][pl] for sid in per]) for pl in planners]
                    for per in (ratings[p] for p in who)], dtype=np.float64).reshape(len(who), len(planners))
    return who, arr


@dataclass(frozen=True)
class FriedmanResult:
    statistic: float
    p_value: float
    n: int
    k: int
    kendall_w: float


def friedman(blocks: np.ndarray) -> FriedmanResult | None:
    """Friedman test on an (N blocks, k treatments) array; None with fewer than 2 blocks."""
    blocks = np.asarray(blocks, dtype=np.float64)
    n, k = blocks.shape
    if n < 2 or k < 3:
        return None
    if np.all(blocks == blocks[:, :1]):
        return FriedmanResult(0.0, 1.0, n, k, 0.0)  # every block ties all treatments: no evidence of a difference
    res = stats.friedmanchisquare(*[blocks[:, j] for j in range(k)])
    chi2 = float(res.statistic)
    return FriedmanResult(chi2, float(res.pvalue), n, k, chi2 / (n * (k - 1)))


def paired_differences(first, second) -> np.ndarray:
    """``second - first``, with equal differences equal to the bit.

    The blocks are means of 1-5 ratings over each participant's scenarios, and
    their floating-point differences need not tie where the fractions do
    (14/3 - 10/3 and 13/3 - 3 differ in the last bit), which would drop the
    signed-rank test's tie handling (midranks, the tie term) and move W, Z and p.
    Each difference is snapped to the nearest fraction with a denominator of at
    most 10^6: far below the spacing of such means' differences, far above
    floating-point noise.
    """
    d = np.asarray(second, dtype=np.float64) - np.asarray(first, dtype=np.float64)
    return np.array([float(Fraction(x).limit_denominator(1_000_000)) if math.isfinite(x) else x for x in d],
                    dtype=np.float64).reshape(d.shape)


def signed_rank_z(first, second) -> tuple[float, int]:
    """(Z, non-zero pairs) of the Wilcoxon signed-rank test of ``second - first``, normal approximation.

    Zero differences are dropped (Wilcoxon's method), ties get midranks and
    the tie correction; no continuity correction; Z > 0 when ``second`` is
    larger. Z = 0 when every difference is zero.
    """
    return _signed_rank_z(paired_differences(first, second))


def _signed_rank_z(d: np.ndarray) -> tuple[float, int]:
    """:func:`signed_rank_z` of the differences ``d`` (from :func:`paired_differences`)."""
    d = d[d != 0]
    n = len(d)
    if n == 0:
        return 0.0, 0
    ranks = stats.rankdata(np.abs(d))
    w_plus = float(ranks[d > 0].sum())
    mean = n * (n + 1) / 4.0
    _, t = np.unique(np.abs(d), return_counts=True)
    var = n * (n + 1) * (2 * n + 1) / 24.0 - float(((t ** 3) - t).sum()) / 48.0
    if var <= 0:
        return 0.0, n
    return (w_plus - mean) / math.sqrt(var), n


def holm(pvalues) -> np.ndarray:
    """Holm's step-down adjustment (NaNs stay NaN and are not counted)."""
    p = np.asarray(pvalues, dtype=np.float64)
    out = np.full_like(p, np.nan)
    ok = np.flatnonzero(~np.isnan(p))
    m = len(ok)
    running = 0.0
    for i, idx in enumerate(ok[np.argsort(p[ok], kind="stable")]):
        running = max(running, min(1.0, (m - i) * p[idx]))
        out[idx] = running
    return out


@dataclass(frozen=True)
class PairResult:
    first: str
    second: str
    n: int
    """Participants (pairs) compared."""
    n_nonzero: int
    statistic: float
    """scipy's statistic: the smaller of the two signed-rank sums."""
    p_value: float
    p_holm: float
    z: float
    r: float
    median_difference: float
    """Median of second - first."""


def wilcoxon_pairs(blocks: np.ndarray, planners=LIKERT_PLANNERS) -> list[PairResult]:
    """Every pair of planners (columns of ``blocks``), Holm-corrected together."""
    blocks = np.asarray(blocks, dtype=np.float64)
    n = blocks.shape[0]
    if n < 2:
        return []
    raw = []
    for i in range(len(planners)):
        for j in range(i + 1, len(planners)):
            d = paired_differences(blocks[:, i], blocks[:, j])
            z, nz = _signed_rank_z(d)
            if nz == 0:
                stat, p = 0.0, 1.0
            else:
                res = stats.wilcoxon(d, zero_method="wilcox", alternative="two-sided", method="auto")
                stat, p = float(res.statistic), float(res.pvalue)
            raw.append((planners[i], planners[j], nz, stat, p, z, float(np.median(d))))
    adj = holm([r[4] for r in raw])
    return [PairResult(a, b, n, nz, stat, p, float(ph), z, z / math.sqrt(n), med)
            for (a, b, nz, stat, p, z, med), ph in zip(raw, adj)]


# ------------------------------------------------------------------ everything together


@dataclass(frozen=True)
class StudyStats:
    validity: dict[str, bool | None]
    valid: list[str]
    invalid: list[str]
    undetermined: list[str]
    turing: TuringResult
    likert: LikertTable
    likert_participants: list[str]
    likert_blocks: np.ndarray = field(repr=False)
    friedman: FriedmanResult | None
    pairs: list[PairResult]
    stage1: dict[str, dict[str, int]]
    """Stage-1 answer counts over the valid participants: question -> option -> count."""


def study_stats(answers, *, turing_scenarios=None, likert_scenarios=None) -> StudyStats:
    """Validity, the Turing-like test and the Likert analysis over the valid participants."""
    answers = list(answers)
    val = validity(answers)
    valid = [p for p, v in val.items() if v is True]
    invalid = [p for p, v in val.items() if v is False]
    undetermined = [p for p, v in val.items() if v is None]
    tur = turing(answers, valid, turing_scenarios)
    ratings = likert_ratings(answers, valid)
    table = likert_table(ratings, likert_scenarios)
    who, blocks = participant_means(ratings)
    stage1: dict[str, dict[str, int]] = {}
    keep = set(valid)
    for a in answers:
        if a["stage"] == "stage1" and a["participant"] in keep:
            q = stage1.setdefault(a["trial"], {k: 0 for k in a["shown"]})
            q[a["answer"]["choice"]] = q.get(a["answer"]["choice"], 0) + 1
    return StudyStats(val, valid, invalid, undetermined, tur, table, who, blocks, friedman(blocks),
                      wilcoxon_pairs(blocks), stage1)
