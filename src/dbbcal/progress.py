"""The one progress protocol of dbbcal: ``progress(label, done, total)``.

Every function that does long work takes ``progress`` (None: silent) and calls it after
each unit of work:

* ``label``: what was just done (a circle's name, "drawing set-up pages");
* ``done``: how many units of this step are done (1, 2, ... ``total``);
* ``total``: how many units the step has, or None when that is not known in advance
  (a solver iteration, a note): then ``label`` is a whole line of text, e.g.
  ``"LM iteration 3: ||r|| 0.0123"``, and ``done`` counts the lines (0 for a note).

The command line shows it as a progress bar on a terminal and as lines in a log
(:func:`dbbcal.cli.common.progress_reporter`); a notebook can pass any callable, e.g.
``lambda label, done, total: print(label, done, total)``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

__all__ = ["Progress", "note", "track"]

Progress = Callable[[str, int, "int | None"], None]
"""``progress(label, done, total)``: see the module docstring."""

T = TypeVar("T")


def track(items: Iterable[T], label: str, progress: Progress | None) -> Iterator[T]:
    """Yield ``items``, reporting ``progress(label, k, n)`` after the k-th of n."""
    items = list(items)
    n = len(items)
    for k, item in enumerate(items, start=1):
        yield item
        if progress is not None:
            progress(label, k, n)


def note(progress: Progress | None, text: str, done: int = 0) -> None:
    """Report one line of text (``progress(text, done, None)``), if anyone listens."""
    if progress is not None:
        progress(text, done, None)
