"""A subject's segment figures read from an OpenSim model file (``.osim`` XML; no ``opensim`` package).

``read_figures(path)`` returns the figures in the schema of ``subject1.json`` (what
``skeleton.build_mjcf`` consumes): per body its mass (kg), centre of mass (m, body frame), principal
inertia (kg m^2), parent, joint location in the parent (m), coordinate ranges (rad or m) and rotation
axes (unit vectors in the parent and child frames, which coincide at zero angles), plus the foot
contact block and a map from the model's coordinate names to the skeleton's.

Joints are recognised by the bodies they connect (pelvis-femur = hip, femur-tibia = knee, ...), not
by coordinate names; each rotational coordinate is matched to the joint's canonical axis (gait2392's)
it is closest to, named after it, and its sign is the sign of its axis against the canonical one:
a model whose ``knee_flex_r`` turns about -z (positive in flexion) gives ``knee_angle_r`` with sign
-1. Supported: OpenSim 3 (joints inside bodies) and OpenSim 4 (JointSet with offset frames) files
of the gait2392 and Rajagopal families: ``CustomJoint`` with a ``SpatialTransform``, ``PinJoint``,
``UniversalJoint``, ``WeldJoint``. Approximations, each written in the figures' ``notes``:

- a translation that is a function of a coordinate (gait2392's knee: the tibia slides along the
  femur with the knee angle) is frozen at the coordinate's default value: a pin joint; the note
  gives how far the knee centre moves over the walking range in the model;
- a coupled knee (Rajagopal's walker knee) is a pin about its flexion axis, its centre fitted to
  the model's motion, its error measured and kept in ``knee_pins`` (``knee_pin``);
- a patella (on the femur, coupled to the knee) is dropped, its mass given to the femur (``patella``);
- a model without arms (OpenSim's gait tutorial subject: the torso carries head, arms and trunk)
  gets subject1's arms scaled to its leg length and body mass, their mass taken from the torso so the
  total stays the model's;
- a joint coordinate the model lacks (a welded lumbar joint) turns about the canonical axis;
- contact spheres are subject1's scaled by foot length: their heights are calibrated on subject1's
  C0 cycles (``calibrate``), not on this subject's.

(About 360 lines: ``read_figures`` is one pass over the model's bodies and joints, and the passes
that complete what a model lacks sit beside it; the XML reading, the joint tables, the knee pin and
the patella live in their own modules.)
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from pathlib import Path

import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.errors import DataFormatError
from gaitpredict.model import knee_pin, patella
from gaitpredict.model import osim_xml as X
from gaitpredict.model.joints import (
    ARM_BODIES,
    DEFAULT_RANGE_RAD,
    JOINTS,
    LEG_BODIES,
    MAX_AXIS_ANGLE_DEG,
    PELVIS_TRANSLATIONS,
    SUPPORTED_JOINTS,
    base_of,
    canonical,
    side_of,
)


def read_figures(path: str | Path, *, template: dict | None = None) -> dict:
    """The segment figures of an OpenSim model (schema of ``subject1.json``; module docstring).

    ``template``: the figures whose arms and contact spheres a model without them borrows
    (default: the built-in subject1's).
    """
    path = Path(path)
    rd, model, raw_bodies, raw_joints = X.parse(path)
    if template is None:
        from gaitpredict.model import skeleton

        template = skeleton.subject_figures()
    notes: list[str] = []
    coordinate_map: dict[str, list] = {}
    bodies: dict[str, dict] = {}
    seen_children: set[str] = set()
    knees: list[knee_pin.CoupledKnee] = []
    patellae: list[patella.Patella] = []
    defaults: dict[str, float] = {}
    for joint, owner in raw_joints:
        jname = joint.get("name", "")
        jtype = joint.tag
        what = f"joint {jname} ({jtype})"
        if jtype not in SUPPORTED_JOINTS:
            rd.fail(f"{what}: joint type {jtype} is not supported; expected one of {', '.join(SUPPORTED_JOINTS)}")
        parent, pt, po, child, ct, co = X.joint_frames(rd, joint, owner, what)
        key = (base_of(parent), base_of(child))
        coords = X.coordinates(rd, joint, what)
        defaults |= {k: v["default"] for k, v in coords.items()}
        rot, trans = X.transform_axes(rd, joint, jtype, coords, what)
        if key == ("femur", "patella") and child in raw_bodies:
            patellae.append(patella.read(rd, what, jname, parent, child, coords, rot, trans, (pt, po, ct, co)))
            continue
        if key not in JOINTS or (side_of(parent) and side_of(parent) != side_of(child)):
            rd.fail(f"{what} connects {parent} to {child}: not a joint of the gait2392 skeleton "
                    f"(expected e.g. pelvis-femur_r, femur_r-tibia_r, tibia_r-talus_r)")
        if child not in raw_bodies:
            rd.fail(f"{what}: child body {child!r} is not in the BodySet")
        if child in seen_children:
            rd.fail(f"{what}: body {child} has a second parent joint (closed chains are not supported)")
        seen_children.add(child)
        knee = knee_pin.read(rd, what, jname, child, coords, rot, trans, (pt, po, ct, co)) if key[1] == "tibia" else None
        if knee is not None:  # fitted below, once the ankle's location is known
            knees.append(knee)
            rot, trans = [r for r in rot if r[2] == "linear"], []
        if knee is None and any(abs(v) > 1e-12 for v in ct):
            rd.fail(f"{what}: the joint frame is offset from {child}'s origin by {ct}; expected 0 0 0 "
                    "(gait2392 models place the joint at the child's origin)")
        if not np.allclose(X.rotation(po), X.rotation(co), atol=1e-9):
            rd.fail(f"{what}: parent and child joint frames are oriented differently ({po} vs {co}); "
                    "expected equal orientations (the skeleton's bodies keep their parent's orientation)")
        R = X.rotation(po)
        body = _figure_body(rd, raw_bodies[child], parent, f"body {child}")
        location = np.array(pt, dtype=float)
        side = side_of(child)
        # translations: constants fold into the joint location; a coordinate's spline is frozen (pin)
        for name, axis, kind, f, _ in trans:
            if kind == "constant":
                location = location + R @ axis * f(0.0)
            elif key == ("ground", "pelvis") and kind == "linear":
                continue  # the pelvis's free joint
            elif kind == "spline":
                q0 = coords[name]["default"]
                location = location + R @ axis * f(q0)
            else:
                rd.fail(f"{what}: a translation linear in {name} is not supported outside the pelvis")
        frozen = [(name, axis, f) for name, axis, kind, f, _ in trans if kind == "spline"]
        if len({f[0] for f in frozen}) > 1:
            rd.fail(f"{what}: translations driven by several coordinates are not supported")
        body["location_in_parent"] = [float(v) for v in location]
        # rotations: matched to the canonical axes, named after them, signed by them
        axes = [(name, R @ axis * slope) for name, axis, kind, f, slope in rot if kind == "linear"]
        bad = [name for name, axis, kind, f, slope in rot if kind == "spline"]
        if bad:
            rd.fail(f"{what}: a rotation that is a spline of {bad[0]} (a coupled rotation) is not supported")
        for name, _, kind, f, slope in rot:
            if kind == "linear" and abs(abs(slope) - 1.0) > 1e-9:
                rd.fail(f"{what}: coordinate {name} turns at {slope:g} times its value; expected 1 or -1")
            if kind == "constant" and f(0.0) != 0.0:
                rd.fail(f"{what}: a constant rotation of {f(0.0):g} rad is not supported; expected 0 "
                        "(orient the joint with its frames instead)")
        body["coordinates"], body["rotation_axes"] = _match_axes(rd, what, key, side, axes, coords, coordinate_map,
                                                                 notes)
        if frozen:
            notes.append(knee_pin.frozen_note(jname, frozen, coords, coordinate_map[frozen[0][0]][1]
                                              if frozen[0][0] in coordinate_map else 1.0))
        if key == ("ground", "pelvis"):
            for name, slope, cname in _match_translations(rd, what, trans):
                lo, hi = coords[name]["range"]
                sign = 1.0 if slope > 0 else -1.0
                body["coordinates"][cname] = sorted([sign * lo, sign * hi])
                coordinate_map[name] = [cname, sign]
        bodies[child] = body
    if "ground" in raw_bodies and raw_bodies["ground"]["mass"] == 0.0:
        raw_bodies.pop("ground")
    missing = [b for b in LEG_BODIES if b not in bodies]
    if missing:
        rd.fail(f"expected the gait2392 bodies {', '.join(LEG_BODIES)} each with a joint to its parent; "
                f"missing: {', '.join(missing)}")
    pins = {}
    for knee in knees:
        pins[knee.joint], note = knee_pin.apply(knee, bodies, knee.child.replace("tibia", "talus"),
                                                coordinate_map[knee.coordinate][1])
        notes.append(note)
    notes += patella.drop(rd, patellae, X.constraints(rd, model), defaults, raw_bodies, bodies)
    arms = [b for b in ARM_BODIES if b in bodies]
    if arms and len(arms) != len(ARM_BODIES):
        rd.fail(f"expected all arm bodies ({', '.join(ARM_BODIES)}) or none; found only {', '.join(arms)}")
    extra = sorted(set(raw_bodies) - set(bodies) - {"ground"} - {p.body for p in patellae})
    if extra:
        rd.fail(f"bodies without a joint to the skeleton: {', '.join(extra)}")
    total = float(sum(b["mass"] for b in raw_bodies.values()))
    if not arms:
        _borrow_arms(rd, bodies, template, total, notes)
    _add_missing_coordinates(bodies, notes)
    contacts = _contacts(bodies, template, notes)
    name = model.get("name", path.stem)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return {
        "source": f"Segment figures of the OpenSim model {name} ({path.name}, sha256 {digest[:16]}...), read by "
                  "gaitpredict model build: per body mass (kg), centre of mass (m, body frame), principal "
                  "inertia (kg m^2), parent, joint location in parent (m), coordinate ranges (rad or m) and "
                  "rotation axes.",
        "model_name": name,
        "total_mass_kg": total,
        "bodies": {b: bodies[b] for b in (LEG_BODIES[:11] + ("torso",) + ARM_BODIES) if b in bodies},
        "contacts": contacts,
        "coordinate_map": coordinate_map,
        "knee_pins": pins,
        "notes": notes,
    }


def _figure_body(rd: X.Reader, raw: dict, parent: str, what: str) -> dict:
    xx, yy, zz, xy, xz, yz = raw["inertia"]
    if max(abs(xy), abs(xz), abs(yz)) > 1e-9 * max(abs(xx), abs(yy), abs(zz), 1e-12):
        # the skeleton's inertias are diagonal in the body's axes (gait2392's products are all zero)
        rd.fail(f"{what}: products of inertia ({xy:g}, {xz:g}, {yz:g}) are not supported; expected 0")
    return {"mass": raw["mass"], "mass_center": [float(v) for v in raw["mass_center"]],
            "inertia_xx_yy_zz": [xx, yy, zz], "parent": parent}


def _match_axes(rd, what, key, side, axes, coords, coordinate_map, notes):
    """Model rotational coordinates -> canonical ones by nearest axis; returns (ranges, rotation_axes)."""
    canon = canonical(key, side)
    if len(axes) > len(canon):
        rd.fail(f"{what}: {len(axes)} rotational coordinates, expected at most {len(canon)} for a {JOINTS[key][0]}")
    best, best_score = None, -1.0
    for perm in itertools.permutations(range(len(canon)), len(axes)):
        score = sum(abs(float(np.dot(a, canon[k][1]))) for (_, a), k in zip(axes, perm))
        if score > best_score:
            best, best_score = perm, score
    ranges, rotation_axes = {}, []
    for (name, axis), k in zip(axes, best or ()):
        cname, caxis = canon[k]
        dot = float(np.dot(axis, caxis))
        angle = math.degrees(math.acos(min(1.0, abs(dot))))
        if angle > MAX_AXIS_ANGLE_DEG:
            rd.fail(f"{what}: coordinate {name} turns about {np.round(axis, 3).tolist()}, {angle:.0f} deg from "
                    f"the {JOINTS[key][0]}'s nearest axis {np.round(caxis, 3).tolist()} ({cname}); "
                    f"expected within {MAX_AXIS_ANGLE_DEG:.0f} deg")
        sign = 1.0 if dot > 0 else -1.0
        lo, hi = coords[name]["range"]
        ranges[cname] = sorted([sign * lo, sign * hi]) if sign < 0 else [lo, hi]
        rotation_axes.append({"coordinate": cname, "axis": [float(sign * v) + 0.0 for v in axis]})
        coordinate_map[name] = [cname, sign]
        if name != cname or sign < 0:
            notes.append(f"coordinate {name} is {cname}" + (" with its sign flipped" if sign < 0 else ""))
    return ranges, rotation_axes


def _match_translations(rd, what, trans) -> list[tuple[str, float, str]]:
    """The pelvis's translations: (model coordinate, signed slope along the canonical axis, canonical name)."""
    out = []
    for name, axis, kind, _, slope in trans:
        if kind != "linear":
            continue
        k = int(np.argmax(np.abs(axis)))
        if abs(float(axis[k])) < math.cos(math.radians(1.0)):
            rd.fail(f"{what}: translation of {name} along {axis.tolist()}; expected along x, y or z")
        out.append((name, slope * float(np.sign(axis[k])), PELVIS_TRANSLATIONS[k][0]))
    if sorted(c for _, _, c in out) != sorted(n for n, _ in PELVIS_TRANSLATIONS):
        rd.fail(f"{what}: expected three pelvis translations along x, y and z")
    return out


def _leg_length(bodies: dict) -> float:
    return float(sum(np.linalg.norm(bodies[b]["location_in_parent"]) for b in ("tibia_r", "talus_r")))


def _borrow_arms(rd: X.Reader, bodies: dict, template: dict, total: float, notes: list[str]) -> None:
    """Arms for a model without them: the template's, scaled to leg length and body mass; their
    mass and first moment taken from the torso, so the total mass and the upper body's centre of
    mass stay the model's."""
    tb = template["bodies"]
    s_len = _leg_length(bodies) / _leg_length(tb)
    s_mass = total / float(template["total_mass_kg"])
    torso = bodies["torso"]
    m_arm, moment = 0.0, np.zeros(3)
    for side in "rl":
        origin = np.zeros(3)
        for b in ("humerus", "ulna", "radius", "hand"):
            t = tb[f"{b}_{side}"]
            body = json.loads(json.dumps(t))
            body["mass"] = t["mass"] * s_mass
            body["mass_center"] = [v * s_len for v in t["mass_center"]]
            body["inertia_xx_yy_zz"] = [v * s_mass * s_len ** 2 for v in t["inertia_xx_yy_zz"]]
            body["location_in_parent"] = [v * s_len for v in t["location_in_parent"]]
            bodies[f"{b}_{side}"] = body
            origin = origin + np.array(body["location_in_parent"])
            m_arm += body["mass"]
            moment += body["mass"] * (origin + np.array(body["mass_center"]))
    m_t = torso["mass"]
    if m_arm >= 0.5 * m_t:
        rd.fail(f"body torso: {m_t:.1f} kg, too light to give borrowed arms of {m_arm:.1f} kg their mass")
    com = (m_t * np.array(torso["mass_center"]) - moment) / (m_t - m_arm)
    torso["inertia_xx_yy_zz"] = [v * (m_t - m_arm) / m_t for v in torso["inertia_xx_yy_zz"]]
    torso["mass"] = m_t - m_arm
    torso["mass_center"] = [float(v) for v in com]
    notes.append(f"the model has no arms: subject1's arms scaled by {s_len:.3f} in length and {s_mass:.3f} in mass "
                 f"({m_arm:.2f} kg in all), taken from the torso (now {torso['mass']:.2f} kg, its centre of mass "
                 "moved so the upper body's stays the model's; inertia scaled by mass)")


def _add_missing_coordinates(bodies: dict, notes: list[str]) -> None:
    """Every actuated coordinate of the skeleton a hinge: one the model lacks turns about the
    canonical axis (a welded lumbar joint, say)."""
    for body_name, body in bodies.items():
        key = (base_of(body["parent"]), base_of(body_name))
        have = {a["coordinate"] for a in body["rotation_axes"]}
        for cname, caxis in canonical(key, side_of(body_name)):
            if cname in C.ACTUATED and cname not in have:
                body["rotation_axes"].append({"coordinate": cname, "axis": [float(v) for v in caxis]})
                body["coordinates"][cname] = list(DEFAULT_RANGE_RAD)
                notes.append(f"coordinate {cname} not in the model: it turns about the canonical axis, "
                             "range +-90 deg")


def _contacts(bodies: dict, template: dict, notes: list[str]) -> dict:
    """The template's contact spheres scaled by the foot's length (calcn origin to toes joint)."""
    ratio = float(np.linalg.norm(bodies["toes_r"]["location_in_parent"])
                  / np.linalg.norm(template["bodies"]["toes_r"]["location_in_parent"]))
    contacts = dict(template["contacts"])
    if abs(ratio - 1.0) < 1e-9:
        return contacts
    for k, v in contacts.items():
        if isinstance(v, float):
            contacts[k] = round(v * ratio, 6)
    contacts["note"] = ("contact sphere centres in the calcn / toes frames (m): subject1's calibrated ones scaled "
                        f"by the foot length ratio {ratio:.4f}")
    notes.append(f"contact spheres: subject1's scaled by the foot length ratio {ratio:.3f}; heights not "
                 "calibrated on this subject's cycles")
    return contacts


def coordinate_map(figures: dict) -> dict[str, tuple[str, float]]:
    """The model's coordinate names -> (skeleton coordinate, sign), for reading files written for it."""
    return {k: (v[0], float(v[1])) for k, v in figures.get("coordinate_map", {}).items()}


# -- the MuJoCo model ----------------------------------------------------------------------------


def mjcf(figures: dict, cfg=None) -> str:
    """MJCF text of the skeleton with these figures (``skeleton.build_mjcf``'s layout)."""
    from gaitpredict.model import skeleton

    return skeleton.build_mjcf(cfg or skeleton.ModelConfig(), figures=figures)


def one_line(exc: Exception) -> str:
    """MuJoCo's compile error (several lines: the message, then the element) on one line."""
    return "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())


def build(path: str | Path, out_dir: str | Path) -> dict:
    """Read an OpenSim model and write ``figures.json`` and ``model.xml`` (MJCF) into ``out_dir``.

    Returns a summary: paths, total mass (kg) of the .osim and of the compiled MuJoCo model,
    degrees of freedom, the coupled knees' pins and their errors (``knee_pin``) and the notes.
    """
    import mujoco

    figures = read_figures(path)
    text = mjcf(figures)
    try:
        model = mujoco.MjModel.from_xml_string(text)
    except ValueError as exc:
        raise DataFormatError(path, f"the skeleton written from this model does not compile ({one_line(exc)})") from None
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise DataFormatError(out, "exists and is not a directory; expected an output folder (--out DIR)")
    out.mkdir(parents=True, exist_ok=True)
    fig_path, xml_path = out / "figures.json", out / "model.xml"
    fig_path.write_text(json.dumps(figures, indent=1) + "\n")
    xml_path.write_text(text + "\n")
    return {"figures": str(fig_path), "mjcf": str(xml_path), "model": figures["model_name"],
            "total_mass_kg": figures["total_mass_kg"], "mujoco_mass_kg": float(model.body_mass.sum()),
            "nq": int(model.nq), "nv": int(model.nv), "nu": int(model.nu), "knee_pins": figures["knee_pins"],
            "notes": figures["notes"]}
