"""Realism measures on walks whose answer is known by construction."""

import numpy as np
import pytest

from gaitpredict.model import skeleton
from gaitpredict.sim import realism
from gaitpredict.sim.rollout import Rollout

DT = 0.002
PERIOD = 1.0  # s; 500 steps a cycle


def synthetic_walk(stance: float = 0.6, bounce: bool = False, peak_bw: float = 1.1, cycles: int = 6,
                   flicker: bool = False) -> Rollout:
    """Right foot on the ground for the first ``stance`` of every cycle, the left half a cycle later;
    each stance loaded with a double hump reaching ``peak_bw`` body weights."""
    model = skeleton.load_model()
    bw = realism.body_weight_n(model)
    n = int(cycles * PERIOD / DT)
    t = (np.arange(n) + 1) * DT
    grf = np.zeros((n, 2))
    for k, shift in enumerate((0.0, 0.5)):
        ph = ((t - shift) / PERIOD) % 1.0
        on = ph < stance
        s = ph[on] / stance
        grf[on, k] = bw * peak_bw * (np.sin(np.pi * s) ** 0.5) * (1 - 0.25 * np.sin(2 * np.pi * s) ** 2)
        if bounce:  # the foot leaves the ground for 10 ms early in each stance
            grf[on & (ph > 0.05) & (ph < 0.06), k] = 0.0
        if flicker:  # the loaded foot loses contact for one physics step in mid-stance
            grf[on & (ph > 0.3) & (np.roll(ph, 1) <= 0.3), k] = 0.0
    qpos = np.zeros((n, model.nq))
    qpos[:, 3] = 1.0
    qpos[:, 0] = 1.3 * t  # walking 1.3 m/s along x
    qpos[:, 1] = 0.95
    strikes_r = [c * PERIOD for c in range(1, cycles)]
    strikes_l = [c * PERIOD + 0.5 for c in range(cycles - 1)]
    return Rollout(0.0, PERIOD, DT, cycles - 1, "", 0.0, {"r": strikes_r, "l": strikes_l}, qpos, grf, 0.0, n)


def test_human_like_timing_is_measured():
    rows = realism.cycle_measures(synthetic_walk(stance=0.6))
    assert len(rows) == 5
    for r in rows:
        assert r["flight_pct"] == pytest.approx(0.0)
        assert r["double_support_pct"] == pytest.approx(20.0, abs=0.5)  # 2 x (0.6 - 0.5)
        assert r["stance_r_pct"] == pytest.approx(60.0, abs=0.5) and r["stance_l_pct"] == pytest.approx(60.0, abs=0.5)
        assert r["onsets_r"] == 1 and r["onsets_l"] == 1
        assert r["grf_peak_bw"] == pytest.approx(1.1, abs=0.02)
        assert r["step_time_asym_pct"] == pytest.approx(0.0, abs=0.5)
        assert r["speed_m_s"] == pytest.approx(1.3, rel=1e-3)


def test_flight_phase_and_bouncing_foot_are_caught():
    rows = realism.cycle_measures(synthetic_walk(stance=0.4, bounce=True))
    for r in rows:
        # 2 x (0.5 - 0.4) of the cycle in the air, plus 1 % for each foot's bounce
        assert r["flight_pct"] == pytest.approx(22.0, abs=0.5) and r["double_support_pct"] == 0.0
        assert r["onsets_r"] == 2 and r["onsets_l"] == 2
        assert r["breaks_r"] == 0 and r["breaks_l"] == 0  # 10 ms in the air: a bounce, not a break
    s = realism.summary(synthetic_walk(stance=0.4, bounce=True, peak_bw=2.5))
    assert not s["human_like"]
    assert not s["checks"]["flight_pct"] and not s["checks"]["onsets_r"] and not s["checks"]["grf_p95_bw"]


def test_a_one_step_contact_loss_is_a_break():
    for r in realism.cycle_measures(synthetic_walk(flicker=True)):
        assert r["onsets_r"] == 2 and r["onsets_l"] == 2
        assert r["breaks_r"] == 1 and r["breaks_l"] == 1
    for r in realism.cycle_measures(synthetic_walk()):
        assert r["breaks_r"] == 0 and r["breaks_l"] == 0


def test_grf_shape_correlates_with_the_measured_curve_only_when_it_looks_like_it():
    measured = realism.measured_grf_bw()
    assert measured is not None and 0.9 < measured.max() < 1.3
    good = realism.cycle_measures(synthetic_walk(stance=0.64))
    shifted = realism.cycle_measures(synthetic_walk(stance=0.3))
    assert np.mean([r["grf_corr_r"] for r in good]) > 0.8
    assert np.mean([r["grf_corr_r"] for r in shifted]) < np.mean([r["grf_corr_r"] for r in good]) - 0.2


def test_turn_is_the_largest_change_of_direction_over_the_walk():
    r = synthetic_walk(cycles=6)
    assert realism.turn_deg(r) == pytest.approx(0.0, abs=1e-9)  # straight along x
    t = np.arange(r.steps) * DT
    # turn 20 deg a cycle for the first 2 s, then walk straight: a turn the last cycles alone miss
    yaw = np.radians(20.0 * np.minimum(t, 2.0))
    r.qpos[:, 3], r.qpos[:, 5] = np.cos(yaw / 2), np.sin(yaw / 2)  # rotation about the vertical (y)
    assert realism.turn_deg(r) == pytest.approx(40.0, abs=0.1)  # from the first cycle's start (the walk's, phase 0)
    assert realism.summary(r)["worst"]["turn_deg"] == pytest.approx(40.0, abs=0.1)
    r.heel_strikes_s["r"] = []
    assert realism.turn_deg(r) is None
