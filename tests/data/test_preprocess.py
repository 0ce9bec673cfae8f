import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.data import preprocess, readers, registry
from gaitpredict.data.artefacts import ClipInfo, GaitCycle, ReferenceClip

#: Per-coordinate RMSE bound (deg) of the rebuilt left side vs the measured one in
#: IK_average_walking_FGC.mat; measured worst is 4.98 deg (subtalar), see docs/data.md.
MIRROR_RMSE_BOUND_DEG = 5.5


def test_eleven_cycles_periodic_with_both_legs(falisse_cycles):
    assert len(falisse_cycles) == 11
    for c in falisse_cycles:
        assert c.values.shape == (100, 29)
        assert np.all(np.isfinite(c.values))
        # Periodic: no jump across the seam (the step from the last sample to the first is like any other).
        wrap = np.concatenate([c.values[-2:], c.values[:2]])
        inner = np.abs(np.diff(c.values, axis=0)).max(axis=0)
        assert np.all(np.abs(np.diff(wrap, axis=0)).max(axis=0) <= 1.05 * inner + 1e-9)
        # Left leg rebuilt: a half-cycle shift of the right.
        np.testing.assert_array_equal(c.column("knee_angle_l"), np.roll(c.column("knee_angle_r"), -50))
        assert 1.2 < c.speed_m_s < 1.5 and 0.95 < c.stride_time_s < 1.15


def test_phase_zero_is_right_heel_strike(falisse_cycles):
    for c in falisse_cycles:
        grf = c.grf_vertical_bw
        assert grf[0] < 0.15 and grf[5] > grf[0]  # load rises right after phase 0
        assert grf[70] < 0.05  # right foot in swing


def test_heading_points_along_x():
    clip = _synthetic_walk()
    heading = np.deg2rad(30.0)  # walking 30 deg to the left of +x (rotation about +y)
    v = clip.values.copy()
    tx = v[:, C.index("pelvis_tx")].copy()
    v[:, C.index("pelvis_tx")] = tx * np.cos(heading)
    v[:, C.index("pelvis_tz")] = -tx * np.sin(heading)
    v[:, C.index("pelvis_rotation")] = heading
    turned = ReferenceClip(clip.info, clip.time, v)
    for c in preprocess.cycles_from_clip(turned):
        assert c.stride_length_m == pytest.approx(1.3 * 1.1, abs=0.03)
        assert abs(c.closure_mismatch[C.index("pelvis_tz")]) < 1e-9
        np.testing.assert_allclose(c.column("pelvis_rotation"), 0.0, atol=1e-9)


def test_closing_correction_makes_value_and_slope_periodic():
    s = np.linspace(0, 1, 201)
    x = np.sin(2 * np.pi * s) + 0.3 * s + 0.2 * s**2  # value and slope gaps at the seam
    y = x - preprocess._closing_correction(s, x)
    h = s[1]
    slope0 = (-3 * y[0] + 4 * y[1] - y[2]) / (2 * h)
    slope1 = (3 * y[-1] - 4 * y[-2] + y[-3]) / (2 * h)
    assert y[-1] == pytest.approx(y[0], abs=1e-12)
    assert slope1 == pytest.approx(slope0, abs=0.01)
    mid = slice(60, 141)  # away from the seam only the linear drift is removed
    np.testing.assert_allclose(y[mid], (x - (x[-1] - x[0]) * s)[mid], atol=1e-3)


def test_closure_mismatch_reported(falisse_cycles):
    worst = max(np.degrees(np.abs(c.closure_mismatch[C.index("elbow_flex_r")])) for c in falisse_cycles)
    assert worst > 1.0  # the raw cycles' ends really differ; the gap is reported, then removed


def test_mirror_rmse_bound(falisse_cache):
    clip = readers.read_falisse_ik_average(registry.path("falisse2019", "IK_average_walking_FGC.mat"))
    rmse = preprocess.mirror_rmse_deg(clip)
    assert set(rmse) == {n for n in C.COORDINATES if n.endswith("_l")}
    assert max(rmse.values()) < MIRROR_RMSE_BOUND_DEG
    assert rmse["knee_angle_l"] < 1.5


def _synthetic_walk(n_strides=4, period=1.1, rate=100.0):
    t = np.arange(0, n_strides * period, 1 / rate)
    ph = t / period
    names = C.COORDINATES
    values = np.zeros((t.size, len(names)))
    values[:, C.index("hip_flexion_r")] = np.deg2rad(10 + 20 * np.cos(2 * np.pi * ph))
    values[:, C.index("knee_angle_r")] = np.deg2rad(-30 + 25 * np.cos(2 * np.pi * (ph - 0.1)))
    values[:, C.index("pelvis_tx")] = 1.3 * t
    values[:, C.index("pelvis_ty")] = 0.9
    for n in names:
        if n.endswith("_l"):
            values[:, C.index(n)] = np.roll(values[:, C.index(C.side_swapped(n))], -int(period * rate / 2))
    info = ClipInfo("synthetic", "s", "walk", names, tuple("m" if n in C.TRANSLATIONS else "rad" for n in names),
                    sample_rate_hz=rate)
    return ReferenceClip(info, t, values)


def test_heel_strikes_on_multi_stride_trial():
    clip = _synthetic_walk()
    strikes = preprocess.detect_right_heel_strikes(clip)
    # foot furthest forward at phase ~0.03 of each stride for these curves
    np.testing.assert_allclose(np.diff(clip.time[strikes]), 1.1, atol=0.02)
    cycles = preprocess.cycles_from_clip(clip)
    assert len(cycles) == len(strikes) - 1
    assert cycles[0].stride_time_s == pytest.approx(1.1, abs=0.02)


def test_artefacts_roundtrip_exact(tmp_path, falisse_cycles):
    c = falisse_cycles[3]
    c.save(tmp_path / "c.npz")
    back = GaitCycle.load(tmp_path / "c.npz")
    assert back.info == c.info
    np.testing.assert_array_equal(back.values, c.values)
    np.testing.assert_array_equal(back.grf_vertical_bw, c.grf_vertical_bw)
    assert back.stride_time_s == c.stride_time_s
    clip = _synthetic_walk()
    clip.save(tmp_path / "r.npz")
    r = ReferenceClip.load(tmp_path / "r.npz")
    assert r.info == clip.info
    np.testing.assert_array_equal(r.values, clip.values)
