"""What a trainer learns from: training and test scenarios with their
demonstrations, and the demonstrations' nodes (0.1 m samples with features).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from planner.metrics import RESAMPLE_STEP, resample
from planner.planners import features_for
from planner.scenario import Demonstration, Scenario

DEMO_SOURCES = ("all", "teleop", "synthetic", "import")
SOURCE_WORDS = {"all": "", "teleop": "teleop ", "synthetic": "synthetic ", "import": "imported "}
"""Each choice of demonstrations as a sentence names it ("the stored imported demonstrations")."""


class NoTrainingData(ValueError):
    pass


@dataclass
class TrainingData:
    train: list[Scenario]
    test: list[Scenario]
    demos: dict[str, list[Demonstration]]
    demo_refs: list = field(default_factory=list)
    """Which demonstrations were used (store ids, or file names for a folder)."""
    source: str = "the stored demonstrations"

    unsplit: list[str] = field(default_factory=list)
    """Scenarios with demonstrations and no split: neither trained nor tested on (said at the start)."""

    def __post_init__(self):
        if not self.train:
            raise NoTrainingData("no training scenario has a demonstration to learn from"
                                 + _unsplit_hint(self.demos, self.test))

    @property
    def scenarios(self) -> list[Scenario]:
        return self.train + self.test

    def summary(self) -> str:
        n_train = sum(len(self.demos.get(s.id, [])) for s in self.train)
        n_test = sum(len(self.demos.get(s.id, [])) for s in self.test)
        out = (f"{len(self.train)} training scenarios ({n_train} demos), "
               f"{len(self.test)} test scenarios ({n_test} demos)")
        if self.unsplit:
            out += _unsplit_hint({sid: self.demos[sid] for sid in self.unsplit}, [])
        return out

    def fingerprint(self) -> str:
        """A digest of exactly what is learnt from and tested on: the scenarios (map pixels,
        thresholds and geometry, people, start, goal, split) and every demonstration's poses. A
        run keeps, with each checkpoint, the digest its epochs learnt from, so that a resume can
        tell when the data changed in between (``training.runner.execute_run``)."""
        h = hashlib.sha256()
        for scn in self.train + self.test:
            m = scn.map
            h.update(repr((scn.id, scn.split, scn.start, scn.goal, scn.pedestrians, scn.goal_tolerance,
                           m.resolution, tuple(m.origin), m.negate, m.occupied_thresh, m.free_thresh,
                           m.image.shape)).encode())
            h.update(np.ascontiguousarray(m.image).tobytes())
            for d in self.demos.get(scn.id, []):
                h.update(repr((d.id, d.db_id, d.volunteer, d.source)).encode())
                h.update(np.ascontiguousarray(d.poses, dtype=np.float64).tobytes())
        return h.hexdigest()

    @classmethod
    def from_store(cls, store, source: str = "all", volunteer: str | None = None) -> TrainingData:
        if source not in DEMO_SOURCES:
            raise ValueError(f"source: must be one of {', '.join(DEMO_SOURCES)}, got {source!r}")
        which = {"source": None if source == "all" else source, "volunteer": volunteer}
        demos_all = store.demos(**which)

        def excluded_in(train_ids):
            kept = {d.db_id for d in demos_all}
            return sum(d.scenario in train_ids and d.db_id not in kept
                       for d in store.demos(**which, include_excluded=True))

        return cls._split(store.scenarios(), demos_all, [d.db_id for d in demos_all], source, volunteer,
                          excluded_in, "store")

    @classmethod
    def from_folder(cls, root, source: str = "all", volunteer: str | None = None) -> TrainingData:
        """The folder's demonstrations less those its ``excluded.csv`` lists, as an import of it
        into a store would train on; ``source`` and ``volunteer`` filter as ``from_store``."""
        from storage.formats import read_dataset

        if source not in DEMO_SOURCES:
            raise ValueError(f"source: must be one of {', '.join(DEMO_SOURCES)}, got {source!r}")
        ds = read_dataset(root, refused="is not trained on")
        # an empty folder said only that no training scenario had a demonstration
        if not ds.scenarios:
            raise NoTrainingData(f"the folder {root} holds no scenarios to train on (no scenario file in its "
                                 "scenarios/)")
        if not ds.demos:
            raise NoTrainingData(f"the folder {root} holds no demonstrations to learn from (no demonstration file "
                                 "in its demos/)")

        def chosen(demos):
            return [d for d in demos
                    if (source == "all" or d.source == source) and (volunteer is None or d.volunteer == volunteer)]

        kept = chosen(ds.included_demos)

        def excluded_in(train_ids):
            return sum(d.scenario in train_ids and d.id in ds.excluded for d in chosen(ds.demos))

        return cls._split([s for _, s in sorted(ds.scenarios.items())], kept, [d.id for d in kept], source,
                          volunteer, excluded_in, str(root))

    @classmethod
    def _split(cls, scenarios, demos_all, refs_all, source, volunteer, count_excluded, where) -> TrainingData:
        """Training and test scenarios with their demonstrations; ``count_excluded(ids)``: how many
        demonstrations of those training scenarios the same choice excludes (asked only to say why
        nothing is left)."""
        demos: dict[str, list[Demonstration]] = {}
        for d in demos_all:
            demos.setdefault(d.scenario, []).append(d)
        train = [s for s in scenarios if s.split == "train" and demos.get(s.id)]
        test = [s for s in scenarios if s.split == "test" and demos.get(s.id)]
        unsplit = [s.id for s in scenarios if s.split not in ("train", "test") and demos.get(s.id)]
        train_ids = {s.id for s in train}
        refs = sorted(r for r, d in zip(refs_all, demos_all) if d.scenario in train_ids)
        of = f" of volunteer {volunteer}" if volunteer else ""
        what = ("a demonstration" if source == "all" else f"a {source} demonstration") + of
        if not train:
            why = []
            n_excluded = count_excluded({s.id for s in scenarios if s.split == "train"})
            if n_excluded:
                why.append(f"{n_excluded} such demonstration(s) of training scenarios are excluded")
            if test:
                why.append(f"{len(test)} test scenario(s) have some, and the test split is never trained on")
            raise NoTrainingData(f"no training scenario has {what} to learn from"
                                 + "".join(f"; {w}" for w in why) + _unsplit_hint(demos, test))
        # as a sentence names it ("learning from ...", a refused resume's "the data it trains on, ...")
        label = f"the stored {SOURCE_WORDS[source]}demonstrations{of}" if where == "store" else f"the folder {where}"
        out = cls(train, test, demos, refs, source=label)
        out.unsplit = unsplit
        return out


def _unsplit_hint(demos: dict[str, list], test: list[Scenario]) -> str:
    """Why demonstrations were not learnt from when their scenarios have no split (it is
    optional in a scenario file, and such a scenario is neither trained nor tested on)."""
    tested = {s.id for s in test}
    unsplit = sorted(sid for sid, ds in demos.items() if ds and sid not in tested)
    if not unsplit:
        return ""
    named = ", ".join(unsplit[:3]) + (f" and {len(unsplit) - 3} more" if len(unsplit) > 3 else "")
    return (f"; {len(unsplit)} scenario(s) with demonstrations have no split ({named}): only scenarios with "
            '"split": "train" are trained on (set it in the scenario file, or in the Editor)')


def path_nodes(path, scn: Scenario, step: float = RESAMPLE_STEP) -> np.ndarray:
    """Features ``(K, 5)`` at the path's 0.1 m samples."""
    pts = resample(path, step)
    return np.asarray(features_for(scn).at(pts), dtype=np.float32)


