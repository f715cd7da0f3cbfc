"""The largest node budget and seed any command, page or API call takes, and the bounds of a
training run's epochs and node budget (no heavy imports: the command lines read them for their
options, the researcher page for its number fields, ``training.runner.create_run`` checks them).

A node budget is memory allocated up front (``planner/rrt.py``'s tree, neighbour buckets and
scratch arrays: 85 bytes a node): ``--nodes 99999999999`` asked for 8.5 TB and ended in numpy's
MemoryError; a million nodes is 85 MB, 50 times the largest budget the paper's comparison uses
(20000). A seed is stored in SQLite (signed 64 bits) and seeds torch as seed * 1000 + epoch (which
must fit its 64 bits; a seed of 2^64 failed a run at its first epoch)."""

MAX_NODES = 1_000_000
DEFAULT_NODES = 5000
"""The node budget a plan gets unless told otherwise: the paper's comparison, the training plans
(``training.budget.TRAIN_NODES``), a study's paths, Compare, ``ganrrt plan`` and ``eval``."""
MIN_STUDY_NODES = 100
"""The fewest nodes a study's paths take (``ganrrt study create``, the Studies tab)."""
MIN_NODES = 2
"""The fewest nodes a plan takes (the start and one more: fewer is no tree), in ``ganrrt plan`` and
``eval`` and the Compare and Evaluation tabs, which took 200 at the least (a QA pass found the bounds
of one budget differ); a study's paths take 100 at the least (MIN_STUDY_NODES), a training's 200 (MIN_TRAIN_NODES)."""
MAX_SEED = 2**32 - 1

MAX_EPOCHS = 500
"""The most epochs a training run (and GAN-RTIRL's pre-training of G) takes. An epoch takes about
6 s on the bundled data (README, "Speed"), so 500 are most of an hour, 17 times the default 30;
``--epochs 99999999999`` was taken, showed an ETA of 15 000 years, and its stored run's progress
bar and curves were drawn against that many epochs."""

MAX_RUNS = 50
"""The most plans per scenario a training epoch (R) or an evaluation (``--runs``) makes: the pages took
1-20 and 1-50 while the command lines took any number (an evaluation's time grows with it; the paper's
comparison uses 5, training 3)."""

MIN_TRAIN_NODES = 200
"""The smallest RRT* budget of the plans made while training, the researcher page's minimum, which
``ganrrt train`` now shares (it took ``--nodes 2``). Fewer nodes rarely reach a goal: on the tests'
small 6 m hall 200 did, 50 failed every plan, and an epoch whose plans all fail fails the run."""
