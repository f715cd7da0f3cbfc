"""The largest node budget and seed any command, page or API call takes (no heavy imports: the
command lines read them for their options).

A node budget is memory allocated up front (``planner/rrt.py``'s tree, neighbour buckets and
scratch arrays: 85 bytes a node): ``--nodes 99999999999`` asked for 8.5 TB and ended in numpy's
MemoryError; a million nodes is 85 MB, 50 times the largest budget the paper's comparison uses
(20000). A seed is stored in SQLite (signed 64 bits) and seeds torch as seed * 1000 + epoch (which
must fit its 64 bits; a seed of 2^64 failed a run at its first epoch)."""

MAX_NODES = 1_000_000
MAX_SEED = 2**32 - 1
