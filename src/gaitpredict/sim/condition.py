"""What a condition does to the body: devices and impairments, in the units of a gait lab.

``ConditionConfig`` is the condition of a scenario, in the model's (OpenSim gait2392) coordinates
and sign conventions, degrees, centimetres and kilograms:

- ``stops``: a joint stop on any actuated coordinate (a brace, an orthosis' limit), one or both
  sides; a stiff joint limit (MuJoCo solref ``stiffness_s``) that engages ``margin_deg`` before
  each stated angle, so that the limit's give under a swinging joint stays within it (the knee
  swinging into a stop at 20 deg passed it by 0.4-0.8 deg with no margin; with 1 deg it peaks
  at 19.4-19.7, benchmarks/stop_margin.py).
- ``locks``: a joint held at one angle (a locked orthosis), a stop with both sides at the angle.
- ``torque_limits``: the joint torque a coordinate can produce, as a fraction of the model's limit,
  in one direction (``negative``: e.g. plantarflexion at the ankle, flexion at the knee) or both.
- ``added_masses``: a mass on a segment at a point of the segment's frame (default: its centre of
  mass), a rigidly attached body.
- ``sole``: a raised sole under each foot (cm): the foot's contact spheres sit that much lower.

Stops, locks and torque limits are applied per simulation (``Condition``, below, the runtime form
that the training variation also uses); the masses and soles are part of the compiled model
(``skeleton.build_mjcf``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from gaitpredict import coordinates as C
from gaitpredict.config import POSITIVE, Rule, between, checked, name_in, one_of
from gaitpredict.errors import ConfigError
from gaitpredict.model.skeleton import BodyChanges

#: Time constant (s, MuJoCo solref) of a stiff joint stop: penetration under load below 1 deg.
STOP_STIFFNESS_S = 0.005
#: How far before its stated angle a stop engages (deg): more than the limit's give (module docstring).
STOP_MARGIN_DEG = 1.0

#: The model's segments (OpenSim gait2392 body names) that can carry an added mass.
SEGMENTS = ("pelvis", "femur_r", "tibia_r", "talus_r", "calcn_r", "toes_r", "femur_l", "tibia_l", "talus_l",
            "calcn_l", "toes_l", "torso", "humerus_r", "ulna_r", "radius_r", "hand_r", "humerus_l", "ulna_l",
            "radius_l", "hand_l")


ACTUATED_COORDINATE = name_in(C.ACTUATED, "an actuated coordinate of the model (pelvis coordinates are free)")
SEGMENT = name_in(SEGMENTS, f"a segment of the model ({', '.join(SEGMENTS)})")
_ANGLE = between(-180.0, 180.0)
_FRACTION = Rule("a value in [0.0, 1.0]", lambda v: 0.0 <= v <= 1.0,
                 hint=lambda v: f" (a fraction of the model's limit: {v:g} % is {v / 100:g})" if 1 < v <= 100 else "")


@checked(coordinate=ACTUATED_COORDINATE, min_deg=_ANGLE, max_deg=_ANGLE, stiffness_s=between(0.0, 1.0, low_open=True),
         margin_deg=between(0.0, 10.0))
@dataclass(frozen=True)
class JointStop:
    """The coordinate stays within [min_deg, max_deg] (either may be none: that side is free); the
    simulated stop engages ``margin_deg`` inside each stated angle."""

    coordinate: str
    min_deg: float | None = None
    max_deg: float | None = None
    stiffness_s: float = STOP_STIFFNESS_S
    margin_deg: float = STOP_MARGIN_DEG

    def __post_init__(self):
        if self.min_deg is None and self.max_deg is None:
            raise ConfigError(f"JointStop {self.coordinate}: expected min_deg, max_deg or both, found neither")
        if self.min_deg is not None and self.max_deg is not None and not self.min_deg < self.max_deg:
            raise ConfigError(f"JointStop {self.coordinate}: expected min_deg < max_deg, found "
                              f"{self.min_deg} and {self.max_deg} (a joint held at one angle is a lock)")
        if self.min_deg is not None and self.max_deg is not None and not self.max_deg - self.min_deg > 2 * self.margin_deg:
            raise ConfigError(f"JointStop {self.coordinate}: expected max_deg - min_deg > 2 x margin_deg "
                              f"({2 * self.margin_deg:g} deg), found {self.max_deg - self.min_deg:g}")


@checked(coordinate=ACTUATED_COORDINATE, angle_deg=_ANGLE, stiffness_s=between(0.0, 1.0, low_open=True))
@dataclass(frozen=True)
class JointLock:
    """The coordinate is held at ``angle_deg``."""

    coordinate: str
    angle_deg: float
    stiffness_s: float = STOP_STIFFNESS_S


@checked(coordinate=ACTUATED_COORDINATE, fraction=_FRACTION, direction=one_of("both", "negative", "positive"))
@dataclass(frozen=True)
class TorqueLimit:
    """The coordinate's joint torque is limited to ``fraction`` of the model's limit in ``direction``
    (the sign of the coordinate it drives toward)."""

    coordinate: str
    fraction: float
    direction: str = "both"


@checked(segment=SEGMENT, kg=between(0.0, 50.0, low_open=True))
@dataclass(frozen=True)
class AddedMass:
    """``kg`` rigidly attached to ``segment`` at ``position_m`` (segment frame; none: its centre of mass)."""

    segment: str
    kg: float
    position_m: tuple[float, float, float] | None = None

    def __post_init__(self):
        if self.position_m is not None and not all(abs(x) <= 1.0 for x in self.position_m):
            raise ConfigError(f"AddedMass {self.segment}.position_m: expected metres within 1 m of the segment's "
                              f"origin, found {self.position_m}")


@checked(right_cm=between(0.0, 10.0), left_cm=between(0.0, 10.0))
@dataclass(frozen=True)
class Sole:
    """Raised soles (cm) under the right and left foot."""

    right_cm: float = 0.0
    left_cm: float = 0.0

    @property
    def metres(self) -> tuple[float, float]:
        return self.right_cm / 100.0, self.left_cm / 100.0


@checked(speed_m_s=POSITIVE)
@dataclass(frozen=True)
class ConditionConfig:
    """Everything applied to the body (module docstring); empty: the body as modelled."""

    stops: tuple[JointStop, ...] = ()
    locks: tuple[JointLock, ...] = ()
    torque_limits: tuple[TorqueLimit, ...] = ()
    added_masses: tuple[AddedMass, ...] = ()
    sole: Sole = field(default_factory=Sole)
    #: Walking-speed target (m/s) the objective scores against; none: no target.
    speed_m_s: float | None = None

    def __post_init__(self):
        for kind, items in (("stops", self.stops), ("locks", self.locks), ("torque_limits", self.torque_limits)):
            names = [x.coordinate for x in items]
            twice = sorted({n for n in names if names.count(n) > 1})
            if twice:
                raise ConfigError(f"condition.{kind}: {', '.join(twice)} listed twice")
        stops = {s.coordinate: s for s in self.stops}
        for lock in self.locks:
            s = stops.get(lock.coordinate)
            if s is not None and not ((s.min_deg is None or s.min_deg <= lock.angle_deg)
                                      and (s.max_deg is None or lock.angle_deg <= s.max_deg)):
                raise ConfigError(f"condition: the stop of {lock.coordinate} [{s.min_deg}, {s.max_deg}] deg excludes "
                                  f"its lock at {lock.angle_deg} deg")

    @property
    def empty(self) -> bool:
        return self == ConditionConfig()

    def limits_deg(self) -> dict[str, tuple[float, float]]:
        """Per coordinate with a stop or a lock: the (min, max) angle it is held within (deg; inf: free)."""
        out = {s.coordinate: (-math.inf if s.min_deg is None else s.min_deg, math.inf if s.max_deg is None else s.max_deg)
               for s in self.stops}
        for lock in self.locks:
            out[lock.coordinate] = (lock.angle_deg, lock.angle_deg)
        return out

    def engaged_deg(self) -> dict[str, tuple[float, float]]:
        """``limits_deg`` where the simulated stops engage: each stop ``margin_deg`` inside its
        stated angles (a lock as stated)."""
        out, locked = self.limits_deg(), {x.coordinate for x in self.locks}
        for s in self.stops:
            if s.coordinate not in locked:
                lo, hi = out[s.coordinate]
                out[s.coordinate] = (lo + s.margin_deg, hi - s.margin_deg)
        return out

    def runtime(self) -> Condition:
        """The per-simulation part (rad, fractions)."""
        stiffness = {s.coordinate: s.stiffness_s for s in self.stops} | {x.coordinate: x.stiffness_s for x in self.locks}
        stops = tuple((name, math.radians(lo) if math.isfinite(lo) else lo, math.radians(hi) if math.isfinite(hi) else hi,
                       stiffness[name]) for name, (lo, hi) in self.engaged_deg().items())
        torque = tuple((t.coordinate, t.fraction if t.direction != "positive" else 1.0,
                        t.fraction if t.direction != "negative" else 1.0) for t in self.torque_limits)
        return Condition(stops=stops, torque_scale=torque)

    def body(self) -> BodyChanges:
        """The part compiled into the model."""
        return BodyChanges(soles_m=self.sole.metres, masses=tuple(
            (m.segment, m.kg, m.position_m) for m in self.added_masses))


@dataclass(frozen=True)
class Condition:
    """What is applied per simulation, on top of the model: joint stops (joint, lower, upper in
    qpos units (rad; +-inf: free), solref time constant s), torque limits (actuated joint, fraction
    of the model's limit toward negative and toward positive values) and segment masses (body,
    factor of its mass; its inertia scales alike)."""

    stops: tuple[tuple[str, float, float, float], ...] = ()
    torque_scale: tuple[tuple[str, float, float], ...] = ()
    mass_scale: tuple[tuple[str, float], ...] = ()

    def then(self, other: Condition) -> Condition:
        """This condition with ``other`` applied on top."""
        return Condition(self.stops + other.stops, self.torque_scale + other.torque_scale,
                         self.mass_scale + other.mass_scale)

