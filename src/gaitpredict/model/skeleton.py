"""MJCF skeleton of the C0 subject (29 DOF, primitive geoms, torque servo at every non-root DOF).

The world is OpenSim's ground frame: y up, x forward, z to the right. Figures (masses, centres of
mass, inertias, joint locations, axes, ranges) come from ``subject1.json``, extracted from the
subject's scaled OpenSim model (Falisse et al. 2019). Simplifications, each deliberate:

- the knee is a pin joint about z (the subject's model has no coupled knee translation);
- mtp, radioulnar and wrist joints are welded (toes, radius and hand ride on their parents);
- segments are capsules, spheres and boxes; feet touch the ground only through contact spheres
  under the heel and the ball of the foot, two each (the toes are welded, so a toe-tip sphere would
  sink at toe-off); heights calibrated on the C0 reference (``calibrate.calibrate_contacts``);
- the pelvis hangs on a free joint; its orientation is OpenSim's body-fixed Z-X-Y sequence
  (tilt, list, rotation).

(About 360 lines: the MJCF is written in one piece here, every body, contact, servo and sensor in
the order the simulator's layout expects.)
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from gaitpredict import coordinates as C
from gaitpredict.config import POSITIVE, Rule, between, checked

FIGURES = Path(__file__).with_name("subject1.json")

#: Torque limits (N m) per joint group: about twice the peak net joint moments of healthy walking
#: (hip ~1.0-1.5, knee ~0.5-1.0, ankle ~1.5-1.7 N m/kg; Winter, Biomechanics and Motor Control of
#: Human Movement, 4th ed., 2009) and below the maximal isometric strengths of adults used in the
#: gait2392 actuators' optimal forces (Anderson & Pandy 1999, 2001).
TORQUE_LIMIT_NM = {
    "hip": 250.0, "knee": 250.0, "ankle": 200.0, "subtalar": 100.0,
    "lumbar": 300.0, "arm": 100.0, "elbow": 60.0,
}

#: Contact-bit layout: floor / right leg / left leg / upper body / feet. Thighs and shanks collide
#: with each other across legs and with the floor; the upper body and the feet' contact spheres
#: collide only with the floor (feet pass through each other: the primitive feet are wider than
#: the subject's in narrow gait, and foot-foot brushing is not what the leg-collision term measures).
_FLOOR, _RIGHT, _LEFT, _UPPER, _FEET = 1, 2, 4, 8, 16
_SIDE_BITS = {"r": _RIGHT, "l": _LEFT}


def joint_group(coordinate: str) -> str:
    """Joint group of an actuated coordinate (keys of ``TORQUE_LIMIT_NM`` and the gain config)."""
    base = coordinate.removesuffix("_r").removesuffix("_l")
    return {"hip_flexion": "hip", "hip_adduction": "hip", "hip_rotation": "hip", "knee_angle": "knee",
            "ankle_angle": "ankle", "subtalar_angle": "subtalar", "arm_flex": "arm", "arm_add": "arm",
            "arm_rot": "arm", "elbow_flex": "elbow"}.get(base, "lumbar" if base.startswith("lumbar") else base)


def _subject_name(name: str) -> bool:
    from gaitpredict.data.subjects import valid_name

    return valid_name(name)


_SUBJECT = Rule("built-in or a subject name (letters, digits, '_' and '-')", _subject_name)


@checked(subject=_SUBJECT, timestep_s=between(0.0, 0.05, low_open=True), kp_hip=POSITIVE, kp_knee=POSITIVE, kp_ankle=POSITIVE,
         kp_subtalar=POSITIVE, kp_lumbar=POSITIVE, kp_arm=POSITIVE, kp_elbow=POSITIVE, damping_factor=POSITIVE,
         friction=POSITIVE, foot_sphere_radius_m=between(0.0, 0.1, low_open=True), foot_solref_s=between(0.0, 1.0, low_open=True),
         foot_dampratio=POSITIVE, foot_solimp_width_m=POSITIVE, foot_solimp_dmin=between(0.0, 1.0, low_open=True, high_open=True),
         foot_solimp_dmax=between(0.0, 1.0, low_open=True, high_open=True))
@dataclass(frozen=True)
class ModelConfig:
    """Physics settings of the skeleton."""

    timestep_s: float = 0.002
    #: SPD stiffness (N m / rad) per joint group; damping kd = 2 sqrt(kp * inertia-scale) set below.
    kp_hip: float = 600.0
    kp_knee: float = 500.0
    kp_ankle: float = 400.0
    kp_subtalar: float = 200.0
    kp_lumbar: float = 600.0
    kp_arm: float = 100.0
    kp_elbow: float = 50.0
    #: Damping ratio-like factor: kd = damping_factor * sqrt(kp) (N m s / rad).
    damping_factor: float = 1.4
    friction: float = 1.0
    foot_sphere_radius_m: float = 0.025
    #: Foot-floor contact softness (MuJoCo solref: time constant s, damping ratio; solimp: impedance
    #: dmin at first touch rising to dmax at ``foot_solimp_width_m`` of penetration), on the foot
    #: spheres and the floor alike. With MuJoCo's default impedance (0.9-0.95 over 1 mm) a forefoot
    #: sphere carrying the foot alone in pre-swing lost all contact for one physics step and landed
    #: again (2-4 contact onsets per stride); a lower impedance at first touch keeps that sphere on
    #: the ground (docs/simulator.md).
    foot_solref_s: float = 0.025
    foot_dampratio: float = 1.0
    foot_solimp_width_m: float = 0.004
    foot_solimp_dmin: float = 0.75
    foot_solimp_dmax: float = 0.9
    #: Whose body: "built-in" (subject1 of Falisse et al. 2019) or a subject added with
    #: ``gaitpredict subject add`` (``data.subjects``); it also picks the cycle library.
    subject: str = "built-in"

    def kp(self, group: str) -> float:
        return getattr(self, f"kp_{group}")

    def kd(self, group: str) -> float:
        return self.damping_factor * float(np.sqrt(self.kp(group)))


@dataclass(frozen=True)
class BodyChanges:
    """What a condition (``sim.condition``) changes in the compiled model: soles (m, right and left) and added masses
    (segment, kg, position in the segment frame or None: its centre of mass)."""

    soles_m: tuple[float, float] = (0.0, 0.0)
    masses: tuple[tuple[str, float, tuple[float, float, float] | None], ...] = ()



def subject_figures(subject: str = "built-in") -> dict:
    """A subject's segment figures: the built-in one's (``subject1.json``) or an added subject's
    (``data.subjects``)."""
    if subject == "built-in":
        return json.loads(FIGURES.read_text())
    from gaitpredict.data import subjects

    return subjects.figures(subject)


def _v(x) -> str:
    return " ".join(f"{float(a):.6g}" for a in x)


def _inertial(b: dict) -> str:
    return (f'<inertial pos="{_v(b["mass_center"])}" mass="{b["mass"]:.6g}" '
            f'diaginertia="{_v(b["inertia_xx_yy_zz"])}"/>')


def _capsule(name, a, b, r, bits, aff) -> str:
    return (f'<geom name="{name}" type="capsule" fromto="{_v(a)} {_v(b)}" size="{r}" '
            f'contype="{bits}" conaffinity="{aff}" material="body"/>')


#: Density (kg/m^3) of an added mass, drawn and given inertia as a solid sphere (a lead-and-sand
#: weight: about 6 cm radius for 2 kg).
ADDED_MASS_DENSITY = 2000.0


def build_mjcf(cfg: ModelConfig = ModelConfig(), *, contacts: dict | None = None, figures: dict | None = None,
               changes: BodyChanges = BodyChanges()) -> str:
    """MJCF text of the skeleton of ``figures`` (default: those of ``cfg.subject``), with a
    condition's soles and added masses (``changes``)."""
    fig = figures if figures is not None else subject_figures(cfg.subject)
    B = fig["bodies"]
    contacts = contacts or fig["contacts"]
    r_foot = cfg.foot_sphere_radius_m
    solimp = f"{cfg.foot_solimp_dmin:.6g} {cfg.foot_solimp_dmax:.6g} {cfg.foot_solimp_width_m:.6g}"
    out: list[str] = []

    def joints(body: str) -> str:
        s = []
        rng = B[body]["coordinates"]
        for ax in B[body]["rotation_axes"]:
            name = ax["coordinate"]
            if name not in C.ACTUATED:
                continue
            lo, hi = rng[name]
            s.append(f'<joint name="{name}" type="hinge" axis="{_v(ax["axis"])}" range="{lo:.6g} {hi:.6g}"/>')
        return "".join(s)

    def loc(body):
        return _v(B[body]["location_in_parent"])

    def leg(side: str) -> str:
        bit = _SIDE_BITS[side]
        other = _LEFT if side == "r" else _RIGHT
        aff = _FLOOR | other
        z = 1.0 if side == "r" else -1.0
        knee = B[f"tibia_{side}"]["location_in_parent"]
        ankle = B[f"talus_{side}"]["location_in_parent"]
        toes = B[f"toes_{side}"]["location_in_parent"]
        c = contacts
        sole = changes.soles_m["rl".index(side)]  # a raised sole: the contact spheres sit lower
        # Two spheres under the heel and two under the ball of the foot (lateral, medial): a support
        # polygon about as wide as the foot, so the ankle and subtalar joints can balance sideways.
        # Two more under the forefoot, ahead of the ball, set just clear of the floor in the reference
        # except at push-off: the welded toes cannot roll, so without them the foot would leave the
        # ground about 10 % of the cycle before the measured toe-off.
        spheres = [(n, [c[f"{p}_x"], c[f"{p}_y"] - sole, sgn * z * c[f"{p}_z"]]) for n, p, sgn in (
            ("heel_lat", "heel", 1), ("heel_med", "heel", -1), ("ball_lat", "ball", 1), ("ball_med", "ball", -1))]
        if "fore_x" in c:
            spheres += [(f"fore_{k}", [c["fore_x"], c[f"fore_y_{k}"] - sole, sgn * z * c["fore_z"]])
                        for k, sgn in (("lat", 1), ("med", -1))]
        foot_geoms = "".join(
            f'<geom name="{name}_{side}" type="sphere" pos="{_v(pos)}" size="{r_foot}" contype="{_FEET}" '
            f'conaffinity="{_FLOOR}" solref="{cfg.foot_solref_s:.6g} {cfg.foot_dampratio:.6g}" '
            f'solimp="{solimp}" material="foot"/>'
            for name, pos in spheres
        ) + (f'<geom name="sole_{side}" type="box" pos="{_v([0.09, c["heel_y"], 0])}" size="0.1 0.012 0.04" '
             'contype="0" conaffinity="0" material="body"/>')
        if sole > 0:
            foot_geoms += (f'<geom name="raised_sole_{side}" type="box" pos="{_v([0.09, c["heel_y"] - r_foot - sole / 2, 0])}" '
                           f'size="0.11 {sole / 2:.6g} 0.045" contype="0" conaffinity="0" material="device"/>')
        return (
            f'<body name="femur_{side}" pos="{loc(f"femur_{side}")}">{_inertial(B[f"femur_{side}"])}{joints(f"femur_{side}")}'
            + _capsule(f"thigh_{side}", [0, -0.10, 0], [knee[0], knee[1] + 0.05, knee[2]], 0.045, bit, aff)
            + f'<body name="tibia_{side}" pos="{_v(knee)}">{_inertial(B[f"tibia_{side}"])}{joints(f"tibia_{side}")}'
            + _capsule(f"shank_{side}", [0, -0.03, 0], [ankle[0], ankle[1] + 0.12, ankle[2]], 0.035, bit, aff)
            + _capsule(f"ankle_{side}", [ankle[0], ankle[1] + 0.12, ankle[2]], ankle, 0.025, 0, 0)
            + f'<body name="talus_{side}" pos="{_v(ankle)}">{_inertial(B[f"talus_{side}"])}{joints(f"talus_{side}")}'
            + f'<body name="calcn_{side}" pos="{loc(f"calcn_{side}")}">{_inertial(B[f"calcn_{side}"])}{joints(f"calcn_{side}")}'
            + foot_geoms
            + f'<body name="toes_{side}" pos="{_v(toes)}">{_inertial(B[f"toes_{side}"])}'
            + f'<geom name="toe_{side}" type="sphere" pos="{_v([c["toe_x"], c["toe_y"], 0])}" size="{r_foot}" '
              'contype="0" conaffinity="0" material="foot"/>'
            + "</body></body></body></body></body>"
        )

    def arm(side: str) -> str:
        elbow = B[f"ulna_{side}"]["location_in_parent"]
        rad = np.array(B[f"radius_{side}"]["location_in_parent"])
        hand = rad + np.array(B[f"hand_{side}"]["location_in_parent"])
        # Radius and hand are welded to the ulna: their mass and inertia ride on the ulna body.
        return (
            f'<body name="humerus_{side}" pos="{loc(f"humerus_{side}")}">{_inertial(B[f"humerus_{side}"])}'
            f'{joints(f"humerus_{side}")}'
            + _capsule(f"upper_arm_{side}", [0, -0.03, 0], [elbow[0], elbow[1] + 0.03, elbow[2]], 0.035, _UPPER, _FLOOR)
            + f'<body name="ulna_{side}" pos="{_v(elbow)}">{_inertial(B[f"ulna_{side}"])}{joints(f"ulna_{side}")}'
            + _capsule(f"forearm_{side}", [0, -0.02, 0], list(hand), 0.03, _UPPER, _FLOOR)
            + f'<body name="radius_{side}" pos="{_v(rad)}">{_inertial(B[f"radius_{side}"])}</body>'
            + f'<body name="hand_{side}" pos="{_v(hand)}">{_inertial(B[f"hand_{side}"])}'
            + f'<geom name="hand_{side}" type="sphere" pos="0 -0.06 0" size="0.04" contype="{_UPPER}" '
              f'conaffinity="{_FLOOR}" material="body"/></body>'
            + "</body></body>"
        )

    torso = (
        f'<body name="torso" pos="{loc("torso")}">{_inertial(B["torso"])}{joints("torso")}'
        + _capsule("trunk", [0, 0.08, 0], [0, 0.40, 0], 0.11, _UPPER, _FLOOR)
        + f'<geom name="head" type="sphere" pos="0 0.62 0" size="0.1" contype="{_UPPER}" conaffinity="{_FLOOR}" '
          'material="body"/>'
        + arm("r") + arm("l") + "</body>"
    )
    actuators = []
    for name in C.ACTUATED:
        g = joint_group(name)
        kp, kd = cfg.kp(g), cfg.kd(g)
        # SPD (Tan et al. 2011) with MuJoCo's implicit damping: the position error uses the
        # predicted position q + dt qdot, i.e. an extra damping kp * dt, integrated implicitly.
        kv = kd + kp * cfg.timestep_s
        lim = TORQUE_LIMIT_NM[g]
        actuators.append(
            f'<general name="{name}" joint="{name}" gaintype="fixed" biastype="affine" gainprm="{kp:.6g}" '
            f'biasprm="0 {-kp:.6g} {-kv:.6g}" forcelimited="true" forcerange="{-lim} {lim}"/>'
        )
    sensors = []
    for side in "rl":
        sensors.append(f'<contact name="grf_{side}" subtree1="calcn_{side}" geom2="floor" data="found force" '
                       'reduce="netforce"/>')
    for body in ("pelvis", "femur_r", "tibia_r", "femur_l", "tibia_l"):
        sensors.append(f'<contact name="fall_{body}" body1="{body}" geom2="floor" data="found"/>')
    sensors.append('<contact name="fall_upper" subtree1="torso" geom2="floor" data="found"/>')
    sensors.append('<contact name="legs" subtree1="femur_r" subtree2="femur_l" data="found"/>')
    # Where each foot's net ground force acts (the centre of pressure on the flat floor) and the
    # remaining torque about it: the ground reaction for OpenSim's external loads.
    for side in "rl":
        sensors.append(f'<contact name="grf_point_{side}" subtree1="calcn_{side}" geom2="floor" data="torque pos" '
                       'reduce="netforce"/>')
    name = "".join(ch if ch.isalnum() or ch in "_-" else "_" for ch in fig.get("model_name", "subject1"))
    out.append(f"""<mujoco model="gaitpredict_{name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{cfg.timestep_s}" gravity="0 -9.81 0" integrator="implicitfast" cone="pyramidal"/>
  <size memory="8M"/>
  <visual><quality shadowsize="0"/><global offwidth="1280" offheight="720"/></visual>
  <default><geom friction="{cfg.friction} 0.005 0.0001" solref="0.01 1"/><joint damping="0.5" armature="0.01"/></default>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1=".6 .75 .9" rgb2=".95 .97 1" width="64" height="64"/>
    <texture name="grid" type="2d" builtin="checker" rgb1=".85 .87 .9" rgb2=".7 .72 .76" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
    <material name="body" rgba=".78 .62 .52 1"/>
    <material name="foot" rgba=".25 .3 .45 1"/>
    <material name="device" rgba=".9 .55 .1 1"/>
  </asset>
  <worldbody>
    <light pos="0 4 2" dir="0 -1 -0.4" directional="true"/>
    <geom name="floor" type="plane" size="0 0 1" zaxis="0 1 0" material="grid" contype="{_FLOOR}"
          solref="{cfg.foot_solref_s:.6g} {cfg.foot_dampratio:.6g}" solimp="{solimp}"
          conaffinity="{_RIGHT | _LEFT | _UPPER | _FEET}"/>
    <body name="pelvis" pos="0 0.95 0">
      <freejoint name="pelvis"/>
      {_inertial(B["pelvis"])}
      <camera name="follow" mode="trackcom" pos="0.2 0.1 3.2" xyaxes="1 0 0 0 1 0"/>
      <camera name="side" mode="trackcom" pos="1.2 0.2 2.8" xyaxes="0.92 0 -0.39 0 1 0"/>
      {_capsule("hips", [-0.07, 0, -0.085], [-0.07, 0, 0.085], 0.075, _UPPER, _FLOOR)}
      {leg("r")}
      {leg("l")}
      {torso}
    </body>
  </worldbody>
  <actuator>{"".join(actuators)}</actuator>
  <sensor>{"".join(sensors)}</sensor>
</mujoco>""")
    return _add_masses("\n".join(out), changes.masses, B)


