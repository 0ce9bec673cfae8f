"""Preprocessing: a raw trial (``ReferenceClip``) to periodic gait cycles (``GaitCycle``).

Steps, as in Bonis et al.: rotate the trial so its mean heading points along +x; cut cycles at
right heel strikes (phase 0 at the first right foot contact); close each cycle so that it is
exactly periodic; resample it to a fixed number of samples; rebuild the left side of right-only
data by a half-cycle shift.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from gaitpredict import coordinates as C
from gaitpredict.data.artefacts import ClipInfo, GaitCycle, ReferenceClip
from gaitpredict.errors import GaitError

#: Sagittal thigh and shank lengths (m) of the subject, for kinematic heel-strike detection
#: (hip-to-knee and knee-to-ankle distances of subject1, Falisse et al. 2019).
THIGH_M = 0.397
SHANK_M = 0.416

_PELVIS_ROT = ("pelvis_tilt", "pelvis_list", "pelvis_rotation")


def to_model_names(clip: ReferenceClip) -> dict[str, np.ndarray]:
    """Columns keyed by model coordinate names; right-only unsuffixed names become ``_r``."""
    out = {}
    for j, name in enumerate(clip.info.coordinate_names):
        key = f"{name}_r" if name in C.UNSUFFIXED else name
        out[key] = clip.values[:, j]
    return out


def foot_forward_m(hip_flexion: np.ndarray, knee_angle: np.ndarray) -> np.ndarray:
    """Sagittal ankle position ahead of the hip (m), from hip flexion and knee angle (rad)."""
    return THIGH_M * np.sin(hip_flexion) + SHANK_M * np.sin(hip_flexion + knee_angle)


def detect_right_heel_strikes(clip: ReferenceClip) -> np.ndarray:
    """Sample indices of right heel strikes in a multi-stride trial.

    Kinematic rule of Zeni et al. (2008): heel strike where the foot is furthest ahead of the
    pelvis; here the foot's sagittal position from hip flexion and knee angle. Peaks closer than
    0.6 s apart are merged (no walking stride is shorter).
    """
    cols = to_model_names(clip)
    for need in ("hip_flexion_r", "knee_angle_r"):
        if need not in cols:
            raise GaitError(f"{clip.info.source}: heel-strike detection needs column {need}")
    x = foot_forward_m(cols["hip_flexion_r"], cols["knee_angle_r"])
    t = clip.time
    peaks = [i for i in range(1, len(x) - 1) if x[i] >= x[i - 1] and x[i] > x[i + 1]]
    strikes: list[int] = []
    for i in peaks:
        if strikes and t[i] - t[strikes[-1]] < 0.6:
            if x[i] > x[strikes[-1]]:
                strikes[-1] = i
            continue
        strikes.append(i)
    return np.array(strikes, dtype=int)


#: Width (fraction of the cycle) of the slope correction at the seam.
SEAM_WIDTH = 0.05


def _closing_correction(s: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Smooth correction c(s) such that x - c is periodic in value and slope on s in [0, 1].

    The value gap d (end minus start) is spread linearly over the cycle (drift removal); the slope
    gap g is removed by two bumps b(s) = s exp(-s / w) at the seam only, so peaks mid-cycle
    keep their measured values: c(s) = d s - g/2 (b(s) + b(1 - s)).
    """
    h0, h1 = s[1] - s[0], s[-1] - s[-2]
    slope0 = (-3 * x[0] + 4 * x[1] - x[2]) / (2 * h0)
    slope1 = (3 * x[-1] - 4 * x[-2] + x[-3]) / (2 * h1)
    d = x[-1] - x[0]
    w = SEAM_WIDTH
    bump = lambda u: u * np.exp(-u / w)  # noqa: E731  b(0) = 0, b'(0) = 1, negligible beyond 5 w
    # the linear term has equal slopes at both ends, so only the measured slope gap remains
    g = slope1 - slope0
    return d * s - 0.5 * g * (bump(s) + bump(1.0 - s))


def _set_heading(cols: dict[str, np.ndarray]) -> float:
    """Rotate pelvis orientation and translation so the mean heading is +x; returns the angle (rad)."""
    dx = cols["pelvis_tx"][-1] - cols["pelvis_tx"][0]
    dz = cols["pelvis_tz"][-1] - cols["pelvis_tz"][0]
    heading = math.atan2(-dz, dx)  # rotation about +y (up) that takes +x to the walking direction
    undo = Rotation.from_euler("Y", -heading)
    eul = np.stack([cols[n] for n in _PELVIS_ROT], axis=1)
    rot = undo * Rotation.from_euler("ZXY", eul)
    eul2 = np.unwrap(rot.as_euler("ZXY"), axis=0)
    for j, n in enumerate(_PELVIS_ROT):
        cols[n] = eul2[:, j]
    pos = np.stack([cols["pelvis_tx"], cols["pelvis_ty"], cols["pelvis_tz"]], axis=1)
    pos = undo.apply(pos)
    cols["pelvis_tx"], cols["pelvis_ty"], cols["pelvis_tz"] = pos[:, 0], pos[:, 1], pos[:, 2]
    return heading


