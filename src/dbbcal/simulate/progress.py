"""A progress bar for the simulate/demo/reproduce verbs (silent when quiet)."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

import click


@contextlib.contextmanager
def progress_callback(label: str, quiet: bool) -> Iterator[Callable[[str, int, int], None]]:
    """Yield ``callback(step_label, done, total)`` driving a click progress bar on stderr."""
    if quiet:
        yield lambda *_: None
        return
    state: dict = {}
    try:
        def cb(step: str, done: int, total: int) -> None:
            bar = state.get("bar")
            if bar is None:
                bar = click.progressbar(length=total, label=label, file=click.get_text_stream(
                    "stderr"), show_pos=True, item_show_func=lambda s: s)
                bar.__enter__()
                state["bar"] = bar
                state["done"] = 0
            bar.update(done - state["done"], step)
            state["done"] = done

        yield cb
    finally:
        if "bar" in state:
            state["bar"].__exit__(None, None, None)
