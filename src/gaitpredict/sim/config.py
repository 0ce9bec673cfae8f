"""The simulation's settings."""

from __future__ import annotations

from dataclasses import dataclass, field

from gaitpredict.config import NON_NEGATIVE, POSITIVE, at_least, between, checked
from gaitpredict.errors import ConfigError
from gaitpredict.model import skeleton
from gaitpredict.sim.condition import ConditionConfig


@checked(control_substeps=at_least(1), max_correction_rad=between(0.0, 1.5), contact_threshold_n=POSITIVE,
         min_swing_s=NON_NEGATIVE, min_pelvis_height_m=NON_NEGATIVE, max_speed=POSITIVE, max_stall_strides=POSITIVE,
         scan_intervals=at_least(1), steer_gain=between(0.0, 5.0))
@dataclass(frozen=True)
class SimConfig:
    """Simulation settings."""

    model: skeleton.ModelConfig = field(default_factory=skeleton.ModelConfig)
    #: Physics steps per policy call: 16 x 2 ms = 31.25 Hz control (the paper's policy ~30 Hz).
    control_substeps: int = 16
    #: Largest policy correction added to a joint target (rad).
    max_correction_rad: float = 0.5
    #: Move each policy correction linearly over its control interval, from the last interval's to
    #: the new one (a first-order hold; False: held for the interval, a zero-order hold). A held
    #: correction changes the servo torques in one physics step every interval, and MuJoCo's contact
    #: forces follow at once: a foot carrying 300 N at toe-off dropped below the contact threshold
    #: at an interval's first step and made a second contact onset (docs/simulator.md).
    correction_ramp: bool = True
    #: A foot is in contact when its vertical ground force exceeds this (N, ~3 % of body weight).
    contact_threshold_n: float = 20.0
    #: A heel strike needs the foot off the ground at least this long before (s).
    min_swing_s: float = 0.15
    #: Fall when the pelvis drops below this height (m).
    min_pelvis_height_m: float = 0.55
    #: Divergence when any joint speed exceeds this (rad/s or m/s).
    max_speed: float = 100.0
    #: Give up ("stalled") when no right heel strike happens for this many reference stride times
    #: (plus one stride, to allow for a start mid-cycle).
    max_stall_strides: float = 2.0
    #: Devices and impairments applied to the body (``sim.condition``); empty: none.
    condition: ConditionConfig = field(default_factory=ConditionConfig)
    #: Heading feedback outside the policy (rad of hip rotation per rad of turn; 0: none): each
    #: interval both hips' rotation targets move by this gain times the change of the walking
    #: direction since the run's start, in opposite senses, so that the stance hip turns the pelvis
    #: back toward the start direction. The policy keeps no direction of its own (docs/policy.md,
    #: "Heading feedback").
    steer_gain: float = 0.0
    #: Control intervals per scan of the gait events in ``Simulator.run`` (speed only: the
    #: outcome is identical for any value).
    scan_intervals: int = 8

    def __post_init__(self):
        if self.scan_intervals < 1 or self.control_substeps < 1:
            raise ConfigError("scan_intervals and control_substeps: expected at least 1")
