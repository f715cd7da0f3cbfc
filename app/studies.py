"""The paper's studies (Section IV-B and its Appendix): creating a study and
walking one participant through it.

A study is created once (:func:`create_study`): its scenarios, the model
versions behind the learned planners, the demonstration shown in each
scenario, and every path a participant will see are fixed then. All paths
are planned at creation and stored (``planned_paths``, purpose 'study');
participants never trigger planning, so everyone sees the same paths. The
questions' wording is frozen into the study's config too, so a later change
of :data:`QUESTIONS` does not alter a running study.

A participant's session is a fixed list of :class:`Step` objects
(:func:`participant_plan`), the same every time for the same study and
participant id, so a dropped session resumes where its answers stop
(:func:`next_step`). Every answer goes to the store the moment it is given
(:func:`answer_step`), with the order the options or paths were shown in and
when the step was shown.

Stages and steps, in order:

==========  =======  ==========================================================
stage       trial    what the participant does
==========  =======  ==========================================================
consent     consent  agrees to take part (the consent screen)
stage1      q1-q3    questions 1-3 of the Appendix (age, robots, experience)
stage2      q4       watches the demonstration and the RRT path (random order)
                     and says which way of moving they would rather a robot used
stage3      q5:<id>  per Turing scenario: demonstration, RRT and GAN-RRT* paths
                     in a shuffled order, labelled first/second/third only;
                     picks the one a person drove
stage4      q6:<id>  per Likert scenario: RRT*, NN-RRT* and GAN-RRT* paths,
                     shuffled and unlabelled; rates each 1-5
==========  =======  ==========================================================

Within stages 3 and 4 the scenario order is shuffled per participant as
well (counterbalancing order effects); the paths within each trial are
shuffled per participant and scenario. Every order comes from a generator
seeded by (the study's order secret, participant id, trial), nothing else:
the secret is random, stored with the study and shown nowhere (with the
public seed, a participant who knew their id could compute which path was
whose; a study created before the secret keeps its seed's orders).
"""

from __future__ import annotations

import hashlib
import json
import secrets
from dataclasses import dataclass, field

import numpy as np

from planner.limits import DEFAULT_NODES, MAX_NODES, MAX_SEED, MIN_STUDY_NODES

DEMO = "demo"
"""The role of the demonstration path (the other roles are planner names)."""
STAGE2_ROLES = (DEMO, "rrt")
TURING_ROLES = (DEMO, "rrt", "gan-rrt*")
LIKERT_PLANNERS = ("rrt*", "nn-rrt*", "gan-rrt*")
LEARNED = ("nn-rrt*", "gan-rrt*")
DEMO_SOURCES = ("synthetic", "teleop")
ORDINALS = ("first", "second", "third", "fourth")
LIKERT_MIN, LIKERT_MAX = 1, 5
DEFAULT_TURING = 10
MAX_NAME = 200
"""Characters in a study's name at most (it heads the report and every list of studies)."""
DEFAULT_LIKERT = 5
PLAN_ATTEMPTS = 5
"""A path is planned with the study seed; where that run finds no path (an
unlucky tree within the node budget) the next seeds are tried, up to this many
in all. The seed that planned it is stored with each path."""

