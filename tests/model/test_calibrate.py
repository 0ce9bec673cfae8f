"""Contact-sphere calibration on small synthetic cycles (from the built-in library; no dataset)."""

import mujoco
import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.data.artefacts import ClipInfo, GaitCycle
from gaitpredict.model import calibrate, skeleton

R = skeleton.ModelConfig().foot_sphere_radius_m
TARGET = R - calibrate.PENETRATION_M  # centre height of a sphere sinking PENETRATION_M


def _cycle(curves, n=40) -> GaitCycle:
    phase = np.arange(n) / n
    values = curves.evaluate(phase)[0]
    values[:, C.index("pelvis_tx")] -= curves.stride_length_m * phase
    info = ClipInfo(source="test", subject="s", trial=curves.name, coordinate_names=C.COORDINATES,
                    units=tuple("m" if c in C.TRANSLATIONS else "rad" for c in C.COORDINATES))
    return GaitCycle(info, values, curves.stride_time_s, curves.stride_length_m, np.zeros(29))


@pytest.fixture(scope="module")
def cycles(library):
    return [_cycle(library[0]), _cycle(library[1])]


def _sphere_heights(cycle: GaitCycle, names, contacts=None) -> np.ndarray:
    """Centre heights (nsample x len(names)) of the named spheres, posed by the cycle."""
    model = mujoco.MjModel.from_xml_string(skeleton.build_mjcf(contacts=contacts))
    data = mujoco.MjData(model)
    out = []
    for q in skeleton.qpos_from_coordinates(cycle.values):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        out.append([data.geom(n).xpos[1] for n in names])
    return np.array(out)


def test_mid_stance_heights_follow_the_sphere_offsets(cycles):
    contacts = dict(skeleton.subject_figures()["contacts"])
    base = calibrate.mid_stance_heights(cycles, contacts)
    assert set(base) == {"heel", "ball"}
    # the mean over the right heel's mid-stance (15-35 %) and the left's (65-85 %)
    names = ("heel_lat_r", "heel_med_r", "heel_lat_l", "heel_med_l")
    picked = []
    for c in cycles:
        h = _sphere_heights(c, names, contacts)
        right = (c.phase >= 0.15) & (c.phase <= 0.35)
        left = (c.phase >= 0.65) & (c.phase <= 0.85)
        picked += [h[right, :2].ravel(), h[left, 2:].ravel()]
    assert base["heel"] == pytest.approx(np.concatenate(picked).mean(), abs=1e-12)
    # raising the heel spheres by 1 cm in the (nearly level, mid-stance) foot raises them ~1 cm,
    # and leaves the ball spheres where they were
    raised = calibrate.mid_stance_heights(cycles, contacts | {"heel_y": contacts["heel_y"] + 0.01})
    assert raised["heel"] - base["heel"] == pytest.approx(0.01, rel=0.05)
    assert raised["ball"] == pytest.approx(base["ball"], abs=1e-12)


def test_calibrated_contacts_touch_the_floor_in_mid_stance(cycles):
    before = skeleton.subject_figures()["contacts"]
    contacts = calibrate.calibrate_contacts(cycles)
    lows = calibrate.mid_stance_heights(cycles, contacts)
    for group in ("heel", "ball"):
        assert lows[group] == pytest.approx(TARGET, abs=2e-5), group
    changed = {k for k in before if contacts[k] != before[k]}
    assert changed <= {"heel_y", "ball_y"}  # only the heights move
    # the fit is on these cycles: shifting the data by 1 cm shifts the heights by 1 cm
    lower = [GaitCycle(c.info, c.values + 0.01 * (np.arange(29) == C.index("pelvis_ty")), c.stride_time_s,
                       c.stride_length_m, c.closure_mismatch) for c in cycles]
    shifted = calibrate.calibrate_contacts(lower)
    for group in ("heel", "ball"):
        assert shifted[f"{group}_y"] - contacts[f"{group}_y"] == pytest.approx(-0.01, rel=0.05)


def test_ground_aligned_cycle_touches_the_floor_at_every_sample(cycles):
    cyc = cycles[0]
    aligned = calibrate.ground_aligned(cyc)
    j = C.index("pelvis_ty")
    others = [k for k in range(29) if k != j]
    np.testing.assert_array_equal(aligned.values[:, others], cyc.values[:, others])
    assert aligned.info.notes[-1].startswith("pelvis_ty aligned") and len(aligned.info.notes) == len(cyc.info.notes) + 1
    names = [f"{g}_{s}_{side}" for g in ("heel", "ball", "fore") for s in ("lat", "med") for side in "rl"]
    lowest = _sphere_heights(aligned, names).min(axis=1) - R  # the lowest sphere point
    np.testing.assert_allclose(lowest, -calibrate.PENETRATION_M, atol=1e-9)
    before = _sphere_heights(cyc, names).min(axis=1) - R
    assert np.ptp(before) > 0.005  # it was not aligned before (floated and sank over the cycle)


def test_forefoot_spheres_reach_the_penetration_at_their_lowest(library):
    from gaitpredict.sim import reference

    subset = library[:2]
    contacts = calibrate.calibrate_forefoot(subset)
    assert contacts["fore_x"] == calibrate.FOREFOOT_X and contacts["fore_z"] == calibrate.FOREFOOT_Z
    model = mujoco.MjModel.from_xml_string(skeleton.build_mjcf(contacts=contacts))
    data = mujoco.MjData(model)
    lowest = {"lat": np.inf, "med": np.inf}
    for curves in subset:
        qpos, _ = reference.reference_qpos_qvel(model, curves, np.linspace(0, 1, 201))
        for q in qpos:
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            for k in lowest:
                lowest[k] = min(lowest[k], *(data.geom(f"fore_{k}_{s}").xpos[1] for s in "rl"))
    for k, h in lowest.items():  # (the foot is pitched at push-off: a y offset is not a height offset)
        assert h == pytest.approx(TARGET, abs=1e-6), k