def cycle_from_segment(clip: ReferenceClip, start: int, stop: int, *, nsample: int = 100,
                       rebuild_left: bool | None = None, trial: str | None = None) -> GaitCycle:
    """One ``GaitCycle`` from samples ``start..stop`` (inclusive) of a clip, heel strike to heel strike."""
    cols = {k: v[start:stop + 1].astype(float) for k, v in to_model_names(clip).items()}
    missing_pelvis = [n for n in C.PELVIS if n not in cols]
    if missing_pelvis:
        raise GaitError(f"{clip.info.source}: missing column(s) {', '.join(missing_pelvis)}")
    t = clip.time[start:stop + 1]
    period = float(t[-1] - t[0])
    if period <= 0.2:
        raise GaitError(f"{clip.info.source}: gait cycle of {period:.3f} s is too short")
    s = (t - t[0]) / period
    _set_heading(cols)
    stride = float(cols["pelvis_tx"][-1] - cols["pelvis_tx"][0])
    cols["pelvis_tx"] = cols["pelvis_tx"] - cols["pelvis_tx"][0]
    cols["pelvis_tz"] = cols["pelvis_tz"] - np.mean(cols["pelvis_tz"])
    right_only = not any(n.endswith("_l") and n in cols for n in C.COORDINATES)
    if rebuild_left is None:
        rebuild_left = right_only
    phase = np.arange(nsample) / nsample
    values = np.zeros((nsample, len(C.COORDINATES)))
    mismatch = np.zeros(len(C.COORDINATES))
    filled = np.zeros(len(C.COORDINATES), dtype=bool)
    for j, name in enumerate(C.COORDINATES):
        if name not in cols:
            continue
        x = cols[name]
        if name == "pelvis_tx":
            x = x - stride * s  # periodic deviation from steady progression
        corr = _closing_correction(s, x)
        mismatch[j] = x[-1] - x[0]
        xc = x - corr
        xc[-1] = xc[0]
        values[:, j] = CubicSpline(s, xc, bc_type="periodic")(phase)
        filled[j] = True
    if rebuild_left:
        if nsample % 2:
            raise GaitError("rebuilding the left side needs an even number of samples")
        half = nsample // 2
        for j, name in enumerate(C.COORDINATES):
            if name.endswith("_l"):
                src = C.index(C.side_swapped(name))
                values[:, j] = np.roll(values[:, src], -half)
                mismatch[j] = mismatch[src]
                filled[j] = filled[src]
            elif not name.endswith("_r") and name != "pelvis_tx" and filled[j]:
                # Pelvis and trunk made left-right symmetric, to match legs that are: the left leg
                # copies the right one half a cycle later, relative to the pelvis, so the pelvis half
                # a cycle later must be the mirror image, or the left stance foot slides.
                sign = -1.0 if name in C.MIRROR_SIGN_FLIP else 1.0
                values[:, j] = 0.5 * (values[:, j] + sign * np.roll(values[:, j], -half))
    absent = [n for n, f in zip(C.COORDINATES, filled) if not f]
    missing = [n for n in absent if n not in C.FILLABLE]
    if missing:
        raise GaitError(f"{clip.info.source}: missing column(s) {', '.join(missing)}")
    notes = clip.info.notes + (("left side rebuilt from the right by a half-cycle shift",) if rebuild_left else ())
    if absent:
        mean = library_mean_cycle(nsample)
        for n in absent:
            values[:, C.index(n)] = mean[:, C.index(n)]
        notes += (f"not in the file (its model has no such joint), filled from the built-in library's mean "
                  f"C0 cycle: {', '.join(absent)}",)
    grf = np.zeros(0)
    if clip.grf_vertical_bw.size:
        g = clip.grf_vertical_bw[start:stop + 1]
        grf = np.interp(phase, s, g)
    info = ClipInfo(source=clip.info.source, subject=clip.info.subject, trial=trial or clip.info.trial,
                    coordinate_names=C.COORDINATES,
                    units=tuple("m" if n in C.TRANSLATIONS else "rad" for n in C.COORDINATES),
                    stride_time_s=period, notes=notes, filled_coordinates=tuple(absent))
    return GaitCycle(info=info, values=values, stride_time_s=period, stride_length_m=stride,
                     closure_mismatch=mismatch, grf_vertical_bw=grf)


