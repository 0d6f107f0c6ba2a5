"""Circle-test data in memory: :class:`CircleData` (the samples of one test), its
:class:`CircleMeta` (name, centre, bar length, plane, direction, test conditions) and the
geometry helpers on them (plane axes, arc coverage, direction, same-circle check).
Reading and writing the circle CSV is :mod:`dbbcal.metrology.circle_io`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from dbbcal.errors import InputError
from dbbcal.reprs import MAX_REPR

__all__ = [
    "CONDITION_KEYS",
    "DEFAULT_RANGE_MM",
    "CircleData",
    "CircleMeta",
    "OpenArcWarning",
    "arc_coverage_deg",
    "check_same_circle",
    "infer_direction",
    "is_open_arc",
    "plane_axes",
]

DEFAULT_RANGE_MM = 1.0
"""Default DBB measuring range, +-mm (docs/paper.md section 4)."""

_PLANES = {"xy": (0, 1, 2), "yz": (1, 2, 0), "zx": (2, 0, 1)}
CONDITION_KEYS = {"setup": "", "date": "", "instrument": "", "feed_mm_s": "mm/s",
                  "temperature_air_c": "°C", "temperature_machine_c": "°C",
                  "temperature_bar_c": "°C"}
"""Optional test-condition header keys -> unit ("" for text); kept in
``CircleMeta.conditions`` and shown on the report's set-up pages."""


class OpenArcWarning(UserWarning):
    """The samples do not go all the way round the circle."""


def plane_axes(plane: str) -> tuple[int, int, int]:
    """Indices (u, v, normal) of the base-frame axes of a circle plane ``xy``/``yz``/``zx``.

    The bar angle is measured from the u axis towards the v axis.
    """
    try:
        return _PLANES[plane]
    except KeyError:
        raise InputError(
            f"plane {plane!r} is not one of {sorted(_PLANES)}; use 'xy' for a horizontal circle."
        ) from None


@dataclass(frozen=True)
class CircleMeta:
    """What a circle test was: name, centre ball (3,) mm, bar length mm, plane, direction."""

    name: str = ""
    centre_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    nominal_length_mm: float | None = None
    plane: str = "xy"
    direction: str = "ccw"
    written: frozenset = frozenset()
    """The keys the file actually had (the others are defaults)."""
    conditions: dict = field(default_factory=dict)
    """Test conditions from the optional header keys (:data:`CONDITION_KEYS`): text, or
    a float for the keys with a unit."""

    def __post_init__(self) -> None:
        c = np.asarray(self.centre_mm, dtype=float).reshape(-1)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise InputError(f"circle metadata: centre_mm must be 3 finite numbers; got {c!r}.")
        object.__setattr__(self, "centre_mm", c)
        unknown = sorted(set(self.conditions) - set(CONDITION_KEYS))
        if unknown:
            raise InputError(f"circle metadata: unknown condition(s) {unknown}; known: "
                             f"{', '.join(CONDITION_KEYS)}.")
        plane_axes(self.plane)
        if self.direction not in ("cw", "ccw"):
            raise InputError(
                f"circle metadata: direction {self.direction!r} must be 'cw' or 'ccw'."
            )
        if self.nominal_length_mm is not None:
            L = float(self.nominal_length_mm)
            if not (math.isfinite(L) and L > 0):
                raise InputError(
                    f"circle metadata: nominal_length_mm must be a positive number; got {L!r}."
                )
            object.__setattr__(self, "nominal_length_mm", L)


