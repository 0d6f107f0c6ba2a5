"""The ``dbbcal`` command line.

The CLI only wires: every verb lives in its own module of this package, parses its
options, calls the Python API (:mod:`dbbcal.workflow`, the virtual cell
:mod:`dbbcal.simulate`) and prints or writes what it returns; what verbs share (the
progress bar, option decorators) is :mod:`dbbcal.cli.common`, and no verb imports
another (``tests/test_layering.py``). Verbs are imported lazily (only the one that
runs), so a slow import in one verb does not slow the others down, and ``dbbcal --help``
stays fast.

Exit codes (docs/formats.md): 0 success, 1 the computation failed, 2 bad input.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
import threading
import warnings

# The numerical work of every verb is many small matrix operations (6x6 SVDs, 4x4
# products over blocks of poses): BLAS threads only add overhead and, on a loaded
# machine, slowed them down up to 100x. One thread unless the user says otherwise; this
# must happen before numpy is first imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import click  # noqa: E402 (after the BLAS set-up above)
from click.utils import make_default_short_help  # noqa: E402

from dbbcal.errors import DbbcalError  # noqa: E402

# verb name -> "module:attribute" of its click command. Add a verb by adding a line.
_VERBS: dict[str, str] = {
    "robot": "dbbcal.cli.robot:robot",
    "identifiability": "dbbcal.cli.identifiability:identifiability",
    "circle": "dbbcal.cli.circle:circle",
    "calibrate": "dbbcal.cli.calibrate:calibrate",
    "compensate": "dbbcal.cli.compensate:compensate",
    "verify": "dbbcal.cli.verify:verify",
    "demo": "dbbcal.cli.demo:demo",
    "reproduce": "dbbcal.cli.reproduce:reproduce",
    "simulate": "dbbcal.cli.simulate:simulate",
    "import": "dbbcal.cli.import_:import_group",
    "design": "dbbcal.cli.design:design",
}
# verb name -> its one-line help, the first sentence of its docstring (what
# ``dbbcal --help`` lists without importing the verb; tests/cli/test_help.py checks it).
_SHORT_HELP: dict[str, str] = {
    "robot": "Robot models: presets, robot TOML files, forward kinematics.",
    "identifiability": ("Rank, identifiable and unidentifiable parameters of a campaign, at "
                        "the nominal model."),
    "circle": "Circular (ballbar) test figures.",
    "calibrate": "Calibrate the robot of a campaign from its circle tests (or a fleet of robots).",
    "compensate": "Correct the joint commands of a robot program with a calibrated model.",
    "verify": "Verify a calibration from measurements taken after compensation.",
    "demo": "Run the paper's experiment end to end on the virtual cell.",
    "reproduce": ("Recompute the paper's figures and tables and print them beside the "
                  "paper's values."),
    "simulate": "The virtual robot cell.",
    "import": "Import measurements recorded by other software.",
    "design": "Plan a ball-bar campaign for ROBOT (a preset name or a robot TOML file).",
}


class _LazyGroup(click.Group):
    """A click group whose sub-commands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(_VERBS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        target = _VERBS.get(cmd_name)
        if target is None:
            return None
        module_name, attr = target.split(":")
        return getattr(importlib.import_module(module_name), attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """The verbs with their one-line help from :data:`_SHORT_HELP`, shortened as click
        shortens a command's own, without importing any verb."""
        limit = formatter.width - 6 - max(len(name) for name in _VERBS)
        rows = [(name, make_default_short_help(_SHORT_HELP[name], limit))
                for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)

    def invoke(self, ctx: click.Context):
        from dbbcal.cli.common import reset_warnings  # lazy: tests/test_import_graph.py

        reset_warnings()
        try:
            with warnings.catch_warnings():
                warnings.showwarning = _show_warning
                return super().invoke(ctx)
        except DbbcalError as exc:
            click.echo(f"dbbcal: error: {exc}", err=True)
            sys.exit(exc.exit_code)
        except KeyboardInterrupt:
            # the run folder (if any) was aborted on the way out: nothing half-written stays
            click.echo("dbbcal: interrupted", err=True)
            sys.exit(130)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Python warnings (an open arc, an ignored column, numpy's) as one dbbcal message on
    stderr, without source lines; nothing with the verb's --quiet."""
    ctx = click.get_current_context(silent=True)
    while ctx is not None:
        if ctx.params.get("quiet"):
            return
        ctx = ctx.parent
    from dbbcal.cli.common import warn  # lazy: tests/test_import_graph.py

    kind = "" if issubclass(category, UserWarning) else f" ({category.__name__})"
    warn(str(message), f"warning{kind}")


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="dbbcal")
def main() -> None:
    """Calibrate serial robots from double-ball-bar circular tests.

    \b
    Examples:
      dbbcal demo --out demo-run           # the paper's experiment on a virtual cell
      dbbcal robot show epson-c4-a901      # a preset's parameters
      dbbcal circle evaluate P01.csv --length 150 --json

    Shell completion (bash): eval "$(_DBBCAL_COMPLETE=bash_source dbbcal)"
    """
    _terminate_cleanly()


def _terminate_cleanly() -> None:
    """SIGTERM ends the process through the normal exception path (exit 143), so that a
    run folder under way is removed instead of left behind."""
    def _raise(signum, frame):
        raise SystemExit(128 + signum)

    if threading.current_thread() is threading.main_thread():
        try:
            if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
                signal.signal(signal.SIGTERM, _raise)
        except (ValueError, OSError):  # pragma: no cover
            pass