def node_weights(path_nodes_list, per_path_weight: float) -> np.ndarray:
    """Trapezoid weights of each path's samples, times a weight per path.

    Every interior node stands for 0.1 m of path and the ends for half of it.
    ``resample`` spaces a path of length L by L / ceil(L / 0.1), a little under
    0.1 m, so sum(weights * f) is the path's feature count up to that ratio
    (at most 0.1 m / L too much: 4.8% on a 1.05 m path, 0.6% at 17 m; the
    feature counts of the metrics and of RTIRL, ``planner.metrics``, are exact).
    Kept so: the bundled models and every measured result were trained with it.
    """
    out = []
    for n in path_nodes_list:
        w = np.full(len(n), RESAMPLE_STEP, dtype=np.float64)
        if len(n) > 1:
            w[0] = w[-1] = RESAMPLE_STEP / 2
        out.append(w * per_path_weight)
    return np.concatenate(out) if out else np.zeros(0)


def with_past_plans(nodes: np.ndarray, weights: np.ndarray, past, per_epoch: bool):
    """This epoch's planned nodes at half their weight, the ``past`` epochs'
    ``(nodes, weights)`` sharing the other half equally (a memory of recent plans).

    ``per_epoch``: each epoch's weights are first divided by their sum, so
    every epoch weighs the same however long its paths (D's data, GAN-RTIRL);
    otherwise they stay in path-length units (the NN signal of NN-RTIRL with
    ``plan_history``). No past: the inputs, unchanged.
    """
    if not past:
        return nodes, weights

    def unit(w):
        return w / w.sum() if per_epoch else w

    parts, ws = [nodes], [0.5 * unit(weights)]
    for n, w in past:
        parts.append(n)
        ws.append(0.5 * unit(w) / len(past))
    return np.concatenate(parts), np.concatenate(ws)
