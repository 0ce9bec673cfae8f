"""The modification space: which control points the prediction may move, and how far.

A ``ModificationSpace`` selects coordinates by name; each selected coordinate contributes its K
control-point value offsets (and, optionally, one phase shift of the whole curve) to the
optimisation vector, or with ``points`` P < K, P offsets evenly spaced over the cycle that periodic
linear interpolation spreads onto the K control points (a coarser curve change, fewer parameters).
Bounds are in physical units (deg for angles, m for translations). Any vector maps to a CurveSet
whose curves are still periodic C2 NURBS (only control values and positions move).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.config import NON_EMPTY, at_least, between, checked, name_in
from gaitpredict.curves.curveset import CurveSet
from gaitpredict.errors import ConfigError


@checked(name=name_in(C.COORDINATES, "a coordinate of the model"), points=at_least(0))
@dataclass(frozen=True)
class CoordinateBounds:
    """Offset range of one coordinate's control values: deg for angles, m for translations;
    ``points``: how many offsets the search moves (0: one per control point)."""

    name: str
    low: float
    high: float
    points: int = 0


def spread_matrix(points: int, n_control: int) -> np.ndarray:
    """(n_control x points): offsets at ``points`` phases evenly spaced over the periodic curve
    onto its control points by periodic linear interpolation (the identity when points == n_control).
    Each row is a convex combination, so the control offsets stay within the offsets' bounds."""
    at = np.arange(n_control) * points / n_control
    lower = np.floor(at).astype(int)
    w = at - lower
    out = np.zeros((n_control, points))
    out[np.arange(n_control), lower % points] += 1.0 - w
    out[np.arange(n_control), (lower + 1) % points] += w
    return out


@checked(coordinates=NON_EMPTY, n_control=at_least(4), max_phase_shift=between(0.0, 0.5, low_open=True))
@dataclass(frozen=True)
class ModificationSpace:
    """Selected coordinates with bounds; ``phase_shift`` adds one shift (fraction of cycle) each."""

    coordinates: tuple[CoordinateBounds, ...]
    n_control: int = 8
    phase_shift: bool = False
    max_phase_shift: float = 0.05

    def __post_init__(self):
        seen = set()
        for c in self.coordinates:
            if c.name in seen:
                raise ConfigError(f"modification space: {c.name} listed twice")
            if not c.low < c.high:
                raise ConfigError(f"modification space: {c.name} bounds must satisfy low < high")
            if not 0 <= c.points <= self.n_control:
                raise ConfigError(f"modification space: {c.name} points expected 1..{self.n_control} "
                                  f"(0: all control points), found {c.points}")
            seen.add(c.name)

    def points(self, c: CoordinateBounds) -> int:
        """How many offsets coordinate ``c`` contributes."""
        return c.points or self.n_control

    def coarse(self, name: str) -> bool:
        """Whether coordinate ``name`` moves fewer offsets than its curve has control points."""
        return any(c.name == name and self.points(c) < self.n_control for c in self.coordinates)

    @property
    def size(self) -> int:
        return sum(self.points(c) + (1 if self.phase_shift else 0) for c in self.coordinates)

    def _scale(self, name: str) -> float:
        return 1.0 if name in C.TRANSLATIONS else np.pi / 180.0

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of the vector, physical units (deg, m, fraction of cycle)."""
        lo, hi = [], []
        for c in self.coordinates:
            lo += [c.low] * self.points(c)
            hi += [c.high] * self.points(c)
            if self.phase_shift:
                lo.append(-self.max_phase_shift)
                hi.append(self.max_phase_shift)
        return np.array(lo), np.array(hi)

    def display_units(self) -> np.ndarray:
        """Per vector entry, what turns it into deg for angles, cm for translations and % of the
        cycle for phase shifts (the units ``change`` reports)."""
        out = []
        for c in self.coordinates:
            out += [100.0 if c.name in C.TRANSLATIONS else 1.0] * self.points(c)
            if self.phase_shift:
                out.append(100.0)
        return np.array(out)

    def control_slice(self, name: str) -> slice:
        """Where coordinate ``name``'s offsets sit in a vector."""
        names = [c.name for c in self.coordinates]
        if name not in names:
            raise ConfigError(f"modification space: {name} is not one of its coordinates ({', '.join(names)})")
        k = sum(self.points(c) + (1 if self.phase_shift else 0) for c in self.coordinates[:names.index(name)])
        return slice(k, k + self.points(self.coordinates[names.index(name)]))

    def labels(self) -> list[str]:
        """Parameter names: "name[k]" per control point, "name[k/P]" for a coarse coordinate's P offsets."""
        out = []
        for c in self.coordinates:
            p = self.points(c)
            out += [f"{c.name}[{k}]" if p == self.n_control else f"{c.name}[{k}/{p}]" for k in range(p)]
            if self.phase_shift:
                out.append(f"{c.name}:shift")
        return out

    def apply(self, curves: CurveSet, vector: np.ndarray, *, name: str | None = None) -> CurveSet:
        """The modified CurveSet for a vector in physical units."""
        vector = np.asarray(vector, dtype=float)
        if vector.shape != (self.size,):
            raise ConfigError(f"modification vector: expected {self.size} values, found {vector.shape}")
        if curves.n_control != self.n_control:
            raise ConfigError(f"modification space has K={self.n_control}, curves have K={curves.n_control}")
        values = curves.values.copy()
        positions = curves.positions.copy()
        k = 0
        changed = []
        for c in self.coordinates:
            j = curves.coordinate_names.index(c.name)
            changed.append(j)
            p = self.points(c)
            offsets = vector[k:k + p] if p == self.n_control else spread_matrix(p, self.n_control) @ vector[k:k + p]
            values[j] += self._scale(c.name) * offsets
            k += p
            if self.phase_shift:
                positions[j] = positions[j] + vector[k]
                k += 1
        return curves.derived(name=name or f"{curves.name}+mod", positions=positions, values=values, changed=changed)


