"""EPSON SPEL+ programs (``.prg``) and the point files they load (``.pts``).

Conventions (EPSON RC+ User's Guide, "Tool coordinate systems"; SPEL+ Language
Reference): a point ``XY(x, y, z, u, v, w)`` is the TCP position in **mm** and its
orientation ``u, v, w`` in **degrees**, ``R = Rz(U) Ry(V) Rx(W)``, in the robot frame or
in the ``Local`` its ``/n`` attribute names; ``JA(j1, ..., j6)`` gives joint angles in
degrees; flags ``/R /L``, ``/A /B``, ``/NF /F``, ``/J4F0 /J4F1``, ``/J6Fn`` name the
configuration (:mod:`.configurations`). ``Tool n`` selects the tool that ``TLSet n,
XY(...)`` defines in the flange frame (Tool 0); ``Local n, XY(...)`` a local frame in the
robot frame (Local 0). ``'`` and ``Rem`` start comments.

Point files: EPSON does not publish the format of RC+ project point files; dbbcal reads
a ``.pts`` that lists points as SPEL+ statements, one a line: ``P<n> = XY(x, y, z, u, v,
w) /flags`` (or ``P<n> = x, y, z, u, v, w /flags``, as ``Plist`` shows them) and optional
``PLabel <n>, "name"``. A program loads them with ``LoadPoints "name.pts"`` (resolved
beside it, written back under the same name).

Read: points assigned a literal ``XY``/``JA`` (in the program or a loaded point file) and
the motions ``Go``, ``Move``, ``Jump``, ``Jump3``, ``Jump3CP``, ``Arc``, ``Arc3``, ``Pass``
to them (``Pn``, ``P(n)``, a label, or an inline ``XY(...)``/``JA(...)``). Refused with
file and line: a point changed by an operator (``P1 +X(10)``, ``P1 :Z(5)``, a flag given
at the motion), ``Here``, ``P(i)`` with a variable, relative motions (``BGo``, ``TGo``,
``BMove``, ``TMove``), ``Pulse``, ``Curve``/``CVMove``, ``Base``, a motion before any
``Tool`` statement (the controller keeps the last tool), a ``Tool`` or ``Local``
the program does not define (``TLSet``/``Local`` with a literal ``XY``; or ``--frames``),
a point assigned twice, and any other statement naming a point.

Numbers are written with 6 decimals for angles (deg) and 4 for positions (mm).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import ClassVar

import numpy as np

from dbbcal.compensation.programs.configurations import epson_sets
from dbbcal.compensation.programs.core import (
    ParsedProgram,
    Refusals,
    Target,
    fixed_joint_texts,
    fixed_pose_texts,
    mask_code,
    read_source,
)
from dbbcal.compensation.programs.spel_flow import program_flow
from dbbcal.compensation.programs.spel_points import read_points
from dbbcal.errors import InputError

__all__ = ["Spel"]

DECIMALS = {"angle": 6, "position": 4}
_LOAD = re.compile(r'(?im)^[ \t]*LoadPoints[ \t]+"([^"]+)"')


class Spel:
    """The SPEL+ filter (the interface of a language module, see ``programs``)."""

    name = "SPEL+"
    suffixes = (".prg",)
    precision: ClassVar[dict] = {"joint": "1e-6 deg", "position": "1e-4 mm",
                                 "orientation": "1e-6 deg"}

    def read(self, path, frames=None) -> ParsedProgram:
        path = Path(path)
        if path.suffix.lower() == ".pts":
            raise InputError(f"{path}: a point file alone has no motions, so the tool and "
                             "local of its points are unknown; give the .prg that loads it "
                             "(LoadPoints)")
        sources = [read_source(path, "SPEL+ program")]
        codes = [mask_code(sources[0].text, "'", comment_word="Rem")]
        refusals = Refusals()
        for m in _LOAD.finditer(codes[0]):
            name = sources[0].text[m.start(1):m.end(1)]     # strings are masked in code
            p = path.parent / name
            if not p.is_file():
                refusals.add(sources[0], m.start(), f'LoadPoints "{name}": no such '
                             f"point file beside {path.name}")
                continue
            sources.append(read_source(p, "SPEL+ point file"))
            codes.append(mask_code(sources[-1].text, "'", comment_word="Rem"))
        n_program = len(sources)
        if frames:
            sources.append(read_source(frames, "SPEL+ program (--frames)"))
            codes.append(mask_code(sources[-1].text, "'", comment_word="Rem"))
        points, labels = {}, {}
        for k in range(n_program):
            read_points(sources[k], codes[k], k, points, labels, refusals)
        targets, uses, blocked = program_flow(sources, codes, n_program, points, labels,
                                              refusals)
        names = [s.path.name for s in sources[:n_program]]
        return ParsedProgram(self.name, sources[:n_program], targets, uses, refusals, names,
                             blocked)

    def config_sets(self, posture):
        return epson_sets(posture)

    def describe_config(self, cfg) -> str:
        parts = [f"/{v}" for v in cfg[:3] if v is not None]
        if cfg[3] is not None:
            parts.append(f"/J4F{cfg[3]}")
        if cfg[4] is not None:
            parts.append(f"/J6F{cfg[4]}")
        return " ".join(parts) or "(no flags)"

    def write_joints(self, target: Target, c: np.ndarray) -> list[str]:
        return fixed_joint_texts(c, target.extra["texts"], DECIMALS["angle"])

    def write_pose(self, target: Target, t: np.ndarray) -> list[str]:
        return fixed_pose_texts(t, target.extra["texts"], target.extra["uvw"],
                                DECIMALS["position"], DECIMALS["angle"])


