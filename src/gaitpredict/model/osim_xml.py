"""The OpenSim model file's XML (OpenSim 3 and 4 layouts): bodies, joints, their frames,
coordinates and transform axes, each failure a one-line error naming the file."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from gaitpredict.errors import DataFormatError
from gaitpredict.model.osim_functions import parse_function

_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)


class Reader:
    """Numbers and vectors out of the XML, each failure a one-line error naming the file."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, message: str):
        raise DataFormatError(self.path, message)

    def text(self, elem: ET.Element, tag: str, what: str, default: str | None = None) -> str:
        child = elem.find(tag)
        if child is None or child.text is None or not child.text.strip():
            if default is not None:
                return default
            self.fail(f"{what}: expected a <{tag}> element")
        return child.text.strip()

    def numbers(self, elem: ET.Element, tag: str, what: str, n: int | None = None,
                default: str | None = None) -> list[float]:
        raw = self.text(elem, tag, what, default)
        try:
            vals = [float(v) for v in raw.split()]
        except ValueError:
            self.fail(f"{what}: <{tag}> expected numbers, found {raw!r}")
        if n is not None and len(vals) != n:
            self.fail(f"{what}: <{tag}> expected {n} numbers, found {len(vals)} ({raw!r})")
        if not all(math.isfinite(v) for v in vals):
            self.fail(f"{what}: <{tag}> expected finite numbers, found {raw!r}")
        return vals


def transform_function(rd: Reader, axis_elem: ET.Element, what: str):
    """The transform function of a TransformAxis: (kind, f, slope) with kind constant, linear or spline."""
    fun = None
    for child in axis_elem:
        if child.tag in ("coordinates", "axis"):
            continue
        fun = child
        break
    if fun is None:
        return "constant", (lambda q: 0.0), 0.0
    if fun.tag == "function":  # OpenSim 3 wraps the function in <function>
        inner = list(fun)
        if not inner:
            return "constant", (lambda q: 0.0), 0.0
        fun = inner[0]
    return parse_function(rd, fun, what)


def rotation(ori) -> np.ndarray:
    """OpenSim's body-fixed X-Y-Z orientation (rad) as a rotation matrix."""
    return Rotation.from_euler("XYZ", ori).as_matrix()


def xml_root(path: Path, expected: str) -> ET.Element:
    """The root element of an XML file; unreadable or malformed XML is one line naming the file
    and what was ``expected``."""
    try:  # one feed: expat 2.5 re-scans a token that spans chunks, quadratic in a long text or comment
        return ET.fromstring(Path(path).read_bytes())
    except ET.ParseError as exc:
        raise DataFormatError(path, f"malformed XML ({exc}); expected {expected}", line=exc.position[0]) from None
    except OSError as exc:
        raise DataFormatError(path, f"cannot read file ({exc.strerror})") from None


def parse(path: Path):
    rd = Reader(path)
    root = xml_root(path, "an OpenSim model (.osim)")
    model = root if root.tag == "Model" else root.find("Model")
    if model is None:
        rd.fail(f"expected an <OpenSimDocument> with a <Model>, found <{root.tag}>")
    bodyset = model.find("BodySet/objects")
    if bodyset is None:
        rd.fail("expected a <BodySet> with <objects>")
    bodies, joints = {}, []
    for b in bodyset.findall("Body"):
        name = b.get("name", "")
        what = f"body {name}"
        mass = rd.numbers(b, "mass", what, 1)[0]
        if mass < 0:
            rd.fail(f"{what}: expected a non-negative mass, found {mass:g}")
        com = rd.numbers(b, "mass_center", what, 3, default="0 0 0")
        if b.find("inertia") is not None:  # OpenSim 4: Ixx Iyy Izz Ixy Ixz Iyz
            inertia = rd.numbers(b, "inertia", what, 6)
        else:
            inertia = [rd.numbers(b, f"inertia_{k}", what, 1, default="0")[0] for k in ("xx", "yy", "zz", "xy", "xz", "yz")]
        bodies[name] = {"mass": mass, "mass_center": com, "inertia": inertia}
        holder = b.find("Joint")  # OpenSim 3: the joint to the parent lives in the child body
        if holder is not None and len(holder):
            joints.append((list(holder)[0], name))
    jointset = model.find("JointSet/objects")
    if jointset is not None:
        joints += [(j, None) for j in jointset]
    return rd, model, bodies, joints


def frame_v4(rd: Reader, joint: ET.Element, socket: str, what: str):
    """(body, translation, orientation) of a joint's parent or child frame in an OpenSim 4 file."""
    ref = rd.text(joint, f"socket_{socket}_frame", what, default="") or rd.text(
        joint, f"socket_{socket}_frame_connectee_name", what, default="")
    if not ref:
        rd.fail(f"{what}: expected <socket_{socket}_frame>")
    for frame in joint.findall("frames/PhysicalOffsetFrame"):
        if frame.get("name") == ref:
            parent = rd.text(frame, "socket_parent", what, default="") or rd.text(
                frame, "socket_parent_connectee_name", what, default="")
            return (parent.rstrip("/").split("/")[-1], rd.numbers(frame, "translation", what, 3, default="0 0 0"),
                    rd.numbers(frame, "orientation", what, 3, default="0 0 0"))
    return ref.rstrip("/").split("/")[-1], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]