# The questionnaire. The paper's Appendix gives the questions' topics (age,
# whether a robot should move like a person, experience with robots, the
# screening choice, the Turing-like pick, the Likert rating); the wording
# below is the project's own, kept neutral: no option is described as better,
# and question 2 does not hint at which path in question 4 is which.
QUESTIONS: dict[str, dict] = {
    "consent": {
        "text": ("This study is about how robots should move among people. You will answer three short "
                 "questions and then watch a robot cross a room with people in it, several times, and say "
                 "what you think of the way it moves. It takes about {minutes} minutes. Your answers, and how "
                 "long each took, are stored under a random id, not your name, and are used for research only. "
                 "You may stop at any time, and have your answers deleted later: give the researcher the "
                 "completion code shown at the end, or the anonymous id shown under each question. "
                 "An answer is final once confirmed: the study does not go back to earlier questions. "
                 "Do you agree to take part?"),
        "options": [["yes", "I agree to take part"]],
    },
    "q1": {
        "text": "What is your age?",
        "options": [["18-24", "18-24"], ["25-34", "25-34"], ["35-44", "35-44"], ["45-54", "45-54"],
                    ["55-64", "55-64"], ["65+", "65 or older"], ["na", "I prefer not to say"]],
    },
    "q2": {
        "text": "When a robot moves through a place where people are, how do you think it should move?",
        "options": [["2a", "Like a machine: the way a robot would normally move"],
                    ["2b", "Like a person: the way a person would walk there"]],
    },
    "q3": {
        "text": "How much experience do you have with robots?",
        "options": [["none", "None"],
                    ["seen", "I have seen robots in use (for example in shops, hospitals, warehouses or videos)"],
                    ["used", "I have used or controlled a robot myself"],
                    ["expert", "I work or study in robotics"]],
    },
    "q4": {
        "text": ("The robot will now cross this room twice, in two different ways. Which of the two ways of "
                 "moving would you rather a robot used here?"),
    },
    "q5": {
        "text": ("The robot will cross this room three times. One of the three ways of moving was driven by a "
                 "person with a remote control; the other two were planned by a computer. Which one do you "
                 "think a person drove? You may replay them as often as you like."),
    },
    "q6": {
        "text": ("The robot will cross this room three times, in three different ways. For each one, how "
                 "natural did its movement among the people look to you?"),
        "scale": [[1, "very unnatural"], [2, "somewhat unnatural"], [3, "neither natural nor unnatural"],
                  [4, "somewhat natural"], [5, "very natural"]],
    },
}


class StudyError(ValueError):
    """A study that cannot be created as asked, or an answer that does not fit the step."""


CREATE_OPTIONS = {"name": "--name", "turing_scenarios": "--turing", "likert_scenarios": "--likert",
                  "validity_scenario": "--validity", "demo_source": "--demo-source", "seed": "--seed",
                  "nodes": "--nodes", "models['nn-rrt*']": "--nn-model", "models['gan-rrt*']": "--gan-model"}
"""``create_study``'s argument names as ``ganrrt study create`` calls them."""
CREATE_LABELS = {"name": "Name", "turing_scenarios": "Turing scenarios", "likert_scenarios": "Likert scenarios",
                 "validity_scenario": "Validity scenario", "demo_source": "Demos shown", "seed": "Seed",
                 "nodes": "RRT nodes", "models['nn-rrt*']": "NN-RRT* model", "models['gan-rrt*']": "GAN-RRT* model"}
"""... and as the Studies tab's fields are labelled."""


def in_words_of(message: str, names: dict[str, str]) -> str:
    """A StudyError's message with its leading argument name (``turing_scenarios: ...``) as ``names``
    call it: the command line's errors named ``create_study``'s arguments, not its options (a QA pass)."""
    field, sep, rest = message.partition(": ")
    return f"{names[field]}: {rest}" if sep and field in names else message


# ------------------------------------------------------------------ the study record


@dataclass(frozen=True)
class Study:
    """A stored study: its id, join code and frozen configuration."""

    id: int
    code: str
    name: str
    created_at: float
    config: dict = field(repr=False)

    @classmethod
    def from_record(cls, rec: dict) -> Study:
        return cls(id=int(rec["id"]), code=rec["code"], name=rec["name"], created_at=rec["created_at"],
                   config=rec["config"])

    @property
    def seed(self) -> int:
        return int(self.config["seed"])

    @property
    def order_key(self) -> int | str:
        """What the participants' orders are drawn with: the study's own random secret
        (:func:`create_study` stores one since the twenty-sixth session; a participant knowing
        the seed, 0 by default, and their id computed every step's order offline, which path was
        the person's and which a planner's: a security review), else, for a study created before,
        its seed (its orders stay as they were)."""
        return self.config.get("order_secret", self.seed)

    @property
    def turing_scenarios(self) -> list[str]:
        return list(self.config["turing_scenarios"])

    @property
    def likert_scenarios(self) -> list[str]:
        return list(self.config["likert_scenarios"])

    @property
    def validity_scenario(self) -> str:
        return self.config["validity_scenario"]

    @property
    def demo_source(self) -> str:
        return self.config["demo_source"]

    @property
    def questions(self) -> dict:
        return self.config["questions"]

    def path_id(self, scenario: str, planner: str) -> int:
        try:
            return int(self.config["path_ids"][scenario][planner])
        except KeyError:
            raise StudyError(f"study {self.code} has no frozen {planner} path for scenario {scenario!r}") from None

    def demo_id(self, scenario: str) -> int:
        try:
            return int(self.config["demo_ids"][scenario])
        except KeyError:
            raise StudyError(f"study {self.code} shows no demonstration in scenario {scenario!r}") from None


