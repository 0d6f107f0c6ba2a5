"""The import graph of ``src/dbbcal`` follows the layers of the data flow:

    errors, fileio, presets -> kinematics, metrology, plots -> campaign -> identification
        -> design, compensation -> workflow -> report (renders given results), simulate
        (uses the workflow) -> cli (wiring)

The cli is wiring only: no verb imports another (shared wiring is ``dbbcal.cli.common``),
and from the computing layers a cli module takes only types, constants and file
readers/writers (:func:`test_cli_verbs_are_wiring_only`).

Every import counts, also the lazy ones inside functions (read with :mod:`ast`, nothing is
imported). Rules whose code does not obey them yet keep the list of today's offenders:
a rule then fails on any *new* offender and is marked xfail (non-strict) while known ones
remain; once the list is empty in the code the rule simply passes (and fails on the next
offender). Remove an entry from a KNOWN_* list when its move has landed.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
from pathlib import Path

import pytest

from source_ast import parsed

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = SRC / "dbbcal"
MAX_LINES = 500

LAYER = {"errors": 0, "fileio": 0, "csv_core": 0, "presets": 0, "progress": 0,
         "kinematics": 1,
         "metrology": 1, "plots": 1,
         "campaign": 2, "identification": 3, "design": 4, "compensation": 4,
         "workflow": 5, "api": 5, "report": 6, "simulate": 6, "cli": 7,
         "__main__": 8}
"""Layer of each top-level part of the package: a module may import its own layer and
the layers below, never above."""

COMPUTING_PARTS = ("campaign", "identification", "design", "compensation", "metrology")
"""The parts that compute below the workflow."""
RENDERERS = {"dbbcal.metrology.polar_plot"}
"""Modules outside report/ that only draw (report/ may use them)."""
CLI_SHARED = {"dbbcal.cli", "dbbcal.cli.common", "dbbcal.cli._common", "dbbcal.cli.options",
              "dbbcal.cli.output"}
"""The cli modules every verb may import (shared wiring); a verb imports no other verb."""

KNOWN_REPORT_COMPUTES: set = set()
"""report/ computing (residuals, circle fits, ISO 230-2) or reading files itself, as of
the first version: issue 13's report work moves it to the workflow."""
KNOWN_UPWARD: set = set()
"""Empty: the result objects' ``write`` methods write data only; the report folder is
:func:`dbbcal.report.folders.write_report`'s (issue 12)."""
KNOWN_SIMULATE_REPORT: set = set()
KNOWN_CLI_SIBLINGS: set = set()
KNOWN_LONG: set = set()


def _module_name(path: Path, src: Path = SRC) -> str:
    parts = list(path.relative_to(src).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path, src: Path = SRC) -> list[tuple[str, str | None]]:
    """``(module, name)`` of every dbbcal import of a file (name None for ``import m``)."""
    mod = _module_name(path, src)
    package = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
    out = []
    for node in ast.walk(parsed(path)):
        if isinstance(node, ast.Import):
            out += [(a.name, None) for a in node.names if a.name.split(".")[0] == "dbbcal"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] == "dbbcal":
                out += [(target, a.name) for a in node.names]
    return out


def _graph() -> dict[str, list[tuple[str, str | None]]]:
    return {_module_name(p): _imports(p) for p in sorted(PKG.rglob("*.py"))}