def _add_masses(mjcf: str, masses, bodies: dict) -> str:
    """``mjcf`` with each (segment, kg, position or None) welded to its segment as a solid sphere."""
    if not masses:
        return mjcf
    import xml.etree.ElementTree as ET

    root = ET.fromstring(mjcf)
    for k, (segment, kg, pos) in enumerate(masses):
        parent = root.find(f".//body[@name='{segment}']")
        r = (3.0 * kg / (4.0 * np.pi * ADDED_MASS_DENSITY)) ** (1.0 / 3.0)
        i = 0.4 * kg * r * r
        at = pos if pos is not None else bodies[segment]["mass_center"]
        b = ET.SubElement(parent, "body", name=f"added_mass_{k}_{segment}", pos=_v(at))
        ET.SubElement(b, "inertial", pos="0 0 0", mass=f"{kg:.6g}", diaginertia=_v([i, i, i]))
        ET.SubElement(b, "geom", type="sphere", size=f"{r:.6g}", contype="0", conaffinity="0", material="device")
    return ET.tostring(root, encoding="unicode")


@lru_cache(maxsize=8)
def _compiled(cfg: ModelConfig, changes: BodyChanges) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(build_mjcf(cfg, changes=changes))


def load_model(cfg: ModelConfig = ModelConfig(), changes: BodyChanges = BodyChanges()) -> mujoco.MjModel:
    """The compiled model (compiled once per config and a condition's body changes), a copy of its
    own: editing it changes nothing for anyone else."""
    return copy.deepcopy(_compiled(cfg, changes))


