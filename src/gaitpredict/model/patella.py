"""The Rajagopal family's patellae dropped: body, joint, coordinate and coupler constraint.

The patella rides on the femur on a CustomJoint whose transform is a function of its own
coordinate (``knee_angle_r_beta``), and a CoordinateCouplerConstraint makes that coordinate follow
the knee angle. The skeleton has no patella (the quadriceps' lever it models is a muscle's
concern; the skeleton is torque-driven). Its mass goes to the femur, its parent in the model,
placed where it sits at the knee's default angle (0 deg, standing): the femur's mass, centre of
mass and inertia (parallel axes, about the new centre) take it in, so the total mass and the
thigh's first moment at that angle stay the model's. The products of inertia this adds are dropped
(the skeleton's inertias are diagonal in the body's axes) and the largest is written in the note.
Any other enforced constraint is a one-line error naming it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gaitpredict.model import osim_xml as X


@dataclass(frozen=True)
class Patella:
    """A patella's joint as read: its body, the femur it rides on, its coordinate and transform."""

    joint: str
    body: str
    parent: str
    coordinate: str
    rot: tuple
    trans: tuple
    frames: tuple


def read(rd: X.Reader, what: str, jname: str, parent: str, child: str, coords: dict, rot, trans, frames) -> Patella:
    """A femur-patella joint: one coordinate, every transform axis constant or a function of it."""
    if len(coords) != 1:
        rd.fail(f"{what}: a patella joint needs one coordinate, found {len(coords)}")
    name = next(iter(coords))
    for other, _, kind, _, _ in list(rot) + list(trans):
        if kind != "constant" and other != name:
            rd.fail(f"{what}: a function of {other} in a patella joint of {name}")
    return Patella(joint=jname, body=child, parent=parent, coordinate=name, rot=tuple(rot), trans=tuple(trans),
                   frames=frames)


def _inertia_tensor(xx, yy, zz, xy=0.0, xz=0.0, yz=0.0) -> np.ndarray:
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]], dtype=float)


def _about(com_offset: np.ndarray, mass: float) -> np.ndarray:
    """Parallel-axis term of a point mass at ``com_offset`` (m) from the reference point."""
    r = np.asarray(com_offset, dtype=float)
    return mass * (float(r @ r) * np.eye(3) - np.outer(r, r))


def drop(rd: X.Reader, patellae: list[Patella], constraints: list[dict], defaults: dict[str, float],
         raw_bodies: dict, bodies: dict) -> list[str]:
    """Move each patella's mass into its femur (module docstring) and drop its coupler constraint;
    ``defaults``: every coordinate's default value (rad or m). Returns the notes."""
    couplers = {}
    mine = {p.coordinate for p in patellae}
    for c in constraints:
        if c["tag"] != "CoordinateCouplerConstraint" or c["dependent"] not in mine:
            rd.fail(f"{c['what']}: not supported; the only constraints read are the CoordinateCouplerConstraints "
                    "that make a patella follow its knee")
        couplers[c["dependent"]] = c
    notes = []
    for p in patellae:
        what = f"joint {p.joint}"
        con = couplers.get(p.coordinate)
        if con is None:
            rd.fail(f"{what}: coordinate {p.coordinate} is not coupled to a knee; expected a "
                    "CoordinateCouplerConstraint with it as the dependent coordinate")
        if len(con["independent"]) != 1 or con["independent"][0] not in defaults:
            rd.fail(f"{con['what']}: expected one independent coordinate of the model, found "
                    f"{' '.join(con['independent']) or 'none'}")
        knee = con["independent"][0]
        if p.parent not in bodies:
            rd.fail(f"{what}: the patella rides on {p.parent}, which is not a femur of the skeleton")
        q0 = defaults[knee]
        R, origin = X.joint_pose(p.rot, p.trans, {p.coordinate: con["scale"] * con["function"](q0)}, p.frames)
        raw = raw_bodies[p.body]
        femur = bodies[p.parent]
        m_f, m_p = femur["mass"], raw["mass"]
        c_f = np.array(femur["mass_center"], dtype=float)
        c_p = origin + R @ np.array(raw["mass_center"], dtype=float)
        m = m_f + m_p
        com = (m_f * c_f + m_p * c_p) / m
        inertia = (np.diag(femur["inertia_xx_yy_zz"]) + _about(c_f - com, m_f)
                   + R @ _inertia_tensor(*raw["inertia"]) @ R.T + _about(c_p - com, m_p))
        products = float(np.max(np.abs(inertia - np.diag(np.diag(inertia)))))
        femur["mass"] = m
        femur["mass_center"] = [float(v) for v in com]
        femur["inertia_xx_yy_zz"] = [float(v) for v in np.diag(inertia)]
        notes.append(f"body {p.body} dropped with its joint {p.joint}, coordinate {p.coordinate} and constraint "
                     f"{con['name']}: its {m_p:.4f} kg added to {p.parent} where it sits at {knee} = "
                     f"{np.degrees(q0):.0f} deg ({p.parent} now {m:.4f} kg, its centre of mass moved "
                     f"{1000 * np.linalg.norm(com - c_f):.2f} mm; products of inertia up to {products:.2g} kg m^2 dropped)")
    return notes
