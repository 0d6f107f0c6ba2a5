"""The validity domain of a calibration, as a type: what the readings it was fitted to
covered (:class:`ValidityDomain`, one :class:`PlaneCoverage` per circle-plane kind), and its
plain-dict form (the model metadata's ``validity_domain`` table, docs/formats.md).

Two builders fill it: :func:`dbbcal.compensation.validity.validity_domain` from a campaign's
commanded circles (the model file's domain, which compensation checks programs against),
and :func:`dbbcal.identification.default_fit.validity_domain_of_readings` from the readings
of a fit (results.json ``trust.validity_domain``, and the poses the gauge is fixed on).
:func:`plane_hull` is the in-plane hull both use.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from dbbcal.campaign.convex_polygon import simplify_convex_polygon
from dbbcal.reprs import compact_repr

__all__ = ["FORMAT_VERSION", "HULL_TOLERANCE_MM", "PLANE_AXES", "PlaneCoverage",
           "ValidityDomain", "plane_hull"]

PLANE_AXES = {"xy": (0, 1, 2), "yz": (1, 2, 0), "zx": (2, 0, 1)}  # (u, v, normal) indices
_AXIS = "xyz"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class PlaneCoverage:
    """What the circles of one plane kind covered.

    ``plane`` ``"xy" | "yz" | "zx"``; ``height_mm`` (lo, hi) of the plane-normal
    coordinate; ``hull_mm`` the convex hull of the in-plane coordinates (counter-clockwise
    vertices (u, v), mm; fewer than 3 vertices when the points are collinear);
    ``circles`` how many circles ran in this plane kind.
    """

    plane: str
    height_mm: tuple[float, float]
    hull_mm: tuple[tuple[float, float], ...]
    circles: int = 0

    __repr__ = compact_repr

    @property
    def normal_axis(self) -> str:
        return _AXIS[PLANE_AXES[self.plane][2]]

    def describe(self) -> str:
        lo, hi = self.height_mm
        u, v = (_AXIS[i] for i in PLANE_AXES[self.plane][:2])
        hull = np.array(self.hull_mm)
        span = (f" over {u} {hull[:, 0].min():.1f}..{hull[:, 0].max():.1f}, "
                f"{v} {hull[:, 1].min():.1f}..{hull[:, 1].max():.1f} mm") if hull.size else ""
        at = f"{lo:.1f} mm" if lo == hi else f"{lo:.1f}..{hi:.1f} mm"
        return f"{self.plane} planes at {self.normal_axis} = {at}{span}"


@dataclass(frozen=True)
class ValidityDomain:
    """What a campaign covered (:mod:`dbbcal.compensation.validity` says what each part
    holds and how a program is checked against it); to/from a plain dict with
    :meth:`to_dict` / :meth:`from_dict` (the model metadata's ``validity_domain`` table).

    ``positions_mm``: ``(min, max)``, the (3,) corners of the box of the tool positions of
    every reading, mm, where the builder records it (the fit's domain, whose box the
    gauge's poses sample); None otherwise (then :meth:`to_dict` has no such key).
    """

    __repr__ = compact_repr

    planes: tuple[PlaneCoverage, ...]
    tool_rpy_deg: tuple[tuple[float, float, float], ...]
    bar_lengths_mm: tuple[float, ...]
    joint_range: tuple[tuple[float, float], ...]
    height_margin_mm: float = 10.0
    extent_margin_mm: float = 10.0
    tool_tolerance_deg: float = 5.0
    plane_tolerance_deg: float = 5.0
    joint_margin_deg: float = 10.0
    prismatic: tuple[bool, ...] = field(default=())
    positions_mm: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None

    def describe(self) -> str:
        """One line naming the domain (for messages)."""
        planes = "; ".join(p.describe() for p in self.planes)
        tools = ", ".join("[" + ", ".join(f"{v:g}" for v in t) + "]" for t in self.tool_rpy_deg)
        return (f"{planes} (+-{self.height_margin_mm:g} mm); tool rpy {tools} deg "
                f"(+-{self.tool_tolerance_deg:g} deg)")

    # ------------------------------------------------------------------ plain dict
    def to_dict(self) -> dict:
        """Plain dict of floats, strings and lists (TOML- and JSON-ready)."""
        doc = {
            "version": FORMAT_VERSION,
            "planes": [{"plane": p.plane, "height_mm": [float(v) for v in p.height_mm],
                        "hull_mm": [[float(a), float(b)] for a, b in p.hull_mm],
                        "circles": int(p.circles)} for p in self.planes],
            "tool_rpy_deg": [[float(v) for v in t] for t in self.tool_rpy_deg],
            "bar_lengths_mm": [float(v) for v in self.bar_lengths_mm],
            "joint_range": [[float(lo), float(hi)] for lo, hi in self.joint_range],
            "prismatic": [bool(b) for b in self.prismatic],
            "margins": {"height_mm": float(self.height_margin_mm),
                        "extent_mm": float(self.extent_margin_mm),
                        "tool_deg": float(self.tool_tolerance_deg),
                        "plane_deg": float(self.plane_tolerance_deg),
                        "joint_deg": float(self.joint_margin_deg)},
        }
        if self.positions_mm is not None:
            doc["positions_mm"] = {"min": [float(v) for v in self.positions_mm[0]],
                                   "max": [float(v) for v in self.positions_mm[1]]}
        return doc

    @classmethod
    def from_dict(cls, doc: Mapping, where: str = "validity_domain") -> ValidityDomain:
        """Inverse of :meth:`to_dict`; ValueError naming the key for anything malformed."""
        _mapping(doc, where)
        known = {"version", "planes", "tool_rpy_deg", "bar_lengths_mm", "joint_range",
                 "prismatic", "margins", "positions_mm"}
        extra = sorted(set(doc) - known)
        if extra:
            raise ValueError(f"{where}: unknown key {extra[0]!r}; known: "
                             f"{', '.join(sorted(known))}")
        version = doc.get("version")
        if version != FORMAT_VERSION:
            raise ValueError(f"{where}.version = {version!r}; this dbbcal reads version "
                             f"{FORMAT_VERSION}")
        planes = []
        for i, pd in enumerate(_seq(doc.get("planes"), f"{where}.planes")):
            w = f"{where}.planes[{i}]"
            _mapping(pd, w)
            plane = pd.get("plane")
            if plane not in PLANE_AXES:
                raise ValueError(f"{w}.plane = {plane!r}; use one of {sorted(PLANE_AXES)}")
            lo, hi = _numbers(pd.get("height_mm"), 2, f"{w}.height_mm")
            if not lo <= hi:
                raise ValueError(f"{w}.height_mm = [{lo}, {hi}]: lower above upper")
            hull = tuple(tuple(_numbers(v, 2, f"{w}.hull_mm[{k}]"))
                         for k, v in enumerate(_seq(pd.get("hull_mm"), f"{w}.hull_mm")))
            if not hull:
                raise ValueError(f"{w}.hull_mm: empty; a plane needs at least one point")
            circles = pd.get("circles", 0)
            if isinstance(circles, bool) or not isinstance(circles, int) or circles < 0:
                raise ValueError(f"{w}.circles = {circles!r}; a count >= 0")
            planes.append(PlaneCoverage(plane, (lo, hi), hull, circles))
        if not planes:
            raise ValueError(f"{where}.planes: empty; a domain needs at least one plane")
        tools = tuple(tuple(_numbers(v, 3, f"{where}.tool_rpy_deg[{k}]"))
                      for k, v in enumerate(_seq(doc.get("tool_rpy_deg"),
                                                 f"{where}.tool_rpy_deg")))
        if not tools:
            raise ValueError(f"{where}.tool_rpy_deg: empty; give the campaign's orientations")
        bars = tuple(_numbers(doc.get("bar_lengths_mm", []), None, f"{where}.bar_lengths_mm"))
        joints = tuple(tuple(_numbers(v, 2, f"{where}.joint_range[{k}]"))
                       for k, v in enumerate(_seq(doc.get("joint_range", []),
                                                  f"{where}.joint_range")))
        for k, (lo, hi) in enumerate(joints):
            if not lo <= hi:
                raise ValueError(f"{where}.joint_range[{k}] = [{lo}, {hi}]: lower above upper")
        prism = doc.get("prismatic", [False] * len(joints))
        if (not isinstance(prism, Sequence) or len(prism) != len(joints)
                or not all(isinstance(b, bool) for b in prism)):
            raise ValueError(f"{where}.prismatic: {len(joints)} booleans, one per joint")
        margins = doc.get("margins", {})
        _mapping(margins, f"{where}.margins")
        names = {"height_mm": "height_margin_mm", "extent_mm": "extent_margin_mm",
                 "tool_deg": "tool_tolerance_deg", "plane_deg": "plane_tolerance_deg",
                 "joint_deg": "joint_margin_deg"}
        extra = sorted(set(margins) - set(names))
        if extra:
            raise ValueError(f"{where}.margins: unknown key {extra[0]!r}; known: "
                             f"{', '.join(names)}")
        kw = {}
        for key, attr in names.items():
            if key in margins:
                (v,) = _numbers([margins[key]], 1, f"{where}.margins.{key}")
                if v < 0:
                    raise ValueError(f"{where}.margins.{key} = {v}: must be >= 0")
                kw[attr] = v
        box = doc.get("positions_mm")
        if box is not None:
            _mapping(box, f"{where}.positions_mm")
            if set(box) != {"min", "max"}:
                raise ValueError(f"{where}.positions_mm: give exactly the keys min and max")
            lo = tuple(_numbers(box["min"], 3, f"{where}.positions_mm.min"))
            hi = tuple(_numbers(box["max"], 3, f"{where}.positions_mm.max"))
            if not all(a <= b for a, b in zip(lo, hi, strict=True)):
                raise ValueError(f"{where}.positions_mm: min above max")
            kw["positions_mm"] = (lo, hi)
        return cls(planes=tuple(planes), tool_rpy_deg=tools, bar_lengths_mm=bars,
                   joint_range=joints, prismatic=tuple(prism), **kw)


def _mapping(v, where: str) -> None:
    if not isinstance(v, Mapping):
        raise ValueError(f"{where} must be a table, got {type(v).__name__}")


def _seq(v, where: str) -> Sequence:
    if isinstance(v, str) or not isinstance(v, Sequence):
        raise ValueError(f"{where} must be an array, got {v!r:.60}")
    return v


def _numbers(v, n: int | None, where: str) -> list[float]:
    v = _seq(v, where)
    if n is not None and len(v) != n:
        raise ValueError(f"{where} must hold {n} numbers, got {len(v)}")
    out = []
    for k, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
            raise ValueError(f"{where}[{k}] = {x!r}: must be a finite number")
        out.append(float(x))
    return out



HULL_TOLERANCE_MM = 0.5


def plane_hull(uv: np.ndarray) -> tuple[tuple[float, float], ...]:
    """Counter-clockwise convex hull vertices of (N, 2) points (collinear: the end points),
    simplified to within :data:`HULL_TOLERANCE_MM` (inwards)."""
    pts = np.unique(uv, axis=0)
    if len(pts) >= 3:
        try:
            hull = ConvexHull(pts)
            poly = simplify_convex_polygon(pts[hull.vertices], HULL_TOLERANCE_MM)
            return tuple((float(a), float(b)) for a, b in poly)
        except QhullError:
            pass  # collinear (a partial arc cannot be, but a degenerate set can)
    if len(pts) == 1:
        return ((float(pts[0, 0]), float(pts[0, 1])),)
    d = pts - pts[0]
    axis = d[np.argmax(np.linalg.norm(d, axis=1))]
    t = d @ axis
    return tuple((float(a), float(b)) for a, b in (pts[np.argmin(t)], pts[np.argmax(t)]))