@lru_cache(maxsize=4)
def library_mean_cycle(nsample: int = 100) -> np.ndarray:
    """Mean over the built-in library's C0 cycles of every coordinate (nsample x 29) at phases
    ``k / nsample``, rad / m (``pelvis_tx`` as the periodic deviation). What fills the coordinates
    a file lacks (arms, lumbar)."""
    from gaitpredict.curves.curveset import default_library

    phase = np.arange(nsample) / nsample
    curves = [cs.evaluate(phase)[0] for cs in default_library()]
    mean = np.mean(curves, axis=0)
    j = C.index("pelvis_tx")
    mean[:, j] -= np.mean([cs.stride_length_m for cs in default_library()]) * phase
    mean.flags.writeable = False
    return mean


#: Shortest and longest plausible walking stride (s), for a file holding one cycle.
_STRIDE_S = (0.6, 2.5)


def single_cycle(clip: ReferenceClip) -> bool:
    """Whether the clip is one gait cycle from right heel strike to right heel strike: no heel
    strike inside it (away from its ends), a plausible stride time, and the right foot about as
    far ahead of the pelvis at both ends as anywhere in the cycle (Zeni et al.'s heel-strike rule)."""
    duration = float(clip.time[-1] - clip.time[0])
    if not _STRIDE_S[0] <= duration <= _STRIDE_S[1]:
        return False
    cols = to_model_names(clip)
    if "hip_flexion_r" not in cols or "knee_angle_r" not in cols:
        return False
    x = foot_forward_m(cols["hip_flexion_r"], cols["knee_angle_r"])
    t = clip.time - clip.time[0]
    inner = [i for i in detect_right_heel_strikes(clip) if 0.1 * duration < t[i] < 0.9 * duration]
    top = x.max() - 0.15 * (x.max() - x.min())
    return not inner and x[0] >= top and x[-1] >= top


def cycles_from_clip(clip: ReferenceClip, *, nsample: int = 100, rebuild_left: bool | None = None) -> list[GaitCycle]:
    """Every gait cycle of a clip: the whole clip when it is one time-normalised cycle
    (``info.stride_time_s`` set) or holds a single cycle (``single_cycle``), else the strides
    between detected right heel strikes."""
    if clip.info.stride_time_s is not None:
        return [cycle_from_segment(clip, 0, len(clip.time) - 1, nsample=nsample, rebuild_left=rebuild_left)]
    strikes = detect_right_heel_strikes(clip)
    if len(strikes) < 2 and single_cycle(clip):
        from dataclasses import replace

        one = replace(clip, info=replace(clip.info, notes=clip.info.notes + (
            "the file holds a single gait cycle (right heel strike at both ends): used whole",)))
        return [cycle_from_segment(one, 0, len(clip.time) - 1, nsample=nsample, rebuild_left=rebuild_left)]
    if len(strikes) < 2:
        raise GaitError(f"{clip.info.source}: found {len(strikes)} right heel strike(s); need two for a cycle "
                        "(or a file holding one cycle from right heel strike to right heel strike)")
    return [cycle_from_segment(clip, a, b, nsample=nsample, rebuild_left=rebuild_left, trial=f"{clip.info.trial}-{k + 1}")
            for k, (a, b) in enumerate(zip(strikes[:-1], strikes[1:]))]


def mirror_rmse_deg(clip: ReferenceClip, *, nsample: int = 100) -> dict[str, float]:
    """RMSE (deg) between the measured left side and the left side rebuilt from the right."""
    measured = cycle_from_segment(clip, 0, len(clip.time) - 1, nsample=nsample, rebuild_left=False)
    rebuilt = cycle_from_segment(clip, 0, len(clip.time) - 1, nsample=nsample, rebuild_left=True)
    out = {}
    for j, name in enumerate(C.COORDINATES):
        if name.endswith("_l"):
            out[name] = float(np.degrees(np.sqrt(np.mean((measured.values[:, j] - rebuilt.values[:, j]) ** 2))))
    return out


def falisse_cycles(nsample: int = 100) -> list[GaitCycle]:
    """The 11 C0 cycles of Falisse et al. (2019), from the dataset cache."""
    from gaitpredict.data import readers, registry

    clips = readers.read_falisse_mat(registry.path("falisse2019", "ExperimentalData.mat"))
    return [cycles_from_clip(c, nsample=nsample)[0] for c in clips]
