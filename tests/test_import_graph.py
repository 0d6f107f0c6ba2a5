"""The headers of ``src/dbbcal`` say what each module needs (issue 27, item 3).

Read with :mod:`ast` (nothing of dbbcal is imported to build the graph):

- no import cycle among dbbcal's modules, counting every import that runs when a module is
  imported (module top, also under ``if``/``try``; an import of ``dbbcal.a.b`` also runs
  the package ``dbbcal.a``) and the deliberate lazy ones below;
- an import inside a function is deliberate: of dbbcal's own modules only those listed in
  :data:`LAZY_OWN` (at most 20, each with its reason), of other packages only those named
  in :data:`LAZY_PACKAGES`. Everything else sits at the module top.

This file is the one place where the lazy imports are listed (docs/architecture.md).
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

from source_ast import parsed

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = SRC / "dbbcal"
MAX_LAZY_OWN = 20

LAZY_PACKAGES: dict[str, str] = {
    "matplotlib": "figures only: about 0.3 s to import and a backend to set up, paid by "
                  "the runs that draw (reports, plot_* methods), not by every import",
    "numba": "the compiled kinematics kernels (dbbcal.kinematics.fk_compiled): loaded and "
             "compiled when a batch is large enough to repay it, not at import",
    "dask": "the optional extra dbbcal[dask]: only the runs given a dask scheduler need it",
    "yourdfpy": "the optional extra dbbcal[urdf]: only URDF import needs it",
    "lxml": "installed with yourdfpy (dbbcal[urdf]): only URDF export needs it",
    "scipy.signal": "only the virtual cell's second-order servo filters with it, and it "
                    "loads scipy.stats (about 0.7 s CPU more than the rest of scipy that "
                    "dbbcal uses): every verb, --help included, would pay it",
}
"""Packages (or subpackages) imported inside functions, each with why it is lazy; every
other import (the standard library, numpy, the rest of scipy, click, tomli-w, pillow) sits
at the module top."""

_CLI_STAYS_CHEAP = ("dbbcal.cli loads click and dbbcal.errors only: it sets the BLAS "
                    "thread variables before numpy is first imported, and dbbcal.cli.common "
                    "loads numpy (through dbbcal.fileio)")
LAZY_OWN: dict[tuple[str, str, str], str] = {
    ("dbbcal.cli", "_LazyGroup.invoke", "dbbcal.cli.common"): _CLI_STAYS_CHEAP,
    ("dbbcal.cli", "_show_warning", "dbbcal.cli.common"): _CLI_STAYS_CHEAP,
}
"""``(importing module, function, imported module)`` of each in-function import of a
dbbcal module, with why it cannot sit at the module top."""


def module_name(path: Path, src: Path = SRC) -> str:
    parts = list(path.relative_to(src).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


class _Import:
    """One import statement: where it stands and what it loads."""

    def __init__(self, module: str, function: str | None, targets: list[str], line: int):
        self.module, self.function, self.targets, self.line = module, function, targets, line


def _targets(node: ast.Import | ast.ImportFrom, module: str, is_package: bool,
             modules: set[str]) -> list[str]:
    """The modules an import statement loads (``from a import b`` loads ``a.b`` when that
    is a module, else ``a``)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    base = node.module or ""
    if node.level:
        package = module.split(".") if is_package else module.split(".")[:-1]
        package = package[:len(package) - node.level + 1]
        base = ".".join(package + ([base] if base else []))
    out = []
    for alias in node.names:
        full = f"{base}.{alias.name}"
        out.append(full if full in modules else base)
    return out


def _walk(tree: ast.Module):
    """``(node, qualified name of the enclosing function or None)`` for every import of a
    module; the body of a class counts as module top (it runs at import)."""
    def visit(node, prefix: str, in_function: bool):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                yield child, prefix if in_function else None
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda,
                                    ast.ClassDef)):
                name = prefix + ("." if prefix else "") + getattr(child, "name", "<lambda>")
                yield from visit(child, name, in_function or not isinstance(child, ast.ClassDef))
            else:
                yield from visit(child, prefix, in_function)
    yield from visit(tree, "", False)