@dataclass
class CircleData:
    """One circle test, as arrays.

    Attributes
    ----------
    angle_deg:
        (N,) bar angle in the circle plane, degrees.
    deviation_mm:
        (N,) DBB reading (bar length minus nominal length), mm, or None.
    time_s:
        (N,) sample times, s, strictly increasing, or None.
    joints_deg:
        (N, n) joint angles, degrees, or None.
    xyz_mm:
        (N, 2) or (N, 3) tool-ball positions, mm, or None.
    source:
        Where the data came from (file path), used in messages.
    meta:
        Optional :class:`CircleMeta`.
    """

    def __repr__(self) -> str:
        kinds = [k for k, v in (("deviation", self.deviation_mm), ("time", self.time_s),
                                ("joints", self.joints_deg), ("xyz", self.xyz_mm))
                 if v is not None]
        name = f"{self.meta.name!r}, " if self.meta is not None and self.meta.name else ""
        return (f"CircleData({name}{len(self.angle_deg)} readings: {', '.join(kinds)}; "
                f"source {self.source!r})")[:MAX_REPR]

    angle_deg: np.ndarray
    deviation_mm: np.ndarray | None = None
    time_s: np.ndarray | None = None
    joints_deg: np.ndarray | None = None
    xyz_mm: np.ndarray | None = None
    source: str = "<memory>"
    meta: CircleMeta | None = None

    def __post_init__(self) -> None:
        src = self.source
        a = np.asarray(self.angle_deg, dtype=float)
        if a.ndim != 1 or a.size == 0:
            raise InputError(f"{src}: angle_deg must be a non-empty 1-D array; got {a.shape}.")
        n = a.size
        self.angle_deg = a

        def vec(name, v, cols=None):
            if v is None:
                return None
            v = np.asarray(v, dtype=float)
            want = (n,) if cols is None else None
            ok = v.shape == want if cols is None else (v.ndim == 2 and v.shape[0] == n)
            if cols is not None and ok:
                ok = v.shape[1] in cols
            if not ok:
                raise InputError(
                    f"{src}: {name} has shape {v.shape}; expected "
                    + (f"({n},)" if cols is None else f"({n}, k), k in {min(cols)}..{max(cols)}")
                    + " to match angle_deg."
                )
            return v

        self.deviation_mm = vec("deviation_mm", self.deviation_mm)
        self.time_s = vec("time_s", self.time_s)
        self.joints_deg = vec("joints_deg", self.joints_deg, cols=range(1, 100))
        self.xyz_mm = vec("xyz_mm", self.xyz_mm, cols=(2, 3))
        if self.deviation_mm is None and self.xyz_mm is None:
            raise InputError(
                f"{src}: neither deviation_mm nor xyz_mm given; a circle test needs one of them."
            )

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.angle_deg.size)

    def profile(
        self,
        nominal_length_mm: float | None = None,
        centre_mm=None,
        plane: str | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The measured profile about the nominal centre: (angle_rad (N,), radius_mm (N,)).

        DBB data: angle = ``angle_deg`` in radians, radius = nominal length + deviation
        (``nominal_length_mm`` or ``meta.nominal_length_mm`` required). Position data
        (only when there is no ``deviation_mm``): the positions minus the centre
        (``centre_mm`` or ``meta.centre_mm``; for 2-column positions its first two
        components), projected on the plane (``plane`` or ``meta.plane``, default xy);
        angle and radius are those of the actual point.
        """
        meta = self.meta or CircleMeta()
        if self.deviation_mm is not None:
            L = nominal_length_mm if nominal_length_mm is not None else meta.nominal_length_mm
            if L is None:
                raise InputError(
                    f"{self.source}: the nominal bar length is needed to turn deviations into "
                    "radii; pass --length MM (or add '# nominal_length_mm: ...' to the file)."
                )
            if not (math.isfinite(float(L)) and float(L) > 0):
                raise InputError(
                    f"{self.source}: nominal length {float(L):g} must be positive, in mm."
                )
            return np.radians(self.angle_deg), float(L) + self.deviation_mm
        c = np.asarray(centre_mm if centre_mm is not None else meta.centre_mm, dtype=float)
        p = self.xyz_mm
        if p.shape[1] == 2:
            d = p - c.reshape(-1)[:2]
            u, v = d[:, 0], d[:, 1]
        else:
            iu, iv, _ = plane_axes(plane or meta.plane)
            d = p - c.reshape(3)
            u, v = d[:, iu], d[:, iv]
        return np.arctan2(v, u), np.hypot(u, v)

    def coverage_deg(self) -> float:
        """Angular coverage of the samples, degrees (360 minus the largest angular gap)."""
        return arc_coverage_deg(self.angle_deg)


def check_same_circle(a: CircleData, b: CircleData) -> None:
    """InputError unless two runs can be the same circle test: the centre, plane and bar
    length their files state (when both state them) agree. Names may differ by design
    (``P01-ccw``, ``P01-cw``)."""
    ma, mb = a.meta, b.meta
    if ma is None or mb is None:
        return
    both = ma.written & mb.written
    if "centre_mm" in both and float(np.abs(ma.centre_mm - mb.centre_mm).max()) > 1e-6:
        raise InputError(f"{b.source}: centre {mb.centre_mm.tolist()} mm, but {a.source} has "
                         f"{ma.centre_mm.tolist()} mm: not the same circle.")
    for key in ("plane", "nominal_length_mm"):
        if key in both and getattr(ma, key) != getattr(mb, key):
            raise InputError(f"{b.source}: {key} {getattr(mb, key)!r}, but {a.source} has "
                             f"{getattr(ma, key)!r}: not the same circle.")


def infer_direction(angle_deg) -> str:
    """``"ccw"`` if the angles mostly increase in time order, else ``"cw"``.

    Angles in degrees, (N,), in the order they were recorded; steps are unwrapped so a
    pass through 360/0 counts as a small step.
    """
    a = np.radians(np.asarray(angle_deg, dtype=float))
    return "ccw" if float(np.sum(np.diff(np.unwrap(a)))) >= 0 else "cw"


def arc_coverage_deg(angle_deg) -> float:
    """360 degrees minus the largest gap between angularly adjacent samples, degrees."""
    a = np.sort(np.mod(np.asarray(angle_deg, dtype=float), 360.0))
    if a.size < 2:
        return 0.0
    gaps = np.diff(np.r_[a, a[0] + 360.0])
    return float(360.0 - gaps.max())


def _arc_gaps(angle_deg) -> tuple[float, float]:
    """(largest, typical) gap between angularly adjacent samples, deg."""
    a = np.sort(np.mod(np.asarray(angle_deg, dtype=float), 360.0))
    gaps = np.diff(np.r_[a, a[0] + 360.0])
    return float(gaps.max()), float(np.median(gaps))


def is_open_arc(angle_deg) -> bool:
    """True when the samples do not go round the circle: the largest angular gap between
    neighbouring samples exceeds both 1 deg and 3 times the median step (docs/metrology.md
    section 1)."""
    if np.asarray(angle_deg).size < 2:
        return True
    largest, typical = _arc_gaps(angle_deg)
    return largest > max(3.0 * typical, 1.0)


def _check_closure(angle_deg: np.ndarray, source: str) -> None:
    if angle_deg.size < 2 or not is_open_arc(angle_deg):
        return
    largest, typical = _arc_gaps(angle_deg)
    warnings.warn(
        f"{source}: the arc does not close: the samples cover {360.0 - largest:.1f} deg of "
        f"360 (largest gap {largest:.1f} deg, typical step {typical:.3g} deg). Roundness "
        "figures of an open arc are not those of a full circle; record a full turn.",
        OpenArcWarning,
        stacklevel=3,
    )
