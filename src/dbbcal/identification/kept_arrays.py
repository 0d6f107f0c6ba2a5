"""A bounded cache of the last arrays an observation model computed, by key.

:class:`~dbbcal.identification.observations.ObservationModel` keeps the tool positions
and the effective joints of the last parameter vector it evaluated (a solver asks for
them several times at one point). Cross-validation fits the set-ups of several folds
together, each fold at its own parameter vector, then predicts each fold's held-out
readings: for the length of that, :meth:`KeptArrays.holding` keeps those of every fold
of the batch.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterator
from contextlib import contextmanager

__all__ = ["KeptArrays"]


class KeptArrays:
    """The last :attr:`capacity` values stored (one outside :meth:`holding`), by key
    (hashable; two keys that compare equal name the same value). Values are handed back
    as stored (keep them read-only)."""

    def __init__(self) -> None:
        self.capacity = 1
        self._items: OrderedDict = OrderedDict()

    def __len__(self) -> int:
        return len(self._items)

    def get(self, key: Hashable):
        """The value stored under ``key`` (now the most recent), or None."""
        got = self._items.get(key)
        if got is not None:
            self._items.move_to_end(key)
        return got

    def find(self, match: Callable[[object], bool]):
        """The most recent value for which ``match`` is true, or None."""
        return next((v for v in reversed(self._items.values()) if match(v)), None)

    def put(self, key: Hashable, value) -> None:
        """Store ``value`` under ``key``, dropping the oldest beyond :attr:`capacity`."""
        self._items[key] = value
        self._items.move_to_end(key)
        self._trim()

    def _trim(self) -> None:
        while len(self._items) > self.capacity:
            self._items.popitem(last=False)

    @contextmanager
    def holding(self, n: int) -> Iterator[None]:
        """Keep at least the last ``n`` values until the block ends (then the capacity it
        had, the most recent values)."""
        before = self.capacity
        self.capacity = max(before, int(n))
        try:
            yield
        finally:
            self.capacity = before
            self._trim()
