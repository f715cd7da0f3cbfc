"""What a trainer learns from: training and test scenarios with their
demonstrations, and the demonstrations' nodes (0.1 m samples with features).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planner.metrics import RESAMPLE_STEP, resample
from planner.planners import features_for
from planner.scenario import Demonstration, Scenario

DEMO_SOURCES = ("all", "teleop", "synthetic", "import")


class NoTrainingData(ValueError):
    pass


@dataclass
class TrainingData:
    train: list[Scenario]
    test: list[Scenario]
    demos: dict[str, list[Demonstration]]
    demo_refs: list = field(default_factory=list)
    """Which demonstrations were used (store ids, or file names for a folder)."""
    source: str = "store"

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
        return (f"{len(self.train)} training scenarios ({n_train} demos), "
                f"{len(self.test)} test scenarios ({n_test} demos)")

    @classmethod
    def from_store(cls, store, source: str = "all", volunteer: str | None = None) -> TrainingData:
        if source not in DEMO_SOURCES:
            raise ValueError(f"source: must be one of {', '.join(DEMO_SOURCES)}, got {source!r}")
        demos_all = store.demos(source=None if source == "all" else source, volunteer=volunteer)
        demos: dict[str, list[Demonstration]] = {}
        for d in demos_all:
            demos.setdefault(d.scenario, []).append(d)
        train = [s for s in store.scenarios("train") if demos.get(s.id)]
        test = [s for s in store.scenarios("test") if demos.get(s.id)]
        refs = sorted(d.db_id for d in demos_all if d.scenario in {s.id for s in train})
        what = f"{source} demos" + (f" of volunteer {volunteer}" if volunteer else "")
        if not train:
            raise NoTrainingData(f"no training scenario has {what} to learn from" + _unsplit_hint(demos, test))
        return cls(train, test, demos, refs, source=f"store ({what})")

    @classmethod
    def from_folder(cls, root) -> TrainingData:
        from storage.formats import read_dataset

        ds = read_dataset(root)
        demos: dict[str, list[Demonstration]] = {}
        for d in ds.demos:
            demos.setdefault(d.scenario, []).append(d)
        train = [s for _, s in sorted(ds.scenarios.items()) if s.split == "train" and demos.get(s.id)]
        test = [s for _, s in sorted(ds.scenarios.items()) if s.split == "test" and demos.get(s.id)]
        refs = sorted(d.id for d in ds.demos if d.scenario in {s.id for s in train})
        return cls(train, test, demos, refs, source=str(root))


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