def demo_source_note(demo_source: str) -> str | None:
    """What a researcher should know about a study's demonstrations (None: nothing).

    Stage 3 tells participants that a person drove one of the three paths
    (the paper's wording). With the synthetic volunteer's demonstrations that
    is not so: such a study is for trying the study out, not for results.
    """
    if demo_source == "synthetic":
        return ("the demonstrations shown are the synthetic volunteer's, while stage 3 tells participants that "
                "a person drove one of the paths: use this study to try the study out; for results, create one "
                "with teleop demonstrations (driven by volunteers in this app)")
    return None


def training_split_note(store, study: Study) -> str | None:
    """What a researcher should know when a study shows learned paths in training scenarios (None:
    it does not): the defaults draw from the test split, a typed list may take any scenario."""
    train = set(store.scenario_ids("train"))
    shown = [s for s in dict.fromkeys([*study.turing_scenarios, *study.likert_scenarios]) if s in train]
    if not shown:
        return None
    return (f"{', '.join(shown)} {'is' if len(shown) == 1 else 'are'} in the training split: the learned planners "
            "were trained on their demonstrations, so their paths there show what they fitted, not how they "
            "generalise (the defaults draw from the test split)")


ALIKE_M = 0.10
"""Two planners' paths of one Likert room never further apart than this (m, the larger of the
two directed Hausdorff distances) look the same when the robot is animated along them: 10 cm
on a map of rooms metres wide, half the robot's radius."""


def alike_pairs(paths: dict[str, np.ndarray], within: float = ALIKE_M) -> list[tuple[str, str, float]]:
    """The pairs of ``paths`` (planner -> xy) that are nowhere further than ``within`` apart, with
    that largest distance: (a, b, metres), in the dict's order."""
    from itertools import combinations

    from planner.metrics import point_to_polyline, resample

    def gap(a, b):  # the farthest a point of a (every 0.1 m) lies from b's polyline, and back
        return max(float(point_to_polyline(resample(a), b).max()), float(point_to_polyline(resample(b), a).max()))

    pairs = []
    for a, b in combinations(paths, 2):
        d = gap(np.asarray(paths[a], float), np.asarray(paths[b], float))
        if d <= within:
            pairs.append((a, b, d))
    return pairs


def alike_likert_paths(store, study: Study) -> list[str]:
    """The study's Likert rooms where two planners' paths look the same, in words ("NN-RRT* and
    GAN-RRT* in office_03_c (at most 1 cm apart)"); participants rate one path twice there (a QA
    pass: NN-RRT*'s and GAN-RRT*'s a few millimetres apart; the default study has such a room)."""
    from app.study_stats import PLANNER_LABELS  # (it imports this module)

    alike = []
    for sid in study.likert_scenarios:
        paths = {p: frozen_path(store, study, sid, p)[0] for p in LIKERT_PLANNERS}
        alike += [f"{PLANNER_LABELS[a]} and {PLANNER_LABELS[b]} in {sid} (at most {max(d, 0.01) * 100:.0f} cm apart)"
                  for a, b, d in alike_pairs(paths)]
    return alike


def alike_paths_note(store, study: Study) -> str | None:
    """The creation note of :func:`alike_likert_paths` (None: no such room)."""
    alike = alike_likert_paths(store, study)
    if not alike:
        return None
    return (f"the Likert stage shows two planners' paths that look the same: {'; '.join(alike)}; participants rate "
            "one path twice there (the costs agree on it); other Likert scenarios compare the planners where they "
            "differ")


