"""Matplotlib figures. Every plot reads artefacts; none runs a simulation. Angles in degrees."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gaitpredict import coordinates as C  # noqa: E402


def _unit(name: str) -> tuple[float, str]:
    return (1.0, "m") if name in C.TRANSLATIONS else (180.0 / np.pi, "deg")


def plot_cycles(cycles, path: str | Path, *, title: str = "Gait cycles") -> Path:
    """All cycles per coordinate (deg / m) against % gait cycle, one panel per coordinate."""
    names = C.COORDINATES
    ncol = 6
    nrow = int(np.ceil(len(names) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.0 * ncol, 2.3 * nrow), sharex=True)
    for ax, name in zip(axes.flat, names):
        scale, unit = _unit(name)
        for c in cycles:
            j = c.info.coordinate_names.index(name)
            y = c.values[:, j]
            if name == "pelvis_tx":
                y = y + c.stride_length_m * c.phase
            ax.plot(100 * c.phase, scale * y, lw=1, label=c.info.trial)
        ax.set_title(name, fontsize=9)
        ax.set_ylabel(unit, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("% gait cycle", fontsize=8)
    axes.flat[0].legend(fontsize=6, ncol=2)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path, tight=False)


#: Coordinates of Figure 1 beyond the modification space: the main sagittal joints.
MAIN_COORDINATES = ("pelvis_tilt", "hip_flexion_r", "hip_flexion_l", "knee_angle_l", "ankle_angle_r",
                    "ankle_angle_l")


def _save(fig, path, *, tight: bool = True) -> Path:
    """Write the figure atomically (its format from the extension) and close it."""
    from gaitpredict.rundir import atomic_path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if tight:
        fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return path


def figure1_data(reference: np.ndarray, predictions: np.ndarray, names: list[str], cycle_label: str) -> dict:
    """What Figure 1 plots, per coordinate (deg, or m): the reference cycle and the successful
    predictions' mean, standard deviation, lowest and highest at every % of the cycle (101 samples)."""
    ok = np.array([p for p in predictions if np.all(np.isfinite(p))]).reshape(-1, *reference.shape)
    out = {"cycle": cycle_label, "predictions": int(ok.shape[0]), "coordinates": {}}
    for name in names:
        j = C.COORDINATES.index(name)
        scale, unit = _unit(name)
        row = {"unit": unit, "reference": (scale * reference[:, j]).round(4).tolist()}
        if ok.shape[0]:
            y = scale * ok[:, :, j]
            row.update(mean=y.mean(axis=0).round(4).tolist(), sd=y.std(axis=0).round(4).tolist(),
                       low=y.min(axis=0).round(4).tolist(), high=y.max(axis=0).round(4).tolist())
        out["coordinates"][name] = row
    return out


def plot_figure1(reference: np.ndarray, predictions: np.ndarray, names: list[str], path, *,
                 c1: list[np.ndarray] = (), limits: dict[str, list[tuple[str, float]]] | None = None,
                 cycle_label: str = "13th") -> Path:
    """Figure 1 of Bonis et al., extended: joint angles during one gait cycle (deg, or m).

    ``reference`` (101 x 29): the C0 cycle (green); ``predictions`` (n x 101 x 29): each successful
    prediction (red, NaN rows skipped); ``c1``: optional measured C1 cycles (blue); ``limits``: per
    coordinate, the (label, value) of each limit of the scenario (dashed; deg or m)."""
    x = np.linspace(0, 100, reference.shape[0])
    ncol = 4
    nrow = int(np.ceil(len(names) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 2.7 * nrow), sharex=True, squeeze=False)
    for ax, name in zip(axes.flat, names):
        j = C.COORDINATES.index(name)
        scale, unit = _unit(name)
        for k, p in enumerate(predictions):
            if np.all(np.isfinite(p)):
                ax.plot(x, scale * p[:, j], color="tab:red", lw=0.8, alpha=0.5,
                        label="prediction" if k == 0 else None)
        for k, c in enumerate(c1):
            ax.plot(x, scale * c[:, j], color="tab:blue", lw=1.2, label="C1" if k == 0 else None)
        ax.plot(x, scale * reference[:, j], color="tab:green", lw=2, label="C0")
        for label, value in (limits or {}).get(name, ()):
            ax.axhline(value, color="k", ls="--", lw=1, label="limit")
            ax.annotate(label, (100, value), fontsize=7, ha="right", va="bottom")
        ax.set_title(name, fontsize=10)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("% gait cycle")
    handles, labels = [], []
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="upper left", ncol=len(labels), fontsize=9, frameon=False)
    fig.suptitle(f"Joint kinematics during the {cycle_label} gait cycle (gait2392 signs: knee flexion negative)")
    return _save(fig, path)