def stiff_knee(n_control: int = 8, *, phase_shift: bool = False) -> ModificationSpace:
    """The paper's stiff-knee selection: pelvic obliquity, pelvis height, lumbar bending, hip
    abduction both sides, right knee flexion. Knee offsets reach +90 deg (knee_angle is negative
    in flexion, so positive offsets straighten the knee; with +60 the search pinned three control
    points at the bound and reached 33 deg instead of 29, docs/prediction.md)."""
    return ModificationSpace((
        CoordinateBounds("pelvis_list", -10.0, 10.0),
        CoordinateBounds("pelvis_ty", -0.05, 0.05),
        CoordinateBounds("lumbar_bending", -10.0, 10.0),
        CoordinateBounds("hip_adduction_l", -10.0, 10.0),
        CoordinateBounds("hip_adduction_r", -10.0, 10.0),
        CoordinateBounds("knee_angle_r", -10.0, 90.0),
    ), n_control=n_control, phase_shift=phase_shift)


def clip_offsets(curves: CurveSet, coordinate: str, low_deg: float, high_deg: float) -> np.ndarray:
    """Control-value offsets (deg, one per control point) that keep an angle coordinate's curve
    within [low_deg, high_deg] (either may be infinite): a NURBS curve stays within its control
    values (convex hull), so the clipped curve does too. A knee brace at 20 deg flexion is
    ``knee_angle_r`` within [-20, inf] (knee_angle is negative in flexion)."""
    v = curves.values[curves.coordinate_names.index(coordinate)]
    return np.degrees(np.clip(v, np.radians(low_deg), np.radians(high_deg)) - v)


PRESETS = {"stiff_knee": stiff_knee}


def preset(name: str, **kw) -> ModificationSpace:
    try:
        return PRESETS[name](**kw)
    except KeyError:
        raise ConfigError(f"unknown modification preset {name!r}; presets: {', '.join(PRESETS)}") from None