def validity_in_turing_note(study: Study) -> str | None:
    """What a researcher should know when the validity scenario is also a Turing one (None: it is
    not): stage 3 shows there again the very demonstration and RRT path stage 2 asked about, so a
    participant may recognise them (the default draw keeps it out of both lists; a QA pass)."""
    sid = study.validity_scenario
    if sid not in study.turing_scenarios:
        return None
    return (f"{sid} is the validity scenario and a Turing scenario: stage 3 shows there again the demonstration "
            "and the RRT path stage 2 asked about, which a participant may recognise")


def creation_notes(store, study: Study) -> list[str]:
    """What to tell the researcher who just created ``study`` (the Studies tab and ``study create``)."""
    return [n for n in (demo_source_note(study.config["demo_source"]), training_split_note(store, study),
                        validity_in_turing_note(study), alike_paths_note(store, study)) if n]


def load_study(store, ref) -> Study:
    """A study by join code or id; :class:`StudyError` naming ``ref`` if there is none."""
    if isinstance(ref, Study):
        return ref
    rec = store.study(ref)
    if rec is None:
        raise StudyError(f"no study {ref!r} (see `ganrrt studies`)")
    return Study.from_record(rec)


# ------------------------------------------------------------------ creating a study


def _rng(seed: int | str, *parts: str) -> np.random.Generator:
    """A generator seeded by the study seed (or its order secret, a string) and the given strings
    (stable across runs and platforms)."""
    h = hashlib.sha256(json.dumps([seed if isinstance(seed, str) else int(seed), *parts]).encode()).digest()
    return np.random.default_rng(int.from_bytes(h[:8], "little"))


NO_STAGE = "none"
"""Typed as a stage's scenario list: the study has no such stage."""


def scenario_list(text: str | None) -> list[str] | None:
    """A stage's scenarios as typed (the Studies tab's field, ``study create --turing``): ids
    separated by commas or semicolons; None (draw the default) when nothing is typed; [] (no such
    stage) for ``none``. The command line took an empty list for "no Turing stage" while its help
    and the page said that empty draws the default."""
    if text is None:
        return None
    if text.strip().lower() == NO_STAGE:
        return []
    ids = [t.strip() for t in text.replace(";", ",").split(",") if t.strip()]
    return ids or None


def _check_ids(store, ids, what: str) -> list[str]:
    ids = [str(s).strip() for s in ids]
    if any(not s for s in ids):
        raise StudyError(f"{what}: an empty scenario id")
    dup = sorted({s for s in ids if ids.count(s) > 1})
    if dup:
        raise StudyError(f"{what}: scenario {dup[0]!r} is listed twice")
    for sid in ids:
        if store.scenario(sid) is None:
            raise StudyError(f"{what}: unknown scenario {sid!r} (see `ganrrt scenarios`)")
    return ids


def _pick(rng: np.random.Generator, pool: list[str], k: int) -> list[str]:
    return sorted(rng.choice(sorted(pool), size=k, replace=False).tolist())


def _choose_scenarios(store, turing, likert, validity, demo_source: str, seed: int):
    """Resolve the three scenario choices, drawing the defaults from the test split."""
    with_demo = set(store.demo_counts(sources=[demo_source]))
    test_ids = store.scenario_ids("test")
    rng = _rng(seed, "scenarios")

    if turing is None:
        pool = [s for s in test_ids if s in with_demo]
        if len(pool) < DEFAULT_TURING:
            raise StudyError(f"turing_scenarios: only {len(pool)} test-split scenario(s) have a {demo_source} "
                             f"demonstration, the default needs {DEFAULT_TURING}; record more or list the "
                             f"scenarios yourself")
        turing = _pick(rng, pool, DEFAULT_TURING)
    else:
        turing = _check_ids(store, turing, "turing_scenarios")
    for sid in turing:
        if sid not in with_demo:
            raise StudyError(f"turing_scenarios: scenario {sid!r} has no {demo_source} demonstration to show")

    if validity is None:
        candidates = [s for s in test_ids if s in with_demo and s not in turing and s not in (likert or [])]
        if not candidates:
            candidates = [s for s in sorted(with_demo) if s not in turing and s not in (likert or [])]
        if not candidates:
            raise StudyError(f"validity_scenario: no scenario outside the Turing stage has a {demo_source} "
                             f"demonstration; name one")
        validity = _pick(rng, candidates, 1)[0]
    else:
        validity = _check_ids(store, [validity], "validity_scenario")[0]
        if validity not in with_demo:
            raise StudyError(f"validity_scenario: scenario {validity!r} has no {demo_source} demonstration to show")

    if likert is None:
        pool = [s for s in test_ids if s not in turing and s != validity]
        if len(pool) < DEFAULT_LIKERT:
            raise StudyError(f"likert_scenarios: only {len(pool)} test-split scenario(s) are left after the "
                             f"Turing stage, the default needs {DEFAULT_LIKERT}; list the scenarios yourself")
        likert = _pick(rng, pool, DEFAULT_LIKERT)
    else:
        likert = _check_ids(store, likert, "likert_scenarios")
    if not turing and not likert:
        raise StudyError("a study needs at least one Turing or Likert scenario")
    return turing, likert, validity


