"""A progress bar for the simulate/demo/reproduce verbs (silent when quiet).

On a terminal it is a click progress bar on stderr; when stderr is not a terminal (a log,
CI) it prints one line per step instead, so logs stay readable.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator

import click


@contextlib.contextmanager
def progress_callback(label: str, quiet: bool) -> Iterator[Callable[[str, int, int], None]]:
    """Yield ``callback(step_label, done, total)`` reporting progress on stderr."""
    if quiet:
        yield lambda *_: None
        return
    stream = sys.stderr  # click.get_text_stream is deprecated from click 8.5
    tty = stream.isatty()
    state: dict = {}
    try:
        def cb(step: str, done: int, total: int) -> None:
            if not tty:
                click.echo(f"{label}: [{done}/{total}] {step}", err=True)
                return
            bar = state.get("bar")
            if bar is None:
                bar = click.progressbar(length=total, label=label, file=stream, show_pos=True,
                                        item_show_func=lambda s: s)
                bar.__enter__()
                state["bar"] = bar
                state["done"] = 0
            bar.update(done - state["done"], step)
            state["done"] = done

        yield cb
    finally:
        if "bar" in state:
            state["bar"].__exit__(None, None, None)