def _part(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def _is_module(target: str, name: str) -> bool:
    try:
        importlib.import_module(f"{target}.{name}")
    except ImportError:
        return False
    return True


def _is_result_type(target: str, name: str) -> bool:
    """A data or result type (a dataclass, an exception or warning): report/ may import
    these to read the results it renders; functions, models and modules are computation."""
    obj = getattr(importlib.import_module(target), name, None)
    return inspect.isclass(obj) and (dataclasses.is_dataclass(obj)
                                     or issubclass(obj, Exception | Warning))


def _ratchet(found: set, known: set, rule: str) -> None:
    new = sorted(found - known)
    assert not new, f"{rule}: new offender(s) {new}"
    if found:
        pytest.xfail(f"{rule}: {len(found)} known offender(s) remain: {sorted(found)}")


def test_lower_layers_do_not_import_higher_ones():
    found = set()
    for mod, imports in _graph().items():
        own = LAYER.get(_part(mod) or "", None)
        if own is None:
            continue
        for target, name in imports:
            part = _part(target)
            if part is not None and LAYER.get(part, 0) > own:
                found.add((mod, target if name is None else f"{target}.{name}"))
    _ratchet(found, KNOWN_UPWARD, "imports against the layers")


def test_report_imports_no_computation():
    found = set()
    for mod, imports in _graph().items():
        if _part(mod) != "report":
            continue
        for target, name in imports:
            # the workflow sits below report: what report takes from it (the outcomes of
            # a result) is the layering the issue asks for
            if _part(target) not in (*COMPUTING_PARTS, "simulate"):
                continue
            if target in RENDERERS:
                continue
            if name is None or _is_module(target, name):
                found.add((mod, target if name is None else f"{target}.{name}"))
            elif not _is_result_type(target, name):
                found.add((mod, f"{target}.{name}"))
    _ratchet(found, KNOWN_REPORT_COMPUTES, "report/ imports computation")


PLOTS_MAY_USE = {"dbbcal.errors", "dbbcal.fileio", "dbbcal.safe_names"} | RENDERERS
"""What dbbcal.plots (figures of plain arrays, used by the workflow's ``plot_*`` methods
and by the report) may import besides itself: it only draws."""


def test_plots_only_draw():
    found = {(mod, target) for mod, imports in _graph().items() if _part(mod) == "plots"
             for target, _ in imports
             if _part(target) != "plots" and target not in PLOTS_MAY_USE}
    assert not found, f"dbbcal.plots imports computation: {sorted(found)}"


def test_simulate_does_not_import_report():
    found = {(mod, target) for mod, imports in _graph().items() if _part(mod) == "simulate"
             for target, _ in imports if _part(target) == "report"}
    _ratchet(found, KNOWN_SIMULATE_REPORT, "simulate imports report")


def test_cli_verbs_import_no_other_verb():
    found = set()
    for mod, imports in _graph().items():
        if _part(mod) != "cli" or mod in CLI_SHARED:
            continue
        for target, name in imports:
            full = target if name is None or not _is_module(target, name) else f"{target}.{name}"
            if _part(full) == "cli" and full != mod and full not in CLI_SHARED:
                found.add((mod, full))
    _ratchet(found, KNOWN_CLI_SIBLINGS, "a cli verb imports another verb")


def test_no_module_over_500_lines():
    found = set()
    for p in sorted(PKG.rglob("*.py")):
        if len(p.read_text(encoding="utf-8").splitlines()) > MAX_LINES:
            found.add(p.relative_to(SRC).as_posix())
    _ratchet(found, KNOWN_LONG, f"modules over {MAX_LINES} lines")


def test_the_graph_sees_lazy_and_relative_imports(tmp_path):
    """The reader finds imports inside functions and resolves relative ones (so the rules
    above can fail)."""
    pkg = tmp_path / "dbbcal" / "report"
    pkg.mkdir(parents=True)
    f = pkg / "x.py"
    f.write_text("def f():\n    from dbbcal.identification.identify import identify\n"
                 "    from . import figures\n    import dbbcal.simulate.robot\n")
    assert _imports(f, tmp_path) == [("dbbcal.identification.identify", "identify"),
                                     ("dbbcal.report", "figures"),
                                     ("dbbcal.simulate.robot", None)]
    assert not _is_result_type("dbbcal.identification.identify", "identify")
    assert _is_result_type("dbbcal.identification.identify", "CalibrationResult")


CLI_API_PARTS = (*COMPUTING_PARTS, "kinematics")
"""The computing layers below the workflow: a cli module takes from them only types and
file input/output (:func:`test_cli_verbs_are_wiring_only`)."""
FILE_IO_PREFIXES = ("read_", "write_", "load_")


def _is_wiring_name(target: str, name: str) -> bool:
    """What a cli module may import from the computing parts or ``kinematics``:
    a data or result type (:func:`_is_result_type`), a constant (no callable), or a
    reader or writer of a file format (``read_*``, ``write_*``, ``load_*``, documented in
    docs/formats.md): parsing and formatting the documented files is wiring, computing
    with their contents is not."""
    obj = getattr(importlib.import_module(target), name, None)
    if obj is None:
        return False
    if not callable(obj):
        return True
    return name.startswith(FILE_IO_PREFIXES) or _is_result_type(target, name)


def test_cli_verbs_are_wiring_only():
    """A cli module (verb or shared wiring) computes nothing: it parses options, builds
    a config, calls the API and prints or writes what it returns.

    The rule, on the import graph: from the computing parts (:data:`COMPUTING_PARTS`) and
    ``dbbcal.kinematics`` a cli module imports only data and result types, constants and
    the readers/writers of the file formats (:func:`_is_wiring_name`); never a module as
    such (``import dbbcal.identification.identify`` or ``from dbbcal.metrology import
    circle``) and never a function that computes (an identification, a circle fit, an
    inverse kinematics, an ISO figure, a design): those are reached through the API, the
    top-level ``dbbcal`` names and :mod:`dbbcal.workflow`. The virtual cell
    (:mod:`dbbcal.simulate`) and the renderers (:mod:`dbbcal.report`,
    :data:`RENDERERS`) sit above the workflow and are used as they are; methods of the
    objects the API returns (``model.fk``) are not imports and not checked here.
    """
    found = set()
    for mod, imports in _graph().items():
        if _part(mod) != "cli":
            continue
        for target, name in imports:
            if _part(target) not in CLI_API_PARTS or target in RENDERERS:
                continue
            if name is None or _is_module(target, name) or not _is_wiring_name(target, name):
                found.add((mod, target if name is None else f"{target}.{name}"))
    assert not found, f"cli modules import computation: {sorted(found)}"


def test_the_wiring_rule_tells_types_io_and_computation_apart():
    assert _is_wiring_name("dbbcal.compensation.joint_correction", "read_program_csv")
    assert _is_wiring_name("dbbcal.compensation.joint_correction", "CompensationResult")
    assert _is_wiring_name("dbbcal.campaign.paper_campaign", "PAPER_CENTRES_MM")
    assert not _is_wiring_name("dbbcal.compensation.joint_correction", "compensate_program")
    assert not _is_wiring_name("dbbcal.metrology.evaluation", "evaluate_circle")
    assert not _is_wiring_name("dbbcal.identification.identify", "calibrate_campaign")
