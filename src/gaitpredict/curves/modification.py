"""The modification space: which control points the prediction may move, and how far.

A ``ModificationSpace`` selects coordinates by name; each selected coordinate contributes its K
control-point value offsets (and, optionally, one phase shift of the whole curve) to the
optimisation vector. Bounds are in physical units (deg for angles, m for translations). Any
vector maps to a CurveSet whose curves are still periodic C2 NURBS (only control values and
positions move).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.config import NON_EMPTY, at_least, between, checked, name_in
from gaitpredict.curves.curveset import CurveSet
from gaitpredict.errors import ConfigError


@checked(name=name_in(C.COORDINATES, "a coordinate of the model"))
@dataclass(frozen=True)
class CoordinateBounds:
    """Offset range of one coordinate's control values: deg for angles, m for translations."""

    name: str
    low: float
    high: float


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
            seen.add(c.name)

    @property
    def size(self) -> int:
        return len(self.coordinates) * (self.n_control + (1 if self.phase_shift else 0))

    def _scale(self, name: str) -> float:
        return 1.0 if name in C.TRANSLATIONS else np.pi / 180.0

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of the vector, physical units (deg, m, fraction of cycle)."""
        lo, hi = [], []
        for c in self.coordinates:
            lo += [c.low] * self.n_control
            hi += [c.high] * self.n_control
            if self.phase_shift:
                lo.append(-self.max_phase_shift)
                hi.append(self.max_phase_shift)
        return np.array(lo), np.array(hi)

    def display_units(self) -> np.ndarray:
        """Per vector entry, what turns it into deg for angles, cm for translations and % of the
        cycle for phase shifts (the units ``change`` reports)."""
        out = []
        for c in self.coordinates:
            out += [100.0 if c.name in C.TRANSLATIONS else 1.0] * self.n_control
            if self.phase_shift:
                out.append(100.0)
        return np.array(out)

    def control_slice(self, name: str) -> slice:
        """Where coordinate ``name``'s control-value offsets sit in a vector."""
        names = [c.name for c in self.coordinates]
        if name not in names:
            raise ConfigError(f"modification space: {name} is not one of its coordinates ({', '.join(names)})")
        k = names.index(name) * (self.n_control + (1 if self.phase_shift else 0))
        return slice(k, k + self.n_control)

    def labels(self) -> list[str]:
        out = []
        for c in self.coordinates:
            out += [f"{c.name}[{k}]" for k in range(self.n_control)]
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
            values[j] += self._scale(c.name) * vector[k:k + self.n_control]
            k += self.n_control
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
