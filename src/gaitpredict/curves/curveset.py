"""``CurveSet``: the NURBS curves of every coordinate of one gait cycle."""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from gaitpredict import coordinates as C
from gaitpredict import kernels
from gaitpredict.curves import nurbs
from gaitpredict.errors import NPZ_ERRORS, GaitError, npz_reason


@dataclass(frozen=True)
class CurveSet:
    """Curves of all model coordinates for one gait cycle.

    ``positions``, ``values``, ``weights``: (ncoord x K) control points; values in rad or m.
    ``pelvis_tx`` is the periodic deviation from steady progression at ``stride_length_m`` per cycle.
    """

    name: str
    coordinate_names: tuple[str, ...]
    positions: np.ndarray
    values: np.ndarray
    weights: np.ndarray
    stride_time_s: float
    stride_length_m: float

    @property
    def n_control(self) -> int:
        return self.positions.shape[1]

    def curve(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        j = self.coordinate_names.index(name)
        return self.positions[j], self.values[j], self.weights[j]

    def evaluate(self, phase: np.ndarray, *, period_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Joint targets at ``phase`` (n,) (unwrapped: phase 1.5 is mid second cycle).

        Returns positions (n x ncoord) in rad/m and velocities (n x ncoord) in rad/s, m/s for a
        cycle lasting ``period_s`` (default: the reference stride time).
        """
        period = period_s or self.stride_time_s
        phase = np.asarray(phase, dtype=float)
        frac = np.mod(phase, 1.0)
        q = np.empty((phase.shape[0], len(self.coordinate_names)))
        qd = np.empty_like(q)
        for j in range(len(self.coordinate_names)):
            y, dy, _ = nurbs.evaluate(self.positions[j], self.values[j], self.weights[j], frac)
            q[:, j] = y
            qd[:, j] = dy / period
        if "pelvis_tx" in self.coordinate_names:
            j = self.coordinate_names.index("pelvis_tx")
            q[:, j] += self.stride_length_m * phase
            qd[:, j] += self.stride_length_m / period
        return q, qd

    #: Samples per cycle of the tabulated fast path (cubic Hermite error below 1e-6 rad).
    TABLE_SAMPLES = 512

    @cached_property
    def _table(self) -> tuple[np.ndarray, np.ndarray]:
        """Values and phase-derivatives of every periodic curve at k / TABLE_SAMPLES, k = 0..N."""
        n = self.TABLE_SAMPLES
        y = np.empty((n + 1, len(self.coordinate_names)))
        dy = np.empty_like(y)
        self._fill_table(y, dy, range(len(self.coordinate_names)))
        return y, dy

    def _fill_table(self, y: np.ndarray, dy: np.ndarray, columns) -> None:
        n = self.TABLE_SAMPLES
        grid = np.arange(n + 1) / n
        for j in columns:
            y[:, j], dy[:, j], _ = nurbs.evaluate(self.positions[j], self.values[j], self.weights[j], grid)
            y[-1, j], dy[-1, j] = y[0, j], dy[0, j]

    def _design(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Table design matrices of coordinate ``j`` (value and slope = matrix @ control values)."""
        cache = self.__dict__.setdefault("_designs", {})
        if j not in cache:
            grid = np.arange(self.TABLE_SAMPLES + 1) / self.TABLE_SAMPLES
            cache[j] = nurbs.design_matrices(self.positions[j], self.weights[j], grid)
        return cache[j]

    def derived(self, *, name: str, positions: np.ndarray, values: np.ndarray, changed: list[int]) -> CurveSet:
        """A CurveSet with new control positions/values in rows ``changed``; reuses this set's
        fast-path table for the other coordinates. Rows whose positions did not move are refilled
        by a matrix product (the curve is linear in its control values)."""
        out = CurveSet(name, self.coordinate_names, positions, values, self.weights, self.stride_time_s,
                       self.stride_length_m)
        y, dy = (a.copy() for a in self._table)
        moved = []
        for j in changed:
            if np.array_equal(positions[j], self.positions[j]):
                B, D = self._design(j)
                y[:, j], dy[:, j] = B @ values[j], D @ values[j]
            else:
                moved.append(j)
        out._fill_table(y, dy, moved)
        out.__dict__["_table"] = (y, dy)  # cached_property storage of a frozen dataclass
        return out

    def targets(self, phase: np.ndarray) -> np.ndarray:
        """Fast curve positions (n x ncoord) at unwrapped ``phase``: cubic Hermite interpolation of
        a dense table of the exact curves (``evaluate`` is the exact path; pelvis_tx included),
        by ``kernels.hermite``."""
        y, dy = self._table
        phase = np.ascontiguousarray(phase, dtype=float).reshape(-1)
        q = np.empty((phase.shape[0], y.shape[1]))
        names = self.coordinate_names
        kernels.hermite(y, dy, phase, names.index("pelvis_tx") if "pelvis_tx" in names else -1, self.stride_length_m, q)
        return q

    def with_values(self, values: np.ndarray, *, name: str | None = None) -> CurveSet:
        return CurveSet(name or self.name, self.coordinate_names, self.positions, values, self.weights,
                        self.stride_time_s, self.stride_length_m)

    def save(self, path: str | Path) -> None:
        meta = {"name": self.name, "coordinate_names": list(self.coordinate_names),
                "stride_time_s": self.stride_time_s, "stride_length_m": self.stride_length_m}
        np.savez(Path(path), __kind__=np.array("CurveSet"), __meta__=np.array(json.dumps(meta)),
                 positions=self.positions, values=self.values, weights=self.weights)

    @staticmethod
    def load(path: str | Path) -> CurveSet:
        try:
            with np.load(Path(path), allow_pickle=False) as z:
                if str(z["__kind__"]) != "CurveSet":
                    raise GaitError(f"{path}: expected a CurveSet .npz, found {z['__kind__']}")
                meta = json.loads(str(z["__meta__"]))
                return CurveSet(meta["name"], tuple(meta["coordinate_names"]), z["positions"], z["values"],
                                z["weights"], meta["stride_time_s"], meta["stride_length_m"])
        except NPZ_ERRORS as exc:
            raise GaitError(f"{path}: cannot read CurveSet .npz ({npz_reason(exc)})") from None


LIBRARY_DIR = Path(__file__).parent / "library"


def default_library() -> list[CurveSet]:
    """The built-in reference library: fitted curves of the 11 C0 cycles of Falisse et al. (2019).

    Derived by ``gaitpredict curves build-library``; needs no network and no dataset cache.
    """
    files = sorted(LIBRARY_DIR.glob("C0-*.npz"), key=lambda p: int(p.stem.split("-")[1]))
    if not files:
        raise GaitError(f"no built-in reference library in {LIBRARY_DIR}; run: gaitpredict curves build-library")
    sets = [CurveSet.load(f) for f in files]
    for s in sets:
        if s.coordinate_names != C.COORDINATES:
            raise GaitError(f"{s.name}: library coordinates do not match the model")
    return sets


def select(library: list[CurveSet], spec: str) -> list[CurveSet]:
    """Cycles by 1-based spec: ``"1-8"``, ``"3"``, ``"1,4,9-11"``."""
    chosen = []
    for part in spec.split(","):
        part = part.strip()
        try:
            if "-" in part:
                a, b = (int(x) for x in part.split("-"))
                ids = range(a, b + 1)
            else:
                ids = [int(part)]
        except ValueError:
            raise GaitError(f"cycle selection {spec!r}: expected e.g. 1-8 or 1,3,9-11") from None
        for i in ids:
            if not 1 <= i <= len(library):
                raise GaitError(f"cycle selection {spec!r}: cycle {i} out of range 1..{len(library)}")
            chosen.append(library[i - 1])
    return chosen