def create_study(store, *, name: str, turing_scenarios=None, likert_scenarios=None, validity_scenario=None,
                 models: dict | None = None, demo_source: str = "synthetic", seed: int = 0, nodes: int = DEFAULT_NODES,
                 progress=None) -> Study:
    """Create a study: choose its scenarios and models, plan every path once, freeze it all.

    * ``turing_scenarios``: ids for stage 3 (default: 10 of the test split
      that have a ``demo_source`` demonstration, drawn with ``seed``).
    * ``likert_scenarios``: ids for stage 4 (default: 5 other test-split
      scenarios).
    * ``validity_scenario``: the stage-2 scenario (default: a test-split
      scenario with a demonstration that is in neither list).
    * ``models``: ``{"nn-rrt*": ref, "gan-rrt*": ref}``; a missing or None
      ref means the kind's active model. A model is only needed when a stage
      uses its planner.
    * ``demo_source``: which stored demonstrations are shown ("synthetic" or
      "teleop"); where a scenario has several, one is drawn with ``seed``.
    * ``seed``, ``nodes``: every RRT-family path is planned with this seed
      and node budget (or, where that finds no path, the next seed that
      does, see :data:`PLAN_ATTEMPTS`).
    * ``progress``: optional ``callable(done, total, label)`` while planning.

    Every check (scenarios, demonstrations, models) runs before planning, and
    the study is stored in one transaction after all paths are planned: any
    error raises :class:`StudyError` naming what is wrong and stores nothing.
    """
    from planner.planners import plan
    from training.registry import ModelNotFound, resolve_model

    if demo_source not in DEMO_SOURCES:
        raise StudyError(f"demo_source: must be one of {', '.join(DEMO_SOURCES)}, got {demo_source!r}")
    if not str(name).strip():
        raise StudyError("name: a study needs a name")
    if len(str(name)) > MAX_NAME:
        raise StudyError(f"name: {len(str(name))} characters; a study's name has at most {MAX_NAME}")
    if int(nodes) < MIN_STUDY_NODES:
        raise StudyError(f"nodes: {nodes} is too few for the RRT family (at least {MIN_STUDY_NODES})")
    if int(nodes) > MAX_NODES:
        raise StudyError(f"nodes: {nodes} is more than the {MAX_NODES} a plan may take")
    if not 0 <= int(seed) <= MAX_SEED:
        raise StudyError(f"seed: {seed} is outside 0 to {MAX_SEED}")
    models = dict(models or {})
    unknown = sorted(set(models) - set(LEARNED))
    if unknown:
        raise StudyError(f"models: unknown planner {unknown[0]!r}; the learned planners are {', '.join(LEARNED)}")
    seed = int(seed)
    turing, likert, validity = _choose_scenarios(store, turing_scenarios, likert_scenarios, validity_scenario,
                                                 demo_source, seed)

    # What to plan: each (scenario, planner) once, shared between stages.
    wanted: dict[tuple[str, str], None] = {}
    wanted[(validity, "rrt")] = None
    for sid in turing:
        for role in TURING_ROLES:
            if role != DEMO:
                wanted[(sid, role)] = None
    for sid in likert:
        for planner in LIKERT_PLANNERS:
            wanted[(sid, planner)] = None

    cost_models, model_info = {}, {}
    for planner in LEARNED:
        if not any(p == planner for _, p in wanted):
            model_info[planner] = None
            continue
        try:
            cost_models[planner], rec = resolve_model(store, planner, models.get(planner))
        except (ModelNotFound, ValueError) as e:
            raise StudyError(f"models[{planner!r}]: {e}") from None
        model_info[planner] = {"id": int(rec["id"]), "ref": rec["ref"]}

    demo_ids = {}
    for sid in [validity, *turing]:
        demos = store.demos(scenario=sid, source=demo_source)
        if not demos:
            raise StudyError(f"scenario {sid!r} has no {demo_source} demonstration to show")
        demo_ids[sid] = int(demos[int(_rng(seed, "demo", sid).integers(len(demos)))].db_id)

    paths = []
    for i, (sid, planner) in enumerate(wanted):
        if progress is not None:
            progress(i, len(wanted), f"{planner} on {sid}")
        scn = store.scenario(sid)
        for plan_seed in range(seed, seed + PLAN_ATTEMPTS):
            result = plan(scn, planner, cost_model=cost_models.get(planner), seed=plan_seed, nodes=int(nodes))
            if result.ok:
                break
        else:
            raise StudyError(f"scenario {sid!r}: {planner} found no path with {nodes} nodes (seeds {seed}-"
                             f"{plan_seed}): {result.error or result.status}; raise nodes or choose another scenario")
        info = model_info.get(planner)
        paths.append({"scenario": sid, "planner": planner, "path": result.path,
                      "model_id": info["id"] if info else None, "seed": plan_seed, "nodes": int(nodes),
                      "cost": float(result.cost), "time_s": float(result.time_s)})
    if progress is not None:
        progress(len(wanted), len(wanted), "storing")

    config = {
        "format": 1,
        "turing_scenarios": turing,
        "likert_scenarios": likert,
        "validity_scenario": validity,
        "demo_source": demo_source,
        "demo_ids": demo_ids,
        "models": model_info,
        "seed": seed,
        # the participants' orders: a secret of the study's own, shown nowhere (a seed, 0 by default,
        # let a participant who knows their id compute which path is whose)
        "order_secret": secrets.token_hex(16),
        "nodes": int(nodes),
        "questions": _questions_for(store, turing, likert, validity, demo_ids, paths),
    }
    return Study.from_record(store.create_study(str(name).strip(), config, paths))


