"""Fit report: optimal NURBS placement vs plain least squares on every cycle and coordinate.

``gaitpredict curves fit falisse2019 --report DIR`` writes ``fit_report.json``, ``errors.csv``
and ``error_vs_k.png`` into DIR.
"""

from __future__ import annotations

import csv
import json
import multiprocessing as mp
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.curves import fit, nurbs


def _errors_deg(cycle, k: int, cfg: fit.FitConfig, curves=None) -> dict:
    """Worst and mean absolute error per coordinate (deg; mm for translations) of both methods.

    ``curves``: an existing optimal fit of this cycle (the built-in library) to measure instead of
    fitting again."""
    phase = cycle.phase
    out = {"trial": cycle.info.trial, "k": k, "optimal": {}, "lsq": {}, "seconds": []}
    for j, name in enumerate(C.COORDINATES):
        y = cycle.values[:, j]
        scale = 1000.0 if name in C.TRANSLATIONS else 180.0 / np.pi
        v = fit.least_squares_uniform(phase, y, k)
        e_lsq = np.abs(nurbs.uniform_design(k, phase) @ v - y) * scale
        if curves is None:
            f = fit.fit_curve(phase, y, replace(cfg, n_control=k))
            p, vals, w = f.positions, f.values, f.weights
            out["seconds"].append(f.seconds)
        else:
            p, vals, w = curves.positions[j], curves.values[j], curves.weights[j]
        e_opt = np.abs(nurbs.evaluate(p, vals, w, phase)[0] - y) * scale
        out["lsq"][name] = (float(e_lsq.max()), float(e_lsq.mean()))
        out["optimal"][name] = (float(e_opt.max()), float(e_opt.mean()))
    return out


def _job(args):
    return _errors_deg(*args)


def fit_report(cycles, out_dir: Path, *, ks=(4, 6, 8, 12, 16, 24), cfg: fit.FitConfig = fit.FitConfig(),
               sweep_cycle: int = 0, library=None) -> dict:
    """All cycles at K = cfg.n_control, and an error-vs-K sweep on one cycle.

    ``library``: CurveSets already fitted to these cycles with ``cfg`` (the built-in library): their
    errors are measured as they are, and only the sweep cycle is fitted again (for the timing)."""
    from gaitpredict.model.calibrate import ground_aligned

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cycles = [ground_aligned(c) for c in cycles]
    t0 = time.perf_counter()
    if library is not None:
        main_jobs = [(c, cfg.n_control, cfg, s) for c, s in zip(cycles, library)]
        sweep_ks = list(ks)
    else:
        main_jobs = [(c, cfg.n_control, cfg) for c in cycles]
        sweep_ks = [k for k in ks if k != cfg.n_control]
    jobs = main_jobs + [(cycles[sweep_cycle], k, cfg) for k in sweep_ks]
    with mp.get_context("spawn").Pool(os.cpu_count() or 1) as pool:
        results = pool.map(_job, jobs)
    main = results[:len(cycles)]
    sweep = {cfg.n_control: main[sweep_cycle]} | {r["k"]: r for r in results[len(cycles):]}
    timed = [r for r in results if r["seconds"]]
    angles = [n for n in C.COORDINATES if n in C.ANGLES]
    table = []
    for name in C.COORDINATES:
        unit = "mm" if name in C.TRANSLATIONS else "deg"
        table.append({
            "coordinate": name, "unit": unit,
            "optimal_worst": f"{max(r['optimal'][name][0] for r in main):.4f}",
            "optimal_mean": f"{np.mean([r['optimal'][name][1] for r in main]):.4f}",
            "lsq_worst": f"{max(r['lsq'][name][0] for r in main):.4f}",
            "lsq_mean": f"{np.mean([r['lsq'][name][1] for r in main]):.4f}"})
    seconds = [s for r in timed if r["k"] == cfg.n_control for s in r["seconds"]]
    summary = {
        "cycles": [c.info.trial for c in cycles], "n_control": cfg.n_control, "fit_config": cfg.__dict__,
        "optimal_fits_from": "built-in library" if library is not None else "fitted here",
        "angles_optimal_worst_deg": max(r["optimal"][n][0] for r in main for n in angles),
        "angles_optimal_mean_deg": float(np.mean([r["optimal"][n][1] for r in main for n in angles])),
        "angles_lsq_worst_deg": max(r["lsq"][n][0] for r in main for n in angles),
        "angles_lsq_mean_deg": float(np.mean([r["lsq"][n][1] for r in main for n in angles])),
        "seconds_per_fit_median": float(np.median(seconds)), "fits": len(seconds),
        "wall_s": round(time.perf_counter() - t0, 1),
        "error_vs_k": {str(k): {"optimal_worst_deg": max(sweep[k]["optimal"][n][0] for n in angles),
                                "lsq_worst_deg": max(sweep[k]["lsq"][n][0] for n in angles),
                                "optimal_mean_deg": float(np.mean([sweep[k]["optimal"][n][1] for n in angles])),
                                "lsq_mean_deg": float(np.mean([sweep[k]["lsq"][n][1] for n in angles]))}
                       for k in sorted(sweep)},
        "sweep_cycle": cycles[sweep_cycle].info.trial,
        "table": table,
    }
    (out_dir / "fit_report.json").write_text(json.dumps(summary, indent=1))
    with open(out_dir / "errors.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(table[0]))
        w.writeheader()
        w.writerows(table)
    _plot_error_vs_k(summary, out_dir / "error_vs_k.png")
    return summary


def _plot_error_vs_k(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ks = [int(k) for k in summary["error_vs_k"]]
    e = summary["error_vs_k"]
    fig, ax = plt.subplots(figsize=(6, 4))
    for key, label, style in (("optimal_worst_deg", "optimal placement, worst", "o-"),
                              ("lsq_worst_deg", "least squares uniform, worst", "s--"),
                              ("optimal_mean_deg", "optimal placement, mean", "o:"),
                              ("lsq_mean_deg", "least squares uniform, mean", "s:")):
        ax.semilogy(ks, [e[str(k)][key] for k in ks], style, label=label)
    ax.set_xlabel("control points K")
    ax.set_ylabel("absolute error over all angles (deg)")
    ax.set_title(f"Fit error vs K ({summary['sweep_cycle']})")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
