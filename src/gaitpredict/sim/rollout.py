"""The artefact of one simulation, and what is read from it (cycles, coordinates, heading).

``predict/`` and ``report/`` read rollouts from here, without the simulator."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gaitpredict.model import skeleton
from gaitpredict.sim import layout


@dataclass
class Rollout:
    """What one simulation produced. Times in s, angles in rad, forces in N."""

    start_phase: float
    period_s: float
    dt_s: float
    cycles_completed: int
    failure: str  # "" on success, else "fall", "leg_collision", "diverged", "stalled"
    failure_time_s: float
    heel_strikes_s: dict[str, list[float]]
    qpos: np.ndarray  # (nstep x nq) at every physics step
    grf_vertical_n: np.ndarray  # (nstep x 2): right, left
    torque_abs_sum_nm_s: float  # integral over time of the summed absolute joint torques
    steps: int
    #: Ground reaction on each foot (nstep x 2 x 3, world frame: x forward, y up, z right; N), the
    #: point where it acts (centre of pressure, m; zeros off the ground) and the torque about that
    #: point (N m). Empty in rollouts saved before they were recorded.
    grf_n: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    cop_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    grf_torque_nm: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    #: Integral over time of the summed squared joint torques (N^2 m^2 s).
    torque_sq_sum_nm2_s: float = 0.0

    @property
    def success(self) -> bool:
        return self.failure == ""

    @property
    def time_s(self) -> np.ndarray:
        return (np.arange(self.steps) + 1) * self.dt_s

    def cycle_bounds(self) -> list[tuple[int, int]]:
        """Physics-step index ranges of completed gait cycles (right heel strike to the next)."""
        hs = [0.0] + self.heel_strikes_s["r"] if self.start_phase % 1.0 < 1e-9 else self.heel_strikes_s["r"]
        idx = [int(round(t / self.dt_s)) - 1 for t in hs]
        idx = [max(i, 0) for i in idx]
        return [(a, b) for a, b in zip(idx[:-1], idx[1:]) if b > a]

    def cycle_headings_deg(self, last: int | None = None) -> np.ndarray:
        """Walking direction (deg, unwrapped) at the start of the first of the last ``last``
        completed cycles (all of them when None) and at the end of each; empty without one."""
        bounds = self.cycle_bounds()
        bounds = bounds[-int(last):] if last is not None else bounds
        if not bounds:
            return np.empty(0)
        return np.degrees(np.unwrap(heading_yaw(self.qpos[[bounds[0][0]] + [b for _, b in bounds]])))

    def save(self, path) -> None:
        np.savez_compressed(path, __kind__=np.array("Rollout"), qpos=self.qpos, grf=self.grf_vertical_n,
                            scalars=np.array([self.start_phase, self.period_s, self.dt_s, self.cycles_completed,
                                              self.failure_time_s, self.torque_abs_sum_nm_s, self.steps]),
                            failure=np.array(self.failure), heel_r=np.array(self.heel_strikes_s["r"]),
                            heel_l=np.array(self.heel_strikes_s["l"]), grf_n=self.grf_n, cop_m=self.cop_m,
                            grf_torque_nm=self.grf_torque_nm, torque_sq=np.array(self.torque_sq_sum_nm2_s))

    @staticmethod
    def load(path) -> Rollout:
        from gaitpredict.errors import NPZ_ERRORS, GaitError, npz_reason

        try:
            with np.load(path, allow_pickle=False) as z:
                if str(z["__kind__"]) != "Rollout":
                    raise GaitError(f"{path}: expected a Rollout .npz")
                sp, per, dt, cyc, ft, tq, n = z["scalars"]
                loads = {k: z[k] for k in ("grf_n", "cop_m", "grf_torque_nm") if k in z.files}
                if "torque_sq" in z.files:
                    loads["torque_sq_sum_nm2_s"] = float(z["torque_sq"])
                return Rollout(float(sp), float(per), float(dt), int(cyc), str(z["failure"]), float(ft),
                               {"r": z["heel_r"].tolist(), "l": z["heel_l"].tolist()}, z["qpos"], z["grf"],
                               float(tq), int(n), **loads)
        except NPZ_ERRORS as exc:
            raise GaitError(f"{path}: cannot read Rollout .npz ({npz_reason(exc)})") from None

    def coordinates(self) -> np.ndarray:
        """Model coordinates (nstep x 29)."""
        return skeleton.coordinates_from_qpos(self.qpos)

    def peak_knee_flexion_deg(self, side: str = "r") -> np.ndarray:
        """Peak knee flexion (deg, positive in flexion) of each completed gait cycle."""
        j = layout.qpos_index(f"knee_angle_{side}")
        return np.array([float(np.degrees(-self.qpos[a:b + 1, j].min())) for a, b in self.cycle_bounds()])

    def summary(self) -> dict:
        knee = self.peak_knee_flexion_deg("r")
        return {
            "cycles_completed": self.cycles_completed,
            "success": self.success,
            "failure": self.failure or None,
            "failure_time_s": round(self.failure_time_s, 4) if self.failure else None,
            "simulated_s": round(self.steps * self.dt_s, 4),
            "right_heel_strikes": len(self.heel_strikes_s["r"]),
            "left_heel_strikes": len(self.heel_strikes_s["l"]),
            "peak_knee_flexion_r_deg": [round(float(k), 2) for k in knee],
            "torque_abs_sum_nm_s": round(self.torque_abs_sum_nm_s, 2),
        }


def heading_yaw(qpos: np.ndarray) -> np.ndarray:
    """Walking direction (rad) of the pelvis forward axis about the vertical, for qpos rows (n x nq);
    the observation's heading frame turns by it (``kernels.observation``)."""
    w, x, y, z = qpos[:, 3], qpos[:, 4], qpos[:, 5], qpos[:, 6]
    return np.arctan2(-2.0 * (x * z - w * y), w * w + x * x - y * y - z * z)