def plot_convergence(csv_path, path) -> Path:
    """Best and median objective per generation, and the best candidate's terms."""
    import csv

    rows = list(csv.DictReader(open(csv_path)))
    g = [int(r["generation"]) for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6))
    axes[0].semilogy(g, [float(r["best_objective"]) + 1e-6 for r in rows], label="best so far")
    axes[0].semilogy(g, [float(r["gen_median"]) + 1e-6 for r in rows], label="generation median")
    axes[0].set_title("objective")
    axes[0].legend()
    axes[1].plot(g, [float(r["gen_best_failure_term"]) for r in rows], label="generation best")
    axes[1].plot(g, [float(r["best_failure"]) for r in rows], label="best so far")
    axes[1].set_title("failure term (0 = walks all cycles)")
    axes[1].legend()
    axes[2].plot(g, [float(r["gen_best_constraints"]) for r in rows], label="generation best")
    axes[2].plot(g, [float(r["best_constraints"]) for r in rows], label="best so far")
    axes[2].set_title("constraints: beyond their limits (deg or m)")
    axes[2].legend()
    for ax in axes:
        ax.set_xlabel("generation")
        ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_constraints_per_cycle(constraints: list[dict], path) -> Path:
    """Each constraint's measure in every gait cycle of the simulation, its limit and the
    reference's value (``constraints``: dicts with description, per_cycle, limit, reference)."""
    fig, axes = plt.subplots(1, len(constraints), figsize=(7 * len(constraints), 3.4), squeeze=False)
    for ax, c in zip(axes[0], constraints):
        ax.plot(np.arange(1, len(c["per_cycle"]) + 1), c["per_cycle"], "o-", color="tab:red", label="prediction")
        ax.axhline(c["reference"], color="tab:green", label="reference")
        ax.axhline(c["limit"], color="k", ls="--", label="limit")
        ax.set_title(c["description"], fontsize=10)
        ax.set_xlabel("gait cycle")
        ax.legend()
        ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_grf(sim_bw: np.ndarray, measured_bw: np.ndarray | None, path) -> Path:
    """Vertical GRF over one gait cycle (body weights): simulated right / left, measured right."""
    fig, ax = plt.subplots(figsize=(7, 3.4))
    x = np.linspace(0, 100, sim_bw.shape[0])
    ax.plot(x, sim_bw[:, 0], color="tab:red", label="simulated right")
    ax.plot(x, sim_bw[:, 1], color="tab:orange", label="simulated left")
    if measured_bw is not None:
        xm = np.linspace(0, 100, measured_bw.shape[-1])
        for k, m in enumerate(np.atleast_2d(measured_bw)):
            ax.plot(xm, m, color="tab:green", lw=0.8, alpha=0.6, label="measured right (C0)" if k == 0 else None)
    ax.set_xlabel("% gait cycle")
    ax.set_ylabel("vertical GRF (body weights)")
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_training(csv_paths, path) -> Path:
    """PPO training curves: episode return, episode length, cycles walked per episode. Several
    metrics files (a run and the fine-tunes that continued it) are drawn one after the other."""
    import csv

    if isinstance(csv_paths, (str, Path)):
        csv_paths = [csv_paths]
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.4))
    offset = 0.0
    for k, csv_path in enumerate(csv_paths):
        rows = list(csv.DictReader(open(csv_path)))
        s = offset + np.array([float(r["steps"]) for r in rows]) / 1e6
        for ax, key in zip(axes, ("charts/episode_return", "charts/episode_length_s", "charts/episode_cycles")):
            ax.plot(s, [float(r[key]) for r in rows], color=f"C{k}", label=Path(csv_path).parent.name)
        offset = float(s[-1]) if len(s) else offset
    for ax, title in zip(axes, ("episode return", "episode length (s)", "gait cycles per episode")):
        ax.set_title(title)
        ax.set_xlabel("policy steps (millions)")
        ax.grid(alpha=0.3)
    if len(csv_paths) > 1:
        axes[0].legend(fontsize=8)
    return _save(fig, path)


def plot_consensus(consensus: dict, path, *, names: list[str] | None = None) -> Path:
    """The seeds' consensus (``predict.seeds.consensus``): per coordinate the mean predicted cycle
    across seeds (red) with a band of one standard deviation between seeds, and the reference
    (green); default coordinates: the twelve that change most."""
    rows = {r["coordinate"]: r for r in consensus["coordinates"]}
    if not rows:
        raise ValueError("no seed walked every cycle: nothing to draw")
    names = names or [r["coordinate"] for r in sorted(rows.values(), key=lambda r: -r["change"])[:12]]
    ncol = 4
    nrow = int(np.ceil(len(names) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 2.7 * nrow), sharex=True, squeeze=False)
    for ax, name in zip(axes.flat, names):
        r = rows[name]
        mean, band = np.array(r["mean_cycle"]), np.array(r["spread_band"])
        x = np.linspace(0, 100, mean.size)
        ax.fill_between(x, mean - band, mean + band, color="tab:red", alpha=0.25, lw=0, label="spread between seeds")
        ax.plot(x, mean, color="tab:red", lw=1.5, label="mean prediction")
        ax.plot(x, r["reference_cycle"], color="tab:green", lw=2, label="C0")
        ax.set_title(f"{name}: spread {r['spread']:.1f} / change {r['change']:.1f} {r['unit']}", fontsize=9)
        ax.set_ylabel(r["unit"])
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("% gait cycle")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper left", ncol=len(labels), fontsize=9, frameon=False)
    fig.suptitle(f"{consensus['scenario']}: {len(consensus['seeds'])} seeds, the mean scored cycle of each")
    return _save(fig, path)