def _is_type_checking(tree: ast.Module) -> set[int]:
    """Line numbers of the imports under ``if TYPE_CHECKING:`` (they never run)."""
    lines = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for sub in node.body:
                for inner in ast.walk(sub):
                    if isinstance(inner, (ast.Import, ast.ImportFrom)):
                        lines.add(inner.lineno)
    return lines


def read_imports(pkg: Path = PKG, src: Path = SRC) -> list[_Import]:
    """Every import statement of the package's modules (``from __future__`` and those under
    ``TYPE_CHECKING`` left out)."""
    paths = sorted(pkg.rglob("*.py"))
    modules = {module_name(p, src) for p in paths}
    out = []
    for path in paths:
        mod = module_name(path, src)
        tree = parsed(path)
        typing_only = _is_type_checking(tree)
        for node, function in _walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module == "__future__":
                continue
            if node.lineno in typing_only:
                continue
            targets = _targets(node, mod, path.name == "__init__.py", modules)
            out.append(_Import(mod, function, targets, node.lineno))
    return out


def _own(target: str) -> bool:
    return target.split(".")[0] == "dbbcal"


def _loaded(target: str, importer: str) -> list[str]:
    """The dbbcal modules that importing ``target`` runs, seen from ``importer``: the
    target and its packages, except the packages ``importer`` itself sits in (those run
    before it) unless one of them is the target itself (``from dbbcal.workflow import x``
    in a module of ``dbbcal.workflow`` needs that package's names)."""
    parts = target.split(".")
    own_packages = {".".join(importer.split(".")[:k]) for k in range(1, importer.count(".") + 1)}
    packages = [".".join(parts[:k]) for k in range(1, len(parts))]
    return [m for m in (*packages, target) if m != importer
            and (m == target or m not in own_packages)]


def graph(imports: list[_Import], with_lazy: bool) -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {}
    for imp in imports:
        if imp.function is not None and not with_lazy:
            continue
        for target in imp.targets:
            if _own(target):
                edges.setdefault(imp.module, set()).update(_loaded(target, imp.module))
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(edges):
        if v not in index:
            strong(v)
    return sorted(found)


def lazy_own(imports: list[_Import]) -> dict[tuple[str, str, str], int]:
    """``(module, function, target)`` of each in-function dbbcal import, with its count."""
    out: dict[tuple[str, str, str], int] = {}
    for imp in imports:
        if imp.function is None:
            continue
        for target in imp.targets:
            if _own(target):
                key = (imp.module, imp.function, target)
                out[key] = out.get(key, 0) + 1
    return out


def lazy_packages(imports: list[_Import], listed=()) -> dict[str, list[str]]:
    """Each non-dbbcal package imported inside a function, with where: by the entry of
    ``listed`` it falls under (``scipy.signal.windows`` under ``scipy.signal``), else by
    its top-level name."""
    out: dict[str, list[str]] = {}
    for imp in imports:
        if imp.function is None:
            continue
        for target in imp.targets:
            if _own(target):
                continue
            key = next((name for name in listed
                        if target == name or target.startswith(name + ".")),
                       target.split(".")[0])
            out.setdefault(key, []).append(f"{imp.module}:{imp.line}")
    return out


def test_no_import_cycles():
    """No loop among dbbcal's modules, neither through the imports at module top nor
    through the listed lazy ones (a lazy import is for cost, never to hide a loop)."""
    imports = read_imports()
    assert not cycles(graph(imports, with_lazy=False)), "import cycles at module top"
    assert not cycles(graph(imports, with_lazy=True)), "import cycles through lazy imports"


def test_in_function_imports_of_dbbcal_are_the_listed_ones():
    found = lazy_own(read_imports())
    assert len(LAZY_OWN) <= MAX_LAZY_OWN
    assert all(reason.strip() for reason in LAZY_OWN.values())
    new = sorted(set(found) - set(LAZY_OWN))
    assert not new, ("dbbcal modules imported inside functions (import them at the module "
                     f"top, or list them in LAZY_OWN with the reason): {new}")
    stale = sorted(set(LAZY_OWN) - set(found))
    assert not stale, f"LAZY_OWN lists imports that are no longer there: {stale}"
    assert all(n == 1 for n in found.values()), {k: n for k, n in found.items() if n > 1}


