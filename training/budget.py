"""A training run's settings as the command line, the researcher page and the runner all take
them: the RRT* node budget of the plans made while training, the defaults, the largest seed (no
heavy imports: the command line reads them for its options)."""

from planner.limits import (
    DEFAULT_NODES,
    MAX_SEED,  # noqa: F401  (the largest training seed; planner/limits.py says why)
)

# The RRT* node budget of the plans made while training, and the evaluation's default (the
# comparison gives every planner the budget its models were selected with).
# Twice as many while training (so that fewer training plans are search misses
# that tell the cost update the wrong thing) was tried by cross-validation and
# not adopted: docs/results.md, "A larger training budget".
TRAIN_NODES = DEFAULT_NODES

RUN_DEFAULTS = {"epochs": 30, "seed": 0, "runs": 3, "nodes": TRAIN_NODES, "source": "all"}
"""What a new run takes for a setting left out (``ganrrt train``, ``runner.create_run``)."""

EARLY_STOP_PATIENCE = 3
"""Epochs in a row whose planned paths hardly changed class before a training stops early
(``TrainConfig.patience``; ``ganrrt train --no-early-stop`` and the Retraining tab's box turn it off)."""

PRETRAIN_GEN_EPOCHS = 10
"""GAN-RTIRL's epochs of G pre-trained by NN-RTIRL, the method's (``GanRtirlTrainer(pretrain_gen_epochs)``,
``ganrrt train --pretrain-epochs``; docs/gan-rtirl.md)."""


def whole_run_pretraining(method: str, epochs: int, pretrain_epochs: int | None = None) -> str | None:
    """What to tell a researcher whose GAN-RTIRL run pre-trains G for all its epochs (D never
    moves G: the model learns as NN-RTIRL's, under GAN-RTIRL's name); None for any other run.
    ``pretrain_epochs`` None: the method's default."""
    n = PRETRAIN_GEN_EPOCHS if pretrain_epochs is None else pretrain_epochs
    if method != "gan-rtirl" or n < epochs:
        return None
    return (f"G's pre-training by NN-RTIRL ({n} epochs) takes the whole run of {epochs}: D never moves G, so "
            f"the model learns as NN-RTIRL's. Give more than {n} epochs, or fewer pre-training epochs, for "
            "GAN-RTIRL's own training.")


FINAL_EVAL_RUNS = 3
"""Plans per test scenario with the registered weights when a training stores its model (the
registry's test columns: ``ganrrt models``, the Retraining tab)."""
