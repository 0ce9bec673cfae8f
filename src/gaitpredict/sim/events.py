"""Gait events of a running simulation: heel strikes, cycles, falls, collisions, divergence, stalls."""

from __future__ import annotations

import bisect
import math

import numpy as np

from gaitpredict import kernels
from gaitpredict.sim.config import SimConfig
from gaitpredict.sim.layout import SENS_FALL, SENS_FALL_START, SENS_LEGS


class GaitEvents:
    """Heel strikes, cycle count, falls, leg collisions, divergence and stalls from the sensor and
    state rows of whole control intervals."""

    def __init__(self, cfg: SimConfig, dt: float, start_phase: float, nq: int, nv: int):
        self.cfg, self.dt = cfg, dt
        self.heel_strikes_s: dict[str, list[float]] = {"r": [], "l": []}
        self.in_contact = {"r": True, "l": True}
        self.last_off_s = {"r": -1.0, "l": -1.0}
        # A run starting at phase 0 begins at a right heel strike: that is cycle 1's start.
        self.started = start_phase % 1.0 < 1e-9
        # full physics state rows: time, qpos (nq), qvel (nv), ...
        self._height = 1 + 1  # qpos[1]: pelvis height
        self._nq, self._nv = nq, nv
        self._qv = slice(1, 1 + nq + nv)
        self._v = slice(1 + nq, 1 + nq + nv)

    @property
    def cycles_completed(self) -> int:
        n = len(self.heel_strikes_s["r"])
        return n if self.started else max(n - 1, 0)

    def cycle_end_step(self, cycles: int) -> int:
        """Physics step index of the right heel strike that completes cycle number ``cycles``."""
        t = self.heel_strikes_s["r"][cycles - 1 if self.started else cycles]
        return int(round(t / self.dt)) - 1

    def truncate(self, until_s: float) -> None:
        """Forget heel strikes after ``until_s``."""
        for side in ("r", "l"):
            self.heel_strikes_s[side] = [t for t in self.heel_strikes_s[side] if t <= until_s]

    def scan(self, sens: np.ndarray, state: np.ndarray, first_step: int, sub: int, period_s: float):
        """Process steps ``first_step`` .. ``first_step + n - 1`` (whole intervals of ``sub`` steps):
        sensor rows and full physics state rows (time, qpos, qvel, ...).

        Returns (failure, time_s, interval) of the first failure ("" when none; interval = index
        within the block). Within an interval, divergence comes first (NaN or exploding speeds at
        its end, or MuJoCo's own reset after bad accelerations, seen as time going back), then a
        fall or leg collision (first touching row), then the pelvis height, then a stall.
        """
        cfg, dt = self.cfg, self.dt
        n = sens.shape[0]
        m = n // sub
        other, changes = kernels.scan_block(sens, state, sub, self._nq, self._nv, first_step * dt, dt,
                                            cfg.contact_threshold_n, self.in_contact["r"], self.in_contact["l"],
                                            cfg.max_speed, cfg.min_pelvis_height_m)
        last_before = self.heel_strikes_s["r"][-1] if self.heel_strikes_s["r"] else 0.0
        for k, foot, loaded in changes:  # heel strikes (after a long enough swing) and toe-offs
            side, t = "rl"[foot], (first_step + 1 + k) * dt
            if not loaded:
                self.last_off_s[side] = t
            elif self.last_off_s[side] >= 0 and t - self.last_off_s[side] >= cfg.min_swing_s:
                self.heel_strikes_s[side].append(t)
            self.in_contact[side] = bool(loaded)
        candidates = []  # (interval, priority, failure, time)
        if other:  # the rest only where something may have happened
            self._failures(sens, state, first_step, sub, candidates)
        i = self._stall(first_step, m, sub, period_s, last_before)
        if i is not None:
            candidates.append((i, 3, "stalled", (first_step + (i + 1) * sub) * dt))
        if not candidates:
            return "", 0.0, m
        i, _, what, t = min(candidates)
        return what, t, i

    def _failures(self, sens: np.ndarray, state: np.ndarray, first_step: int, sub: int, candidates: list) -> None:
        """Divergence, falls and leg collisions in the block, as (interval, priority, failure, time)."""
        cfg, dt = self.cfg, self.dt
        n = sens.shape[0]
        m = n // sub
        ends = state[sub - 1::sub]
        x = ends[:, self._qv]
        if (not math.isfinite(float(x.sum())) or np.abs(ends[:, self._v]).max() > cfg.max_speed
                or state[-1, 0] < (first_step + n - 0.5) * dt):
            bad = (~np.isfinite(x).all(axis=1)) | (np.abs(np.nan_to_num(ends[:, self._v], nan=0.0)).max(axis=1)
                                                   > cfg.max_speed)
            back = state[:, 0] < (first_step + 0.5 + np.arange(n)) * dt
            bad |= back.reshape(m, sub).any(axis=1)
            i = int(np.flatnonzero(bad)[0])
            candidates.append((i, 0, "diverged", (first_step + (i + 1) * sub) * dt))
        if sens[:, SENS_FALL_START:SENS_LEGS + 1].any():
            bad = np.flatnonzero(sens[:, SENS_FALL].max(axis=1) > 0)
            legs = np.flatnonzero(sens[:, SENS_LEGS] > 0)
            kb = int(bad[0]) if bad.size else n
            kl = int(legs[0]) if legs.size else n
            k, what = (kb, "fall") if kb <= kl else (kl, "leg_collision")
            candidates.append((k // sub, 1, what, (first_step + 1 + k) * dt))
        low = ends[:, self._height] < cfg.min_pelvis_height_m
        if low.any():
            i = int(np.flatnonzero(low)[0])
            candidates.append((i, 2, "fall", (first_step + (i + 1) * sub) * dt))

    def _stall(self, first_step: int, m: int, sub: int, period_s: float, last_before: float) -> int | None:
        """The first of ``m`` intervals from ``first_step`` that ends ``max_stall_strides`` (+1)
        strides after the last right heel strike before it (or the start); ``last_before``: the last
        strike before the block."""
        dt = self.dt
        limit = self.cfg.max_stall_strides * period_s + period_s
        if (first_step + m * sub) * dt - last_before <= limit:
            return None
        strikes = self.heel_strikes_s["r"]
        for i in range(m):
            now = (first_step + (i + 1) * sub) * dt
            k = bisect.bisect_right(strikes, now + 0.5 * dt)  # strikes up to this interval's end
            if now - (strikes[k - 1] if k else 0.0) > limit:
                return i
        return None