def _questions_for(store, turing, likert, validity, demo_ids, paths) -> dict:
    """The questionnaire frozen with a study: the consent says how long this
    study takes (its paths watched once, plus time to answer), not a fixed
    guess (a fixed "15 minutes" stood in a default study that takes 30)."""
    from app.study_timing import study_minutes

    planned = {(p["scenario"], p["planner"]): np.asarray(p["path"]) for p in paths}

    def shown(sid, roles):
        yaw = store.scenario(sid).start.yaw
        return [(store.demo(demo_ids[sid]).xy if role == DEMO else planned[(sid, role)], yaw) for role in roles]

    watched = [*shown(validity, STAGE2_ROLES), *(x for sid in turing for x in shown(sid, TURING_ROLES)),
               *(x for sid in likert for x in shown(sid, LIKERT_PLANNERS))]
    questions = json.loads(json.dumps(QUESTIONS))
    steps = 1 + 3 + 1 + len(turing) + len(likert)  # consent, questions 1-3, stage 2, the path trials
    questions["consent"]["text"] = questions["consent"]["text"].format(minutes=study_minutes(watched, steps))
    return questions


# ------------------------------------------------------------------ a participant's plan


@dataclass(frozen=True)
class Step:
    """One screen of a participant's session.

    ``shown`` is what is presented, in order: option keys for a question,
    path roles (planner names or ``"demo"``) for a path trial. Roles are for
    the server only; the participant sees ``labels`` ("first", "second", ...)
    and never the roles. ``kind``: "consent", "choice" (one option), "pick"
    (one of the paths, answered with its 1-based position) or "rate" (every
    path rated 1-5, in shown order).
    """

    index: int
    stage: str
    trial: str
    kind: str
    question: str
    text: str
    shown: tuple[str, ...]
    labels: tuple[str, ...]
    scenario: str | None = None

    @property
    def key(self) -> tuple[str, str]:
        return self.stage, self.trial


