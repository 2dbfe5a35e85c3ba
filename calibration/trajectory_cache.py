"""The trajectories the fitting simulator has computed, kept for the parameter sets the
optimiser asks for again.

A calibration evaluates many parameter sets more than once: each candidate's fit and each
restart starts from the same points, and their finite-difference Jacobians step from them
alike (docs/performance.md, "The same parameter sets again"). A trajectory of the compiled
plant is a function of its ``PlantParams`` bytes, the run's voltages and start and the
sample period alone (each is computed in a plant of its own, models.compiled.run_sets),
so for one batch of runs the bytes are the key, and a kept trajectory is the same bits
the plant would compute again.

Written here rather than with functools.lru_cache: the key is one row of a batch of
parameter sets, the batch is computed in one call for all the rows not kept, and the
bound is on the bytes kept, not on the count.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable

import numpy as np

from models.compiled import ParameterSets

#: the most bytes of trajectories a batch of runs keeps (the least recently used go first)
BUDGET_BYTES = 128 * 2**20


class TrajectoryCache:
    """Trajectories of one batch of runs by the parameter set that made them.

    Parameters
    ----------
    budget : int, optional
        The most bytes of trajectories kept (default :data:`BUDGET_BYTES`).

    Attributes
    ----------
    hits, misses : int
        Parameter sets asked for that were kept (or asked for twice in one call), and
        those simulated.
    kept_bytes : int
        The bytes of trajectories kept now.
    """

    def __init__(self, budget: int = BUDGET_BYTES):
        self.budget = budget
        self.kept_bytes = 0
        self.hits = 0
        self.misses = 0
        self._kept: OrderedDict[bytes, np.ndarray] = OrderedDict()

    def __len__(self) -> int:
        return len(self._kept)

    def trajectories(self, sets: ParameterSets,
                     compute: Callable[[ParameterSets], np.ndarray]) -> np.ndarray:
        """The trajectories of every parameter set of ``sets``, shape (S, ...): the kept
        ones, and ``compute`` of a :class:`ParameterSets` of the others (each distinct set
        once), whose results are then kept.

        Parameters
        ----------
        sets : ParameterSets
            S parameter sets.
        compute : callable
            Takes a ParameterSets of S' sets and returns their trajectories, shape (S', ...).

        Returns
        -------
        ndarray
            A new array (the kept trajectories are copied into it, never shared).
        """
        keys = [sets.row(s) for s in range(sets.count)]
        found = [self._get(key) for key in keys]
        first: dict[bytes, int] = {}
        for s, (key, value) in enumerate(zip(keys, found, strict=True)):
            if value is None and key not in first:
                first[key] = s
        self.hits += sets.count - len(first)
        self.misses += len(first)
        computed = {}
        if first:
            rows = compute(sets.subset(list(first.values())))
            for key, row in zip(first, rows, strict=True):
                computed[key] = row
                self._put(key, row)
        shape = next(v for v in (*found, *computed.values()) if v is not None).shape
        out = np.empty((sets.count, *shape))
        for s, (key, value) in enumerate(zip(keys, found, strict=True)):
            out[s] = computed[key] if value is None else value
        return out

    def _get(self, key: bytes) -> np.ndarray | None:
        value = self._kept.get(key)
        if value is not None:
            self._kept.move_to_end(key)
        return value

    def _put(self, key: bytes, value: np.ndarray) -> None:
        if value.nbytes > self.budget:
            return
        kept = value.copy()
        kept.flags.writeable = False
        self._kept[key] = kept
        self.kept_bytes += kept.nbytes
        while self.kept_bytes > self.budget:
            _, old = self._kept.popitem(last=False)
            self.kept_bytes -= old.nbytes


__all__ = ["BUDGET_BYTES", "TrajectoryCache"]