def test_in_function_imports_of_other_packages_are_the_listed_ones():
    found = lazy_packages(read_imports(), LAZY_PACKAGES)
    new = {name: where for name, where in found.items() if name not in LAZY_PACKAGES}
    assert not new, ("packages imported inside functions (import them at the module top, or "
                     f"list them in LAZY_PACKAGES with the reason): {new}")
    stale = sorted(set(LAZY_PACKAGES) - set(found))
    assert not stale, f"LAZY_PACKAGES lists packages no function imports: {stale}"


def _fresh(code: str) -> str:
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, timeout=300)
    assert run.returncode == 0, run.stderr
    return run.stdout


def test_every_module_imports_and_the_lazy_packages_stay_unloaded():
    """Each module imports in a fresh process (a loop the reader missed would fail here),
    and importing all of them loads none of the lazy packages."""
    out = _fresh("import importlib, pkgutil, sys, dbbcal\n"
                 "for m in pkgutil.walk_packages(dbbcal.__path__, 'dbbcal.'):\n"
                 "    importlib.import_module(m.name)\n"
                 "print('\\n'.join(sorted(sys.modules)))")
    loaded = out.split()
    assert len([m for m in loaded if m.startswith("dbbcal.")]) > 100, "the walk imported little"
    assert not [m for m in loaded for name in LAZY_PACKAGES
                if m == name or m.startswith(name + ".")]


def test_the_package_and_the_cli_import_cheaply():
    """``import dbbcal`` loads no numpy, scipy or matplotlib (the names are lazy, PEP 562);
    ``import dbbcal.cli`` sets the BLAS thread variables before numpy is first imported."""
    heavy = ("numpy", "scipy", "matplotlib")
    out = _fresh("import sys, dbbcal\n"
                 f"print(sorted({{m.split('.')[0] for m in sys.modules}} & {set(heavy)!r}))")
    assert out.strip() == "[]", out
    out = _fresh("import os, sys, dbbcal.cli\n"
                 f"print(sorted({{m.split('.')[0] for m in sys.modules}} & {set(heavy)!r}),"
                 " os.environ['OPENBLAS_NUM_THREADS'])")
    assert out.strip() == "[] 1", out


def test_the_reader_sees_cycles_lazy_and_relative_imports(tmp_path):
    """The graph reader (so the rules above can fail): a loop closed by a lazy import, a
    relative import, a package's face, ``TYPE_CHECKING`` (never runs) and a class body
    (runs at import)."""
    pkg = tmp_path / "dbbcal" / "part"
    pkg.mkdir(parents=True)
    (tmp_path / "dbbcal" / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("from dbbcal.part.a import A\n")
    (pkg / "a.py").write_text("from . import b\nclass A:\n    import numba\n"
                              "def f():\n    from dbbcal.part.c import g\n    import dask\n")
    (pkg / "b.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                              "    from dbbcal.part import a\n")
    (pkg / "c.py").write_text("from dbbcal.part import A\n")
    imports = read_imports(tmp_path / "dbbcal", tmp_path)
    top = graph(imports, with_lazy=False)
    assert top["dbbcal.part.a"] == {"dbbcal.part.b"}
    assert "dbbcal.part.b" not in top                      # TYPE_CHECKING only
    assert top["dbbcal.part.c"] == {"dbbcal.part"}         # the face of its own package
    assert not cycles(top)
    assert cycles(graph(imports, with_lazy=True)) == [
        ["dbbcal.part", "dbbcal.part.a", "dbbcal.part.c"]]
    assert lazy_own(imports) == {("dbbcal.part.a", "f", "dbbcal.part.c"): 1}
    assert lazy_packages(imports) == {"dask": ["dbbcal.part.a:6"]}   # numba: class body
    assert lazy_packages(imports, ["dask.distributed", "dask"]) == {"dask": ["dbbcal.part.a:6"]}