def _order(seed: int | str, participant: str, trial: str, items) -> tuple:
    items = list(items)
    perm = _rng(seed, "order", participant, trial).permutation(len(items))
    return tuple(items[i] for i in perm)


def participant_plan(study: Study, participant_id: str) -> list[Step]:
    """The participant's steps in order, deterministic from (the study's order key, participant id)."""
    if not isinstance(participant_id, str) or not participant_id:
        raise StudyError("participant_id: a non-empty string is needed")
    q = study.questions
    seed = study.order_key
    steps: list[Step] = []

    def add(stage, trial, kind, question, shown, labels, scenario=None):
        steps.append(Step(index=len(steps), stage=stage, trial=trial, kind=kind, question=question,
                          text=q[question]["text"], shown=tuple(shown), labels=tuple(labels), scenario=scenario))

    consent = q["consent"]["options"]
    add("consent", "consent", "consent", "consent", [k for k, _ in consent], [lab for _, lab in consent])
    for qid in ("q1", "q2", "q3"):
        opts = q[qid]["options"]
        add("stage1", qid, "choice", qid, [k for k, _ in opts], [lab for _, lab in opts])
    roles = _order(seed, participant_id, "q4", STAGE2_ROLES)
    add("stage2", "q4", "pick", "q4", roles, ORDINALS[:len(roles)], study.validity_scenario)
    for sid in _order(seed, participant_id, "stage3", study.turing_scenarios):
        trial = f"q5:{sid}"
        roles = _order(seed, participant_id, trial, TURING_ROLES)
        add("stage3", trial, "pick", "q5", roles, ORDINALS[:len(roles)], sid)
    for sid in _order(seed, participant_id, "stage4", study.likert_scenarios):
        trial = f"q6:{sid}"
        roles = _order(seed, participant_id, trial, LIKERT_PLANNERS)
        add("stage4", trial, "rate", "q6", roles, ORDINALS[:len(roles)], sid)
    return steps


def next_step(store, study: Study, participant: str) -> Step | None:
    """The first step without an answer (None once every step is answered)."""
    done = {(a["stage"], a["trial"]) for a in store.answers(study.id, participant)}
    for step in participant_plan(study, participant):
        if step.key not in done:
            return step
    return None


def progress(store, study: Study, participant: str) -> dict:
    """``answered``, ``total``, ``completed`` (bool) and ``completion_code`` of one participant."""
    plan = participant_plan(study, participant)
    done = {(a["stage"], a["trial"]) for a in store.answers(study.id, participant)}
    part = store.study_participant(study.id, participant)
    return {"answered": sum(s.key in done for s in plan), "total": len(plan),
            "completed": bool(part and part["completed_at"] is not None),
            "completion_code": part["completion_code"] if part else None}


def _normalise_answer(step: Step, answer):
    """The stored form of an answer to ``step``, or StudyError saying what is expected."""
    where = f"{step.stage}/{step.trial}"
    if step.kind == "consent":
        value = answer.get("consent") if isinstance(answer, dict) else answer
        if value not in (True, "yes"):
            raise StudyError(f"{where}: the participant has to agree (answer True) to take part")
        return {"consent": True}
    if step.kind == "choice":
        value = answer.get("choice") if isinstance(answer, dict) else answer
        if value not in step.shown:
            raise StudyError(f"{where}: answer {value!r} is not one of {', '.join(step.shown)}")
        return {"choice": value}
    if step.kind == "pick":
        value = answer.get("position") if isinstance(answer, dict) else answer
        if isinstance(value, str) and value in step.labels:
            value = step.labels.index(value) + 1
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= len(step.shown):
            raise StudyError(f"{where}: answer with a position 1-{len(step.shown)} "
                             f"({', '.join(step.labels)}), got {value!r}")
        return {"position": int(value)}
    if step.kind == "rate":
        value = answer.get("ratings") if isinstance(answer, dict) else answer
        ok = (isinstance(value, (list, tuple)) and len(value) == len(step.shown)
              and all(isinstance(v, (int, np.integer)) and not isinstance(v, bool)
                      and LIKERT_MIN <= v <= LIKERT_MAX for v in value))
        if not ok:
            raise StudyError(f"{where}: answer with {len(step.shown)} ratings {LIKERT_MIN}-{LIKERT_MAX} "
                             f"in the order shown, got {value!r}")
        return {"ratings": [int(v) for v in value]}
    raise StudyError(f"{where}: unknown step kind {step.kind!r}")