def joint_frames(rd: Reader, joint: ET.Element, owner: str | None, what: str):
    if owner is not None:  # OpenSim 3
        parent = rd.text(joint, "parent_body", what)
        return (parent, rd.numbers(joint, "location_in_parent", what, 3, default="0 0 0"),
                rd.numbers(joint, "orientation_in_parent", what, 3, default="0 0 0"),
                owner, rd.numbers(joint, "location", what, 3, default="0 0 0"),
                rd.numbers(joint, "orientation", what, 3, default="0 0 0"))
    parent, pt, po = frame_v4(rd, joint, "parent", what)
    child, ct, co = frame_v4(rd, joint, "child", what)
    return parent, pt, po, child, ct, co


def coordinates(rd: Reader, joint: ET.Element, what: str) -> dict[str, dict]:
    out = {}
    for c in joint.findall("CoordinateSet/objects/Coordinate") + joint.findall("coordinates/Coordinate"):
        name = c.get("name", "")
        cw = f"{what}, coordinate {name}"
        out[name] = {"range": rd.numbers(c, "range", cw, 2),
                     "default": rd.numbers(c, "default_value", cw, 1, default="0")[0],
                     "translational": rd.text(c, "motion_type", cw, default="rotational") == "translational"}
    return out


def transform_axes(rd: Reader, joint: ET.Element, jtype: str, coords: dict, what: str):
    """(rotations, translations): lists of (coordinate or None, axis, kind, f, slope)."""
    if jtype == "WeldJoint":
        return [], []
    if jtype == "PinJoint":
        if len(coords) != 1:
            rd.fail(f"{what}: expected one coordinate, found {len(coords)}")
        return [(next(iter(coords)), np.array(_Z), "linear", (lambda q: q), 1.0)], []
    if jtype == "UniversalJoint":  # about the joint frame's x, then about its y as the first turned it
        if len(coords) != 2:
            rd.fail(f"{what}: expected two coordinates, found {len(coords)}")
        return [(name, np.array(axis), "linear", (lambda q: q), 1.0) for name, axis in zip(coords, (_X, _Y))], []
    rot, trans = [], []
    st = joint.find("SpatialTransform")
    if st is None:
        rd.fail(f"{what}: CustomJoint without a <SpatialTransform>")
    for ax in st.findall("TransformAxis"):
        axname = ax.get("name", "")
        aw = f"{what}, {axname}"
        names = rd.text(ax, "coordinates", aw, default="").split()
        axis = np.array(rd.numbers(ax, "axis", aw, 3))
        norm = float(np.linalg.norm(axis))
        if norm == 0.0:
            rd.fail(f"{aw}: expected a non-zero axis")
        kind, f, slope = transform_function(rd, ax, aw)
        if len(names) > 1:
            rd.fail(f"{aw}: a function of several coordinates ({', '.join(names)}) is not supported")
        name = names[0] if names else None
        if name is not None and name not in coords:
            rd.fail(f"{aw}: coordinate {name!r} is not one of the joint's ({', '.join(coords)})")
        if name is None or kind == "constant":
            kind, slope, name = "constant", 0.0, None
        if abs(norm - 1.0) > 1e-6:  # keep the file's digits when it is a unit vector already
            axis = axis / norm
        entry = (name, axis, kind, f, slope)
        (rot if axname.startswith("rotation") else trans).append(entry)
    return rot, trans


def joint_pose(rot, trans, values: dict, frames) -> tuple[np.ndarray, np.ndarray]:
    """The child body's orientation (3 x 3) and origin (m) in the parent body's frame for the
    joint's coordinate ``values`` (rad or m): OpenSim's SpatialTransform, rotations about their axes
    in sequence, each axis in the frame the previous ones turned (body-fixed), translations along
    their axes in the parent's joint frame. ``rot``, ``trans``: ``transform_axes``'s; ``frames``:
    (parent translation, parent orientation, child translation, child orientation) of the joint."""
    pt, po, ct, co = frames
    R = np.eye(3)
    for name, axis, _, f, _ in rot:
        R = R @ Rotation.from_rotvec(axis * f(values[name] if name else 0.0)).as_matrix()
    t = np.zeros(3)
    for name, axis, _, f, _ in trans:
        t = t + axis * f(values[name] if name else 0.0)
    Rp, Rc = rotation(po), rotation(co)
    return Rp @ R @ Rc.T, np.asarray(pt, dtype=float) + Rp @ (t - R @ Rc.T @ np.asarray(ct, dtype=float))


def constraints(rd: Reader, model: ET.Element) -> list[dict]:
    """The model's enforced constraints: tag, name and, for a CoordinateCouplerConstraint, its
    independent coordinates, dependent coordinate and function (dependent = scale * f(independent))."""
    out = []
    cset = model.find("ConstraintSet/objects")
    for c in [] if cset is None else list(cset):
        name = c.get("name", "")
        what = f"constraint {name} ({c.tag})"
        if (rd.text(c, "isEnforced", what, default="true").lower() == "false"
                or rd.text(c, "isDisabled", what, default="false").lower() == "true"):  # OpenSim 4 / 3
            continue
        entry = {"tag": c.tag, "name": name, "what": what}
        if c.tag == "CoordinateCouplerConstraint":
            holder = c.find("coupled_coordinates_function")
            fun = list(holder)[0] if holder is not None and len(holder) else None
            if fun is None:
                rd.fail(f"{what}: expected a <coupled_coordinates_function>")
            entry |= {"independent": rd.text(c, "independent_coordinate_names", what).split(),
                      "dependent": rd.text(c, "dependent_coordinate_name", what),
                      "function": parse_function(rd, fun, what)[1],
                      "scale": rd.numbers(c, "scale_factor", what, 1, default="1")[0]}
        out.append(entry)
    return out
