"""The data artefacts: a raw trial (``ReferenceClip``) and one periodic cycle (``GaitCycle``).

Both save to and load from ``.npz``; arrays are SI units and radians.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from gaitpredict.errors import NPZ_ERRORS, GaitError, npz_reason


@dataclass(frozen=True)
class ClipInfo:
    """Static description of a trial."""

    source: str
    subject: str
    trial: str
    coordinate_names: tuple[str, ...]
    #: Units of ``values`` columns: "rad" for angles, "m" for translations (always SI inside).
    units: tuple[str, ...]
    sample_rate_hz: float | None = None
    stride_time_s: float | None = None
    notes: tuple[str, ...] = ()
    #: Coordinates the source did not have, filled from the built-in library's mean cycle.
    filled_coordinates: tuple[str, ...] = ()


@dataclass(frozen=True)
class ReferenceClip:
    """A raw trial: ``time`` (n,) in s, ``values`` (n x ncoord) in rad / m."""

    info: ClipInfo
    time: np.ndarray
    values: np.ndarray
    #: Right-foot vertical ground reaction force (n,), in body weights; empty when not measured.
    grf_vertical_bw: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.info.coordinate_names.index(name)]

    def save(self, path: str | Path) -> None:
        _save(path, "ReferenceClip", asdict(self.info), time=self.time, values=self.values,
              grf_vertical_bw=self.grf_vertical_bw)

    @staticmethod
    def load(path: str | Path) -> ReferenceClip:
        meta, arrays = _load(path, "ReferenceClip")
        return ReferenceClip(info=_info(meta), time=arrays["time"], values=arrays["values"],
                             grf_vertical_bw=arrays["grf_vertical_bw"])


@dataclass(frozen=True)
class GaitCycle:
    """One periodic gait cycle, phase 0 at right heel strike.

    ``values`` (nsample x 29) holds the model coordinates (``coordinates.COORDINATES``) at phases
    ``k / nsample``; angles in rad, translations in m. ``pelvis_tx`` holds the periodic deviation
    from steady forward progression: the pelvis position is ``stride_length_m * phase + values``.
    ``closure_mismatch`` (29,) is the end-minus-start gap that closing the cycle removed.
    """

    info: ClipInfo
    values: np.ndarray
    stride_time_s: float
    stride_length_m: float
    closure_mismatch: np.ndarray
    grf_vertical_bw: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def phase(self) -> np.ndarray:
        n = self.values.shape[0]
        return np.arange(n) / n

    @property
    def speed_m_s(self) -> float:
        return self.stride_length_m / self.stride_time_s

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.info.coordinate_names.index(name)]

    def save(self, path: str | Path) -> None:
        meta = asdict(self.info) | {"stride_time_s_cycle": self.stride_time_s, "stride_length_m": self.stride_length_m}
        _save(path, "GaitCycle", meta, values=self.values, closure_mismatch=self.closure_mismatch,
              grf_vertical_bw=self.grf_vertical_bw)

    @staticmethod
    def load(path: str | Path) -> GaitCycle:
        meta, arrays = _load(path, "GaitCycle")
        return GaitCycle(info=_info(meta), values=arrays["values"], stride_time_s=meta["stride_time_s_cycle"],
                         stride_length_m=meta["stride_length_m"], closure_mismatch=arrays["closure_mismatch"],
                         grf_vertical_bw=arrays["grf_vertical_bw"])


def _info(meta: dict) -> ClipInfo:
    names = ClipInfo.__dataclass_fields__
    kw = {k: meta[k] for k in names if k in meta}
    for k in ("coordinate_names", "units", "notes", "filled_coordinates"):
        kw[k] = tuple(kw.get(k, ()))
    return ClipInfo(**kw)


def _save(path, kind: str, meta: dict, **arrays) -> None:
    np.savez(Path(path), __kind__=np.array(kind), __meta__=np.array(json.dumps(meta)), **arrays)


def _load(path, kind: str) -> tuple[dict, dict]:
    try:
        with np.load(Path(path), allow_pickle=False) as z:
            found = str(z["__kind__"]) if "__kind__" in z else "?"
            if found != kind:
                raise GaitError(f"{path}: expected a {kind} .npz, found {found}")
            meta = json.loads(str(z["__meta__"]))
            arrays = {k: z[k] for k in z.files if not k.startswith("__")}
    except NPZ_ERRORS as exc:
        raise GaitError(f"{path}: cannot read {kind} .npz ({npz_reason(exc)})") from None
    return meta, arrays
