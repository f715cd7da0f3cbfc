"""What a process keeps derived from each scenario (its feature grid, cost grids, workspace):
for as long as the scenario lives, and for the ``SCENARIOS_KEPT`` scenarios used last.

Every grid was kept for every scenario a process had touched: about 3-5 MB a scenario (the five
feature grids 1.7 MB at the bundled 324 x 257 cells, the workspace 0.75 MB, a cost grid 0.67 MB
per model), so a training on 1000 scenarios held 8 GB in its three processes and was still
growing (a QA pass). Past the bound, the least recently used scenario's entry goes and is computed
again when needed (features: about 25 ms a scenario); the bundled 100 all stay. The store keeps its
parsed scenarios and maps (each map with its occupancy and clearance grids) under the same bound:
a server that had shown 1000 scenarios held 1.2 GB of them (a QA pass).
"""

from __future__ import annotations

import os
import threading
import weakref
from collections.abc import Callable
from typing import Generic, TypeVar


def _kept_from_environment(default: int = 128) -> int:
    raw = os.environ.get("GANRRT_SCENARIOS_KEPT", "").strip()
    if not raw:
        return default
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"GANRRT_SCENARIOS_KEPT: a whole number of at least 1, not {raw!r}")
    return n


SCENARIOS_KEPT = _kept_from_environment()
"""Scenarios whose derived grids a process keeps at once: 128 (about 0.5 GB at the bundled map size),
or ``GANRRT_SCENARIOS_KEPT`` from the environment. Past it, each epoch of a training computes the
grids of the scenarios it plans again, about 18 ms a scenario (``bench/scenario_memory.py``): a
machine with memory to spare may keep more."""

K = TypeVar("K")
V = TypeVar("V")


class ScenarioCache(Generic[K, V]):
    """A cache of at most ``size`` entries, least recently used out first. Weak-keyed (an entry
    goes with its scenario) unless ``weak_keys`` is False: the store's, keyed by scenario id and
    map name. Thread-safe (the web server plans from several threads)."""

    def __init__(self, size: int = SCENARIOS_KEPT, *, weak_keys: bool = True) -> None:
        self.size = int(size)
        self._entries: weakref.WeakKeyDictionary[K, V] | dict[K, V] = (
            weakref.WeakKeyDictionary() if weak_keys else {})
        self._lock = threading.Lock()

    def get(self, key: K) -> V | None:
        with self._lock:
            value = self._entries.pop(key, None)
            if value is not None:
                self._entries[key] = value  # to the end: used last
            return value

    def put(self, key: K, value: V) -> V:
        with self._lock:
            self._entries.pop(key, None)
            self._entries[key] = value
            while len(self._entries) > self.size:
                del self._entries[next(iter(self._entries))]
        return value

    def get_or_make(self, key: K, make: Callable[[], V]) -> V:
        """The entry of ``key``, made (outside the lock: seconds for a big map) if missing."""
        value = self.get(key)
        return value if value is not None else self.put(key, make())

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, key: K) -> bool:
        return key in self._entries
