"""KUKA KRL: a ``.src`` program with its ``.dat`` data list (or a ``.src`` alone).

Conventions (KUKA System Software 8, "Operating and programming instructions for system
integrators", data types and motion programming): ``E6POS``/``POS`` ``{X, Y, Z, A, B, C,
S, T, E1..E6}``: the TCP in **mm** in the active ``$BASE``, orientation ``A, B, C`` in
**degrees**, ``R = Rz(A) Ry(B) Rx(C)``; Status ``S`` and Turn ``T`` (see
:mod:`.configurations`); ``FRAME`` the same without S and T; ``E6AXIS``/``AXIS``
``{A1..A6, E1..E6}`` in degrees. ``$TOOL`` is the TCP in the flange frame, ``$BASE`` the
base in the world; ``TOOL_DATA[n]``/``BASE_DATA[n]`` live in the controller's
``$config.dat`` (give it with ``--frames``). ``;`` starts a comment (the inline forms'
``;FOLD`` lines are comments).

Read: declarations ``DECL E6POS|POS|FRAME|E6AXIS|AXIS|FDAT name = {...}`` (``DECL`` and
``GLOBAL`` optional) in both files; the motions ``PTP``, ``LIN``, ``CIRC``, ``SPTP``,
``SLIN``, ``SCIRC``, ``SPL`` to a declared name or a complete inline aggregate; the tool
and base set by ``$TOOL = ...``/``$BASE = ...`` (``TOOL_DATA[n]``, ``BASE_DATA[n]``,
``$NULLFRAME``, a literal or declared ``FRAME``), ``BAS(#TOOL, n)``/``BAS(#BASE, n)``, an
inline form's ``FDAT_ACT = Fname`` (its ``TOOL_NO``/``BASE_NO``) and a spline's ``WITH
$TOOL = STOOL2(Fname), $BASE = SBASE(Fname.BASE_NO)``. A point without S and T is solved
nearest the previous target (as the controller does). Refused with file and line:
relative motions (``PTP_REL``...), targets computed at run time (geometric operator
``:``, ``$POS_ACT``, functions), partial aggregates, array elements, a tool or base not
known at the motion or set from a variable, an external TCP (``IPO_FRAME #TCP``), a
target written by any statement but its declaration (``$H_POS = XHOME`` is allowed),
and a ``DEF`` whose name differs from the ``DEFDAT``'s.

Numbers are written with 6 decimals for angles (deg) and 4 for positions (mm); the
controller stores ``REAL`` as a 32-bit float (about 7 significant digits).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import ClassVar

import numpy as np

from dbbcal.compensation.programs.configurations import kuka_sets
from dbbcal.compensation.programs.core import (
    ParsedProgram,
    Refusals,
    Target,
    fixed_joint_texts,
    fixed_pose_texts,
    mask_code,
    read_source,
)
from dbbcal.compensation.programs.krl_data import config_dat, declarations, make_target
from dbbcal.compensation.programs.krl_flow import program_flow
from dbbcal.errors import InputError

__all__ = ["Krl", "pair_of"]

DECIMALS = {"angle": 6, "position": 4}


def pair_of(path: Path) -> tuple[Path | None, Path | None]:
    """The ``.src`` and ``.dat`` of a KRL module given either file (None if missing)."""
    stem, folder = path.stem.lower(), path.parent
    found = {p.suffix.lower(): p for p in folder.iterdir()
             if p.is_file() and p.stem.lower() == stem and p.suffix.lower() in (".src",
                                                                                ".dat")}
    return found.get(".src"), found.get(".dat")


class Krl:
    """The KRL filter (the interface of a language module, see ``programs``)."""

    name = "KRL"
    suffixes = (".src", ".dat")
    precision: ClassVar[dict] = {"joint": "1e-6 deg (controller: float32)",
                 "position": "1e-4 mm (controller: float32)", "orientation": "1e-6 deg"}

    def read(self, path, frames=None) -> ParsedProgram:
        src_path, dat_path = pair_of(Path(path))
        if src_path is None:
            raise InputError(f"{path}: no .src beside it; a KRL data list is compensated "
                             "with its program (give the .src)")
        sources = [read_source(src_path, "KRL program")]
        if dat_path is not None:
            sources.append(read_source(dat_path, "KRL data list"))
        codes = [mask_code(s.text, ";") for s in sources]
        refusals = Refusals()
        names = _module_names(sources, codes, refusals)
        decls: dict[str, dict] = {}
        for k, code in enumerate(codes):
            declarations(sources[k], code, k, decls, refusals)
        frames_data = config_dat(frames) if frames else {}
        targets = {key: t for key, d in decls.items()
                   if (t := make_target(sources[d["source"]], codes[d["source"]], d,
                                    refusals)) is not None}
        uses, blocked = program_flow(sources, codes, decls, targets, frames_data,
                                     bool(frames), refusals)
        return ParsedProgram(self.name, sources, targets, uses, refusals, names, blocked)

    def config_sets(self, posture):
        return kuka_sets(posture)

    def describe_config(self, cfg) -> str:
        return f"S {cfg[0]}, T {cfg[1]}"

    def write_joints(self, target: Target, c: np.ndarray) -> list[str]:
        return fixed_joint_texts(c, target.extra["texts"], DECIMALS["angle"])

    def write_pose(self, target: Target, t: np.ndarray) -> list[str]:
        return fixed_pose_texts(t, target.extra["texts"], target.extra["abc"],
                                DECIMALS["position"], DECIMALS["angle"])


def _module_names(sources, codes, refusals) -> list[str]:
    m = re.search(r"(?im)^[ \t]*(?:GLOBAL[ \t]+)?DEF[ \t]+([A-Za-z_$]\w*)", codes[0])
    if m is None:
        raise InputError(f"{sources[0].name}: no DEF line; a KRL program starts with "
                         "DEF name()")
    names = [f"{m.group(1)}.src"]
    if len(sources) > 1:
        d = re.search(r"(?im)^[ \t]*DEFDAT[ \t]+([A-Za-z_$]\w*)", codes[1])
        if d is None:
            raise InputError(f"{sources[1].name}: no DEFDAT line; a KRL data list starts "
                             "with DEFDAT name")
        if d.group(1).lower() != m.group(1).lower():
            refusals.add(sources[1], d.start(1), f"DEFDAT {d.group(1)} does not name the "
                         f"program's module DEF {m.group(1)}; KRL needs one name for both")
        names.append(f"{m.group(1)}.dat")
    return names