def answer_step(store, study: Study, participant: str, trial: str, answer, shown_at: float | None = None,
                first_shown_at: float | None = None, times_shown: int | None = None) -> dict:
    """Store the participant's answer to ``trial`` (a step's trial id) now; returns the stored row.

    Answers are taken in plan order: the trial must be the participant's
    next step, or an answered one (then the same answer again is a no-op and
    a different one a :class:`storage.store.StoreError`). The order shown is
    taken from the plan, not from the caller. ``shown_at`` is when the step
    was put on screen (epoch seconds), the last time; ``first_shown_at`` the first time and
    ``times_shown`` how often, when the caller knows (a reload shows a step again).
    """
    plan = participant_plan(study, participant)
    step = next((s for s in plan if s.trial == trial), None)
    if step is None:
        raise StudyError(f"study {study.code} has no step {trial!r} for this participant")
    value = _normalise_answer(step, answer)
    done = {(a["stage"], a["trial"]) for a in store.answers(study.id, participant)}
    if step.key not in done:
        pending = next(s for s in plan if s.key not in done)
        if pending.index != step.index:
            raise StudyError(f"{step.stage}/{step.trial} answered out of order: the next step is "
                             f"{pending.stage}/{pending.trial}")
    return store.record_answer(study.id, participant, step.stage, step.trial, value, list(step.shown), shown_at,
                               first_shown_at, times_shown)


def complete(store, study: Study, participant: str) -> str:
    """Finish the participant's session and return their completion code.

    Refused (:class:`StudyError`) while steps are unanswered; a second
    completion is refused by the store (:class:`storage.store.StoreError`).
    """
    pending = next_step(store, study, participant)
    if pending is not None:
        part = store.study_participant(study.id, participant)
        if part is None or part["completed_at"] is None:
            raise StudyError(f"participant {participant!r} has not answered {pending.stage}/{pending.trial} yet")
    return store.complete_participant(study.id, participant)


# ------------------------------------------------------------------ the frozen paths


@dataclass(frozen=True)
class ShownPath:
    """One path of a trial, in the order shown: ``xy`` (N, 2); ``poses`` (t, x, y, yaw) for a demonstration."""

    label: str
    role: str
    xy: np.ndarray
    poses: np.ndarray | None = None


def frozen_path(store, study: Study, scenario: str, role: str) -> tuple[np.ndarray, np.ndarray | None]:
    """(xy, poses or None) of the path the study shows for ``role`` in ``scenario``."""
    if role == DEMO:
        demo = store.demo(study.demo_id(scenario))
        if demo is None:
            raise StudyError(f"study {study.code}: demonstration {study.demo_id(scenario)} is missing from the store")
        return demo.poses[:, 1:3].copy(), demo.poses.copy()
    rec = store.planned_path(study.path_id(scenario, role))
    if rec is None:
        raise StudyError(f"study {study.code}: planned path {study.path_id(scenario, role)} is missing from the store")
    return rec["path"], None


def step_paths(store, study: Study, step: Step) -> list[ShownPath]:
    """The paths of a pick or rate step, in the order the participant sees them."""
    if step.kind not in ("pick", "rate"):
        return []
    out = []
    for label, role in zip(step.labels, step.shown):
        xy, poses = frozen_path(store, study, step.scenario, role)
        out.append(ShownPath(label=label, role=role, xy=xy, poses=poses))
    return out
