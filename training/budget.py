"""The RRT* node budget of the plans made while training (no heavy imports:
the command line reads it for its defaults)."""

# The evaluation budget of the comparison (every planner gets 5000 nodes).
# Twice as many while training (so that fewer training plans are search misses
# that tell the cost update the wrong thing) was tried by cross-validation and
# not adopted: docs/results.md, "A larger training budget".
TRAIN_NODES = 5000
