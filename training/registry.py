"""From stored model records to cost models the planner can use.

The store keeps a model as (kind, params, weights bytes). This module is the
one place that knows how each kind turns back into a
:class:`planner.costs.CostModel`, and which planner each kind drives.
"""

from __future__ import annotations

import json

import numpy as np

from planner.costs import DEFAULT_FLOOR, LinearFeatureCost, NetworkCost

PLANNER_FOR_KIND = {"rtirl": "rtirl", "nn-rtirl": "nn-rrt*", "gan-rtirl": "gan-rrt*"}
KIND_FOR_PLANNER = {v: k for k, v in PLANNER_FOR_KIND.items()}


class ModelNotFound(LookupError):
    pass


class ModelFeaturesChanged(ValueError):
    """A stored model was trained on other feature definitions than the
    code computes now: its weights would read different numbers."""


def linear_weights_bytes(weights) -> bytes:
    """RTIRL's weights as stored (JSON floats): what ``cost_model_from_record`` reads back."""
    return json.dumps([float(w) for w in np.asarray(weights, dtype=np.float64)]).encode()


def cost_model_from_record(rec: dict):
    """A CostModel for a stored model record (see ``Store.model``)."""
    kind = rec["kind"]
    if kind in PLANNER_FOR_KIND:
        from planner.features import feature_params_mismatch

        changed = feature_params_mismatch(rec["params"].get("feature_params"))
        if changed:
            what = ", ".join(f"{k} {a!r} (now {b!r})" for k, (a, b) in changed.items())
            raise ModelFeaturesChanged(
                f"model {rec.get('ref', rec.get('id', kind))} was trained on other feature definitions: {what}; "
                f"train a new one (`ganrrt train --method {kind}`) or import a current one")
    if kind == "rtirl":
        w = np.array(json.loads(bytes(rec["weights"]).decode()), dtype=np.float64)
        return LinearFeatureCost(w, floor=float(rec["params"].get("floor", DEFAULT_FLOOR)))
    if kind in ("nn-rtirl", "gan-rtirl"):
        from training.networks import CostNet, load_state_dict_bytes

        net = CostNet(hidden=int(rec["params"].get("hidden", 10)), floor=float(rec["params"].get("floor", DEFAULT_FLOOR)))
        load_state_dict_bytes(net, bytes(rec["weights"]))
        return NetworkCost(net.to_numpy())
    raise ValueError(f"model {rec.get('ref', rec.get('id'))}: unknown kind {kind!r}")


def resolve_model(store, planner: str, ref=None) -> tuple[object, dict]:
    """(cost model, record) for a learned planner: the model ``ref`` (id or
    'kind:version') or the kind's active model."""
    kind = KIND_FOR_PLANNER.get(planner)
    if kind is None:
        raise ValueError(f"planner {planner!r} does not use a learned model")
    if ref is not None:
        rec = store.model(ref)
        if rec is None:
            raise ModelNotFound(f"no stored model {ref!r} (see `ganrrt models`)")
        if rec["kind"] != kind:
            raise ValueError(f"model {rec['ref']} is a {rec['kind']} model; planner {planner!r} needs a {kind} model")
    else:
        rec = store.active_model(kind)
        if rec is None:
            raise ModelNotFound(f"no {kind} model is stored for planner {planner!r}; "
                                f"train one with `ganrrt train --method {kind}`")
    return cost_model_from_record(rec), rec
