"""Calibration of the foot contact spheres on the reference kinematics.

The contact spheres' heights in the foot frames are set so that, in mid-stance (15-35 % of the
cycle for the right foot, 65-85 % for the left), when the foot is flat, each sphere just touches
the floor (y = 0) on average over the C0 cycles posed by the measured coordinates. This absorbs the
offset between the lab's floor and the model's foot geometry. The model's toes are welded, so the
feet touch the floor through the heel and the ball of the foot only: a welded toe tip would sink
at toe-off, where the real foot bends at the toes and rolls over the ball.

Two forefoot spheres per foot sit ahead of the ball (``FOREFOOT_X``); each is set, on the ground-aligned
reference library, so that its lowest point over every cycle sinks at most ``PENETRATION_M``: they
carry the foot only at push-off, when the real foot rolls over its toes, and leave the alignment
of the references unchanged.
Regenerate with ``python -m gaitpredict.model.calibrate`` (heel and ball need the falisse2019
dataset; the forefoot only the built-in library).
"""

from __future__ import annotations

import json

import mujoco
import numpy as np

from gaitpredict.data.artefacts import GaitCycle
from gaitpredict.model import skeleton

#: Penetration (m) of the lowest sphere point at its lowest reference pose.
PENETRATION_M = 0.002

_SPHERES = {"heel": ("heel_lat_r", "heel_med_r", "heel_lat_l", "heel_med_l"),
            "ball": ("ball_lat_r", "ball_med_r", "ball_lat_l", "ball_med_l")}
_FOREFOOT = ("fore_lat_r", "fore_med_r", "fore_lat_l", "fore_med_l")


MID_STANCE = (0.15, 0.35)
#: Forefoot spheres: forward position in the calcaneus frame (m), and their half-spacing (m).
FOREFOOT_X, FOREFOOT_Z = 0.20, 0.025


def mid_stance_heights(cycles: list[GaitCycle], contacts: dict, cfg=skeleton.ModelConfig()) -> dict[str, float]:
    """Mean centre height (m) of each sphere group in its foot's mid-stance, over the cycles."""
    model = mujoco.MjModel.from_xml_string(skeleton.build_mjcf(cfg, contacts=contacts))
    data = mujoco.MjData(model)
    heights = {k: [] for k in _SPHERES}
    for cyc in cycles:
        phase = cyc.phase
        for k, qpos in enumerate(skeleton.qpos_from_coordinates(cyc.values)):
            data.qpos[:] = qpos
            mujoco.mj_kinematics(model, data)
            for group, names in _SPHERES.items():
                for n in names:
                    shift = 0.0 if n.endswith("_r") else 0.5
                    if MID_STANCE[0] <= (phase[k] - shift) % 1.0 <= MID_STANCE[1]:
                        heights[group].append(float(data.geom(n).xpos[1]))
    return {k: float(np.mean(v)) for k, v in heights.items()}


def calibrate_contacts(cycles: list[GaitCycle], cfg=skeleton.ModelConfig(), iterations: int = 3) -> dict:
    """Contact sphere positions with heights fitted to the cycles (see module docstring)."""
    contacts = dict(skeleton.subject_figures()["contacts"])
    target = cfg.foot_sphere_radius_m - PENETRATION_M
    for _ in range(iterations):
        lows = mid_stance_heights(cycles, contacts, cfg)
        for group in _SPHERES:
            contacts[f"{group}_y"] = contacts[f"{group}_y"] + (target - lows[group])
    return contacts


def calibrate_forefoot(library, cfg=skeleton.ModelConfig()) -> dict:
    """The contacts with forefoot spheres fitted to the reference ``library`` (CurveSets) (module
    docstring): per sphere (lateral, medial; one height for both feet) the height offset at which
    its lowest centre over all cycles and both feet is one radius less the penetration above the floor."""
    from gaitpredict.sim import reference

    contacts = dict(skeleton.subject_figures()["contacts"])
    contacts.update(fore_x=FOREFOOT_X, fore_z=FOREFOOT_Z, fore_y_lat=0.0, fore_y_med=0.0)
    model = mujoco.MjModel.from_xml_string(skeleton.build_mjcf(cfg, contacts=contacts))
    data = mujoco.MjData(model)
    grid = np.linspace(0.0, 1.0, 201)
    ids = {k: [model.geom(f"fore_{k}_{s}").id for s in "rl"] for k in ("lat", "med")}
    # per pose and sphere: the centre height at offset 0 and how much a unit y offset raises it
    # (the foot's y axis, vertical only when the foot is level; at push-off it is pitched)
    h0 = {k: [] for k in ids}
    up = {k: [] for k in ids}
    for curves in library:
        qpos, _ = reference.reference_qpos_qvel(model, curves, grid)
        for q in qpos:
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            for k, g in ids.items():
                h0[k] += [float(data.geom_xpos[i][1]) for i in g]
                up[k] += [float(data.geom_xmat[i][4]) for i in g]
    target = cfg.foot_sphere_radius_m - PENETRATION_M
    for k in ids:
        h, u = np.array(h0[k]), np.array(up[k])
        d, pose = 0.0, -1
        for _ in range(100):  # Newton on the lowest height, min(h + d u): concave, piecewise linear
            lowest = int(np.argmin(h + d * u))
            if lowest == pose:
                break
            pose, d = lowest, (target - h[lowest]) / u[lowest]
        contacts[f"fore_y_{k}"] = float(d)
    return contacts


def write_contacts(contacts: dict) -> None:
    fig = skeleton.subject_figures()
    fig["contacts"] = {k: (round(v, 6) if isinstance(v, float) else v) for k, v in contacts.items()}
    skeleton.FIGURES.write_text(json.dumps(fig, indent=1))


def ground_aligned(cycle: GaitCycle, cfg=skeleton.ModelConfig(), *, figures: dict | None = None) -> GaitCycle:
    """The cycle with pelvis_ty shifted, sample by sample, so that the lowest contact sphere just
    touches the floor when the skeleton (of ``figures``, default ``cfg.subject``'s) is posed by it.

    Measured pelvis heights and the model's rigid feet disagree by a few centimetres over the
    cycle (soft tissue, the welded toes): unaligned, the reference floats at heel strike and sinks
    at toe-off, and every simulation starting from it begins with a jump or a kick.
    """
    from dataclasses import replace

    from gaitpredict import coordinates as C

    model = mujoco.MjModel.from_xml_string(skeleton.build_mjcf(cfg, figures=figures))
    data = mujoco.MjData(model)
    spheres = [model.geom(n).id for names in _SPHERES.values() for n in names]
    spheres += [model.geom(n).id for n in _FOREFOOT if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) >= 0]
    r = cfg.foot_sphere_radius_m
    values = cycle.values.copy()
    j = C.index("pelvis_ty")
    for k, qpos in enumerate(skeleton.qpos_from_coordinates(cycle.values)):
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        lowest = float(min(data.geom_xpos[g][1] for g in spheres)) - r
        values[k, j] -= lowest + PENETRATION_M
    return replace(cycle, values=values, info=replace(cycle.info, notes=cycle.info.notes + (
        "pelvis_ty aligned so the lowest foot contact sphere touches the floor",)))


if __name__ == "__main__":
    from gaitpredict.curves.curveset import default_library

    write_contacts(calibrate_forefoot(default_library()))
    print("forefoot contact spheres written to", skeleton.FIGURES)
