"""A value remembered per live object: what one calibration computes from the same
campaign objects again and again (e.g. the sample context of each circle, which the fit
and every outcome of the calibration rebuild their observation blocks from) is made once
and kept only while its object lives.

:class:`ObjectMemo` keys on the object's identity (campaign objects are mutable
dataclasses, not hashable) through a weak reference, so an entry goes when its object
goes and an id reused by a later object never finds it. Each entry also keeps the inputs
it was made from: it is handed back only while the object still holds the very same
ones (the same array objects, by identity; other values equal), so an object whose
fields were reassigned is computed afresh.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["ObjectMemo"]


def _same(a, b) -> bool:
    """The same input: the same array object, or equal other values (None, numbers)."""
    if a is b:
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return False
    return type(a) is type(b) and a == b


class ObjectMemo:
    """Values made from objects, one per live object (module docstring)."""

    def __init__(self) -> None:
        self._entries: dict[int, tuple[weakref.ref, tuple, Any]] = {}

    def __len__(self) -> int:
        return len(self._entries)

    def get(self, owner, inputs: tuple, make: Callable[[], Any]):
        """The value ``make()`` gave for ``owner`` when it held ``inputs``; made now (and
        kept while ``owner`` lives) when there is none or ``owner``'s inputs changed."""
        key = id(owner)
        entry = self._entries.get(key)
        if (entry is not None and entry[0]() is owner and len(entry[1]) == len(inputs)
                and all(_same(a, b) for a, b in zip(entry[1], inputs, strict=True))):
            return entry[2]
        value = make()
        try:
            ref = weakref.ref(owner, self._forget(key))
        except TypeError:             # an object without weak references is not kept
            return value
        self._entries[key] = (ref, inputs, value)
        return value

    def _forget(self, key: int) -> Callable[[weakref.ref], None]:
        entries = self._entries

        def forget(ref: weakref.ref) -> None:
            entry = entries.get(key)
            if entry is not None and entry[0] is ref:
                del entries[key]

        return forget

    def clear(self) -> None:
        """Forget every value."""
        self._entries.clear()
