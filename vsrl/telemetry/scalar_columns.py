"""Buffer for time-series scalars, sent to rerun in columns instead of one log call per value.

One `rr.log(..., rr.Scalars(x))` costs about 30 us in rerun 0.41; a run logs ~8 series per
iteration, so row-wise logging alone would add ~0.25 ms to a 3 ms control iteration. Appending to
Python lists and sending every few dozen iterations with `send_columns` costs a few us per row.
"""

from __future__ import annotations

import numpy as np


class ScalarColumns:
    """Rows of (iteration, sim time [s], values (k,)) per entity, until `drain()`."""

    def __init__(self) -> None:
        self._rows: dict[str, tuple[list[int], list[float], list[tuple[float, ...]]]] = {}

    def add(self, entity: str, iteration: int, t: float, values) -> None:
        """values: a float or a (k,) sequence; k must stay the same for an entity."""
        its, ts, vals = self._rows.setdefault(entity, ([], [], []))
        its.append(int(iteration))
        ts.append(float(t))
        vals.append(tuple(np.atleast_1d(np.asarray(values, dtype=np.float64)).tolist()))

    def __len__(self) -> int:
        return sum(len(r[0]) for r in self._rows.values())

    def drain(self):
        """Yield (entity, iterations, times [s], rows of values) as lists and empty the buffer.

        Lists, not arrays: converting (which fails on rows of unequal width) is left to the
        caller, inside its failure guard.
        """
        rows, self._rows = self._rows, {}
        yield from ((entity, its, ts, vals) for entity, (its, ts, vals) in rows.items())