def qpos_from_coordinates(q: np.ndarray) -> np.ndarray:
    """MuJoCo qpos (n x 30) from model coordinates (n x 29), rad / m."""
    q = np.atleast_2d(q)
    out = np.empty((q.shape[0], 30))
    out[:, 0:3] = q[:, 3:6]
    quat_xyzw = Rotation.from_euler("ZXY", q[:, 0:3]).as_quat()
    out[:, 3] = quat_xyzw[:, 3]
    out[:, 4:7] = quat_xyzw[:, 0:3]
    out[:, 7:] = q[:, 6:]
    return out


def coordinates_from_qpos(qpos: np.ndarray) -> np.ndarray:
    """Model coordinates (n x 29) from MuJoCo qpos (n x 30)."""
    qpos = np.atleast_2d(qpos)
    out = np.empty((qpos.shape[0], 29))
    out[:, 3:6] = qpos[:, 0:3]
    quat_xyzw = np.concatenate([qpos[:, 4:7], qpos[:, 3:4]], axis=1)
    out[:, 0:3] = Rotation.from_quat(quat_xyzw).as_euler("ZXY")
    out[:, 6:] = qpos[:, 7:]
    return out


def qvel_from_qpos(model: mujoco.MjModel, qpos_a: np.ndarray, qpos_b: np.ndarray, dt: float) -> np.ndarray:
    """Velocities (n x nv) taking qpos_a to qpos_b in dt seconds (MuJoCo's own differentiation)."""
    out = np.empty((qpos_a.shape[0], model.nv))
    for i in range(qpos_a.shape[0]):
        mujoco.mj_differentiatePos(model, out[i], dt, qpos_a[i], qpos_b[i])
    return out
