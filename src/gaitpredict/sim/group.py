"""Simulators stepped together: ``SimulatorGroup`` owns one MuJoCo batch and its members.

Each member is a whole ``Simulator`` (its run, targets, logs and gait events); the group runs
their physics, one control interval of any of them in one MuJoCo call, and computes their
observations and first-pass gait events in one kernel call each. Results are the same bits as
each member stepping alone (``tests/policy/test_env_group.py``).
"""

from __future__ import annotations

import numpy as np

from gaitpredict import kernels
from gaitpredict.model import skeleton
from gaitpredict.sim.config import SimConfig
from gaitpredict.sim.physics import BatchPhysics, Physics
from gaitpredict.sim.simulator import Simulator


class SimulatorGroup:
    """``n`` simulators of one config whose control intervals run in one MuJoCo call.

    The methods take ``members``: any of the group's simulators, in row order (an episode that
    replays alone steps a subset); None means all of them.
    """

    def __init__(self, cfg: SimConfig, n: int):
        self.physics: Physics = BatchPhysics(skeleton.load_model(cfg.model, cfg.condition.body()), n)
        self.members = [Simulator(cfg, physics=self.physics, row=i) for i in range(n)]
        for sim in self.members:
            sim.group = self

    @classmethod
    def alone(cls, sim: Simulator) -> SimulatorGroup:
        """A group of one simulator on its own physics (the same calls for one as for many)."""
        if sim.group is not None:
            raise ValueError("alone() takes a simulator outside any group")
        group = cls.__new__(cls)
        group.physics, group.members = sim.physics, [sim]
        return group

    @staticmethod
    def of(members: list[Simulator]) -> SimulatorGroup:
        """The group of ``members`` (a lone simulator: a group of one); a ValueError unless they
        are of one group, in row order."""
        group = members[0].group
        if group is None:
            if len(members) > 1:
                raise ValueError("a group call needs simulators of one group, in row order")
            return SimulatorGroup.alone(members[0])
        group._rows(members)
        return group

    def _rows(self, members: list[Simulator] | None) -> list[int]:
        if members is None:
            return list(range(len(self.members)))
        rows = [s.row for s in members]
        if rows and rows[-1] >= len(self.members):
            raise ValueError("a group call needs simulators of one group, in row order")
        if any(b <= a for a, b in zip(rows, rows[1:])) or any(self.members[r] is not s for r, s in zip(rows, members)):
            raise ValueError("a group call needs simulators of one group, in row order")
        return rows

    def advance(self, corrections: np.ndarray, members: list[Simulator] | None = None) -> list[str]:
        """``Simulator.advance`` of ``members`` with ``corrections`` (n x 23), their physics in one
        MuJoCo call; returns each one's failure cause ("" while walking)."""
        sims = self.members if members is None else members
        rows, physics = self._rows(members), self.physics
        sub = sims[0].cfg.control_substeps
        control, state, sens = physics.buffers(len(sims), sub)
        run = [j for j, (s, c, u) in enumerate(zip(sims, corrections, control)) if s.controls(c, u)]
        failed = 0
        if len(run) == len(sims):
            ids = np.array(rows, np.int32) if len(sims) < physics.n else None
            failed = physics.rollout(ids, control, state, sens)
        elif run:
            control, state, sens = control[run], state[run], sens[run]
            failed = physics.rollout(np.array([rows[j] for j in run], np.int32), control, state, sens)
        quiet = dict(zip(run, self._quiet_intervals([sims[j] for j in run], state, sens))) if run else {}
        stepped = [False] * len(sims)
        for r, j in enumerate(run):
            if failed and physics.failed(rows[j]):
                continue
            sims[j].log_interval(state[r], sens[r])
            stepped[j] = True
        return [sim.quiet_interval() if done and quiet[j] else sim.events_after(done)
                for j, (sim, done) in enumerate(zip(sims, stepped))]

    @staticmethod
    def _quiet_intervals(sims: list[Simulator], state: np.ndarray, sens: np.ndarray) -> list[bool]:
        """Which of ``sims`` stepped an interval (``state``, ``sens``: n x sub x ...) in which the
        gait events' first pass finds nothing to look at, all in one kernel call."""
        first, cfg, m = sims[0], sims[0].cfg, sims[0].model
        times = np.array([s.steps * s.dt for s in sims])  # before the interval
        feet = np.array([(s.tracker.in_contact["r"], s.tracker.in_contact["l"]) for s in sims], np.uint8)
        return kernels.quiet_intervals(sens, state, cfg.control_substeps, m.nq, m.nv, times, feet, first.dt,
                                       cfg.contact_threshold_n, cfg.max_speed, cfg.min_pelvis_height_m)

    def state(self, members: list[Simulator] | None = None) -> tuple[np.ndarray, ...]:
        """(qpos, qvel, xpos, xmat, subtree_com, actuator_force), (n x ...) each, of ``members``:
        the state now, and what MuJoCo computed in the last physics step (as in an MjData after
        mj_step: kinematics one 2 ms step older than the state, servo torques)."""
        p, rows = self.physics, self._rows(members)
        sel = slice(None) if rows == list(range(p.n)) else rows
        return p.qpos[sel], p.qvel[sel], p.xpos[sel], p.xmat[sel], p.com[sel], p.force[sel]

    def observe(self, out: np.ndarray, members: list[Simulator] | None = None) -> np.ndarray:
        """``Simulator.observe`` of ``members`` into ``out`` (n x obs_size)."""
        p, rows = self.physics, self._rows(members)
        sims = [self.members[r] for r in rows]
        if isinstance(p, BatchPhysics) and rows == list(range(p.n)):
            p.observe_all(sims, out)
        else:
            for sim, o in zip(sims, out):
                sim.observe(o)
        return out
