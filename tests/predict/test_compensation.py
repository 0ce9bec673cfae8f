"""What emerged: gait cycles resampled from rollouts, GaitCycles and CurveSets, and the per-coordinate
comparison, on synthetic cases whose answers are known."""

import copy

import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.data.artefacts import ClipInfo, GaitCycle
from gaitpredict.model import skeleton
from gaitpredict.predict import compensation as P
from gaitpredict.sim.rollout import Rollout

TX, TZ = C.index("pelvis_tx"), C.index("pelvis_tz")


def test_reference_cycle_is_one_cycle_from_zero(library):
    curves = library[3]
    q = P.reference_cycle(curves)
    assert q.shape == (101, 29)
    exact = curves.evaluate(np.linspace(0, 1, 101))[0]
    others = [j for j in range(29) if j not in (TX, TZ)]
    np.testing.assert_allclose(q[:, others], exact[:, others], atol=1e-6)
    assert q[0, TX] == q[0, TZ] == 0.0  # progression and lateral position from the cycle's start
    np.testing.assert_allclose(q[:, TZ], exact[:, TZ] - exact[0, TZ], atol=1e-6)
    np.testing.assert_allclose(q[:, TX], exact[:, TX] - exact[0, TX], atol=1e-6)
    assert q[-1, TX] == pytest.approx(curves.stride_length_m, abs=1e-6)  # one stride forward


def test_gait_cycle_samples_wrap_and_progress():
    n = 100
    rng = np.random.default_rng(1)
    values = rng.normal(size=(n, 29))
    info = ClipInfo(source="t", subject="s", trial="x", coordinate_names=C.COORDINATES, units=("rad",) * 29)
    cyc = GaitCycle(info, values, 1.1, 1.3, np.zeros(29))
    out = P.gait_cycle_samples(cyc)
    assert out.shape == (101, 29)
    others = [j for j in range(29) if j not in (TX, TZ)]
    np.testing.assert_allclose(out[:n, others], values[:, others], atol=1e-12)  # samples at k / n
    np.testing.assert_allclose(out[n, others], values[0, others], atol=1e-12)  # 100 % is 0 % again
    np.testing.assert_allclose(out[:n, TZ], values[:, TZ] - values[0, TZ], atol=1e-12)
    grid = np.linspace(0, 1, 101)
    expected_tx = 1.3 * grid + np.append(values[:, TX], values[0, TX]) - values[0, TX]
    np.testing.assert_allclose(out[:, TX], expected_tx, atol=1e-12)


def _rollout_following(curves, cycles: float, start_phase: float = 0.0, dt: float = 0.002) -> Rollout:
    """A rollout whose body follows ``curves`` exactly, heel strikes at every whole phase."""
    period = curves.stride_time_s
    steps = int(cycles * period / dt)
    t = (np.arange(steps) + 1) * dt  # Rollout.time_s
    qpos = skeleton.qpos_from_coordinates(curves.targets(start_phase + t / period))
    strikes = [round((k - start_phase) * period, 3) for k in range(1, int(start_phase + cycles) + 1)]
    hs = {"r": strikes, "l": [s - period / 2 for s in strikes]}
    return Rollout(start_phase, period, dt, len(strikes) - (start_phase > 0), "", 0.0, hs, qpos,
                   np.zeros((steps, 2)), 0.0, steps)


@pytest.mark.parametrize("start_phase", [0.0, 0.4])
def test_cycle_coordinates_resample_heel_strike_to_heel_strike(library, start_phase):
    curves = library[0]
    r = _rollout_following(curves, 2.5 if start_phase == 0 else 2.8, start_phase)
    bounds = r.cycle_bounds()
    assert len(bounds) == 2
    for k, (a, b) in enumerate(bounds):
        got = P.cycle_coordinates(r, k)
        assert got.shape == (101, 29)
        # the rows a..b are the times time_s[a]..time_s[b]: their phases, resampled evenly
        phases = start_phase + np.linspace(r.time_s[a], r.time_s[b], 101) / r.period_s
        assert phases[0] == pytest.approx(k + 1 if start_phase else k, abs=0.01)
        assert phases[-1] == pytest.approx(phases[0] + 1, abs=0.01)
        want = curves.targets(phases)
        want[:, [TX, TZ]] -= want[0, [TX, TZ]]
        # (linear interpolation between 2 ms rows: 1e-4 rad, and the turn into the cycle's direction
        # of progression, here under 2e-4 rad; one row off would be about 1e-2)
        np.testing.assert_allclose(got, want, atol=3e-4)
    assert P.cycle_coordinates(r, 2) is None  # not completed


