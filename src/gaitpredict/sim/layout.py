"""The simulator's data layouts, in one place: where each coordinate sits in the state, where the
sensors sit in MuJoCo's ``sensordata``, and what each slice of the policy's observation holds.

Python reads these names; the compiled kernels receive the same offsets at import
(``kernels.py`` passes ``KERNEL_LAYOUT`` to ``_native.configure``). ``tests/sim/test_layout.py``
checks every sensor column against the model's sensors by name, and every observation slice of
both kernel builds against its definition.
"""

from __future__ import annotations

import mujoco

from gaitpredict import coordinates as C

#: Actuated joints (the servos, in ``coordinates.ACTUATED`` order).
NJ = len(C.ACTUATED)
#: The free joint's width in qpos (x, y, z, quaternion) and in qvel; the actuated joints follow.
FREE_QPOS, FREE_QVEL = 7, 6


def qpos_index(coordinate: str) -> int:
    """Column of an actuated ``coordinate`` in qpos (the pelvis's free joint comes first)."""
    return FREE_QPOS + C.ACTUATED.index(coordinate)


# -- sensors (the order ``skeleton.build_mjcf`` writes them in) ------------------------------------

#: found, fx, fy, fz per foot: the net force of the foot on the floor (world frame).
SENS_GRF = {"r": 0, "l": 4}
SENS_VERTICAL = [SENS_GRF["r"] + 2, SENS_GRF["l"] + 2]  # vertical (world y) force columns
#: The fall sensors (a segment other than a foot touching the floor), then the leg collision.
FALL_SENSORS = ("fall_pelvis", "fall_femur_r", "fall_tibia_r", "fall_femur_l", "fall_tibia_l", "fall_upper")
SENS_FALL_START = 8
SENS_FALL = slice(SENS_FALL_START, SENS_FALL_START + len(FALL_SENSORS))
SENS_LEGS = SENS_FALL.stop
#: The 3-D ground force per foot (right, left; columns fx, fy, fz of the contact sensors above).
SENS_FORCE = [[SENS_GRF[f] + 1 + k for k in range(3)] for f in "rl"]


def check_sensors(model: mujoco.MjModel) -> None:
    """A ValueError unless ``model``'s sensors, found by name, sit where these columns say."""
    found = {f"grf_{f}": model.sensor(f"grf_{f}").adr[0] for f in "rl"}
    found |= {name: model.sensor(name).adr[0] for name in (*FALL_SENSORS, "legs")}
    expected = {f"grf_{f}": SENS_GRF[f] for f in "rl"}
    expected |= {name: SENS_FALL_START + k for k, name in enumerate(FALL_SENSORS)} | {"legs": SENS_LEGS}
    if found != expected:
        raise ValueError(f"the model's sensors are not in the simulator's layout: {found} != {expected}")


# -- the policy's observation -----------------------------------------------------------------------

#: (name, width) of each part, in order. Velocities are scaled to unit-like ranges (joint speeds by
#: 0.1, the pelvis's angular velocity by 0.2); directions are in the heading frame (the pelvis's
#: forward axis projected on the floor).
OBSERVATION_PARTS = (
    ("joint_angles", NJ),             # rad
    ("joint_speeds", NJ),             # 0.1 rad/s
    ("target_error", NJ),             # the servo targets minus the joint angles, rad
    ("pelvis_height", 1),             # m
    ("pelvis_up", 3),                 # the pelvis up-axis, heading frame
    ("pelvis_velocity", 3),           # m/s, heading frame
    ("pelvis_angular_velocity", 3),   # 0.2 rad/s, world frame
    ("phase", 2),                     # sin, cos of 2 pi phase
    ("pelvis_up_error", 3),           # the reference pelvis up-axis minus the pelvis's
    ("pelvis_height_error", 1),       # the reference pelvis height minus the pelvis's, m
)
OBSERVATION: dict[str, slice] = {}
_start = 0
for _name, _width in OBSERVATION_PARTS:
    OBSERVATION[_name] = slice(_start, _start + _width)
    _start += _width
OBS_SIZE = _start

#: The offsets the compiled kernels use, in ``_native.c``'s order: the start of every observation
#: part, the observation's size, the joints' starts in qpos and qvel, the vertical-force columns
#: (right, left), the first fall sensor and the leg-collision sensor.
KERNEL_LAYOUT = (*(OBSERVATION[n].start for n, _ in OBSERVATION_PARTS), OBS_SIZE, FREE_QPOS, FREE_QVEL,
                 *SENS_VERTICAL, SENS_FALL_START, SENS_LEGS)