def test_cycle_coordinates_unwrap_the_heading(library):
    curves = library[0]
    r = _rollout_following(curves, 1.2)
    j = C.index("pelvis_rotation")
    coords = skeleton.coordinates_from_qpos(r.qpos)
    turn = np.linspace(0, 2 * np.pi, r.steps)  # the body turns a full circle over the walk
    coords[:, j] += turn
    r.qpos[:] = skeleton.qpos_from_coordinates(coords)
    got = P.cycle_coordinates(r, 0)
    a, b = r.cycle_bounds()[0]
    assert np.all(np.abs(np.diff(got[:, j])) < 0.2)  # no jump of 2 pi
    assert got[-1, j] - got[0, j] == pytest.approx(coords[b, j] - coords[a, j], abs=1e-6)


def test_compensations_rows():
    grid = np.linspace(0, 1, 101)
    ref = np.zeros((101, 29))
    pred = np.zeros((101, 29))
    knee, ty = C.index("knee_angle_r"), C.index("pelvis_ty")
    ref[:, knee] = np.deg2rad(-60) * np.sin(np.pi * grid)  # 0 .. -60 deg
    pred[:, knee] = np.deg2rad(-20) * np.sin(np.pi * grid) + np.deg2rad(5)  # 5 .. -15 deg
    ref[:, ty] = 0.9 + 0.02 * grid
    pred[:, ty] = 0.85 + 0.05 * grid
    pred[:, TX] = 5.0  # not compared: progression
    rows = P.compensations(pred, ref)
    assert [r["coordinate"] for r in rows] == [n for n in C.COORDINATES if n != "pelvis_tx"]
    by = {r["coordinate"]: r for r in rows}
    k = by["knee_angle_r"]
    assert k["unit"] == "deg"
    assert k["range_ref"] == pytest.approx(60, abs=1e-9) and k["range_pred"] == pytest.approx(20, abs=1e-9)
    assert k["peak_ref"] == pytest.approx(0, abs=1e-9) and k["peak_pred"] == pytest.approx(5, abs=1e-9)
    assert k["min_ref"] == pytest.approx(-60, abs=1e-9) and k["min_pred"] == pytest.approx(-15, abs=1e-9)
    assert k["range_change"] == pytest.approx(-40, abs=1e-9)
    mean_sin = np.mean(np.sin(np.pi * grid))
    assert k["mean_ref"] == pytest.approx(-60 * mean_sin) and k["mean_pred"] == pytest.approx(5 - 20 * mean_sin)
    assert k["mean_change"] == pytest.approx(k["mean_pred"] - k["mean_ref"])
    t = by["pelvis_ty"]
    assert t["unit"] == "m"  # translations stay in metres
    assert t["range_ref"] == pytest.approx(0.02) and t["range_pred"] == pytest.approx(0.05)
    assert t["mean_change"] == pytest.approx(0.875 - 0.91)
    for name, r in by.items():  # everything else is equal: no change
        if name not in ("knee_angle_r", "pelvis_ty"):
            assert r["range_change"] == 0.0 and r["mean_change"] == 0.0, name
    assert all(isinstance(v, float) for r in rows for k_, v in r.items() if k_ not in ("coordinate", "unit"))


def test_cycle_coordinates_are_the_same_whichever_way_the_walk_heads(library):
    """A walk turned about the vertical (and moved) gives the same cycle: the gait lab's frame of
    progression, not the world's."""
    from scipy.spatial.transform import Rotation

    r = _rollout_following(library[0], 1.2)
    plain = P.cycle_coordinates(r, 0)
    turned = copy.deepcopy(r)
    turn = Rotation.from_euler("y", 1.9)  # about 109 deg away from +x
    turned.qpos[:, 0:3] = turn.apply(r.qpos[:, 0:3]) + [3.0, 0.0, -2.0]
    q = (turn * Rotation.from_quat(r.qpos[:, [4, 5, 6, 3]])).as_quat()
    turned.qpos[:, 3], turned.qpos[:, 4:7] = q[:, 3], q[:, 0:3]
    np.testing.assert_allclose(P.cycle_coordinates(turned, 0), plain, atol=1e-9)
