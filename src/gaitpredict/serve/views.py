"""What the page draws of a finished run, read from its artefacts (never a new search).

``scene``: the model's primitive geoms (type, size, colour) and, per frame at 30 fps, every geom's
position and rotation for the prediction and for the reference played kinematically beside it;
the page's own WebGL renderer draws them. ``plots``: the Figure-1 cycle (the 13th) of the
prediction, of every successful robustness run and of the reference (deg, or m), the vertical GRF
over that cycle against the measured one (body weights), the convergence per generation, and the
realism table; for a seed of a several-seeds run (``predict --seeds``), the seeds' mean scored cycle
and spread per coordinate (the band the plots shade). Both are cached in the run directory
(written atomically) once computed.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.predict.seeds import CONSENSUS_FILE, SEEDS_FILE, read_listing
from gaitpredict.rundir import read_json, write_text

FPS = 30
#: MuJoCo geom types the renderer draws (plane, sphere, capsule, box).
GEOM_TYPES = {0: "plane", 2: "sphere", 3: "capsule", 6: "box"}
#: The gait cycle (0-based) Figure 1 shows, as in the report.
FIGURE_CYCLE = 12


def _f32(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f4").tobytes()).decode()


def _cached(run_dir: Path, name: str, build) -> dict:
    path = Path(run_dir) / name
    sources = [Path(run_dir) / "prediction.json", Path(run_dir).parent / CONSENSUS_FILE]
    newest = max(p.stat().st_mtime for p in sources if p.is_file())
    if path.is_file() and path.stat().st_mtime >= newest:
        return read_json(path)
    data = build(Path(run_dir))
    write_text(path, json.dumps(data, separators=(",", ":")))
    return data


def report(run_dir: Path) -> Path:
    """The run's HTML report (without video), written when missing or older than the prediction."""
    from gaitpredict.report.html import write_report

    path = Path(run_dir) / "report.html"
    if not path.is_file() or path.stat().st_mtime < (Path(run_dir) / "prediction.json").stat().st_mtime:
        write_report(run_dir, video=False)
    return path


def scene(run_dir: Path) -> dict:
    return _cached(run_dir, "view_scene.json", _scene)


def plots(run_dir: Path) -> dict:
    return _cached(run_dir, "view_plots.json", _plots)


def _scene(run_dir: Path) -> dict:
    import mujoco

    from gaitpredict.model import skeleton
    from gaitpredict.predict import evaluate as E
    from gaitpredict.predict.run import load_config
    from gaitpredict.sim.rollout import Rollout

    cfg = load_config(run_dir)
    scen = cfg.scenario
    rollout = Rollout.load(run_dir / "best_rollout.npz")
    reference = E.load_reference(scen.reference)
    model = skeleton.load_model(scen.sim.model, scen.sim.condition.body())
    data = mujoco.MjData(model)
    ids = [i for i in range(model.ngeom) if int(model.geom_type[i]) in GEOM_TYPES]
    stride = max(int(round(1.0 / (FPS * rollout.dt_s))), 1)
    phases = rollout.start_phase + rollout.time_s / rollout.period_s
    ref_qpos = skeleton.qpos_from_coordinates(reference.targets(phases))
    ref_qpos[:, 2] += 1.0  # beside the prediction, not through it

    def track(qpos: np.ndarray) -> np.ndarray:
        rows = []
        for q in qpos[::stride]:
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            rows.append(np.concatenate([data.geom_xpos[ids], data.geom_xmat[ids]], axis=1))
        return np.array(rows)  # (nframe x ngeom x 12)

    pred, ref = track(rollout.qpos), track(ref_qpos)
    geoms = [{"name": mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) or f"geom{i}",
              "type": GEOM_TYPES[int(model.geom_type[i])], "size": model.geom_size[i].round(5).tolist(),
              "rgba": model.geom_rgba[i].round(3).tolist()} for i in ids]
    up = -np.asarray(model.opt.gravity, float)
    return {"fps": FPS, "frames": int(pred.shape[0]), "up": (up / np.linalg.norm(up)).tolist(), "geoms": geoms,
            "forward": [1.0, 0.0, 0.0], "tracks": {"prediction": _f32(pred), "reference": _f32(ref)},
            "failure": rollout.failure or None}


def _plots(run_dir: Path) -> dict:
    import csv

    from gaitpredict.model import skeleton
    from gaitpredict.predict import compensation
    from gaitpredict.predict import evaluate as E
    from gaitpredict.predict.run import load_config
    from gaitpredict.report.html import measured_grf, realism_rows
    from gaitpredict.sim import realism
    from gaitpredict.sim.rollout import Rollout

    cfg = load_config(run_dir)
    scen = cfg.scenario
    rollout = Rollout.load(run_dir / "best_rollout.npz")
    pred = read_json(run_dir / "prediction.json")
    reference = E.load_reference(scen.reference)
    scale = np.array([1.0 if n in C.TRANSLATIONS else 180.0 / np.pi for n in C.COORDINATES])
    bounds = rollout.cycle_bounds()
    k = min(FIGURE_CYCLE, len(bounds) - 1)
    best = compensation.cycle_coordinates(rollout, k) if k >= 0 else None
    robust = []
    if (run_dir / "robustness_cycles.npz").is_file():
        with np.load(run_dir / "robustness_cycles.npz", allow_pickle=False) as z:
            robust = [c * scale for c in z["cycles"] if np.isfinite(c).all()]
    ref_cycle = compensation.reference_cycle(reference) * scale
    coords = {}
    for j, name in enumerate(C.COORDINATES):
        coords[name] = {"unit": "m" if name in C.TRANSLATIONS else "deg",
                        "reference": ref_cycle[:, j].round(4).tolist(),
                        "prediction": None if best is None else (best[:, j] * scale[j]).round(4).tolist(),
                        "robustness": [c[:, j].round(3).tolist() for c in robust[:100]]}
    # the GRF of the Figure-1 cycle; of the whole walk when it fell before completing one
    a, b = bounds[k] if k >= 0 else (0, rollout.steps - 1)
    model = skeleton.load_model(scen.sim.model, scen.sim.condition.body())
    g = rollout.grf_vertical_n[a:b + 1] / realism.body_weight_n(model)
    s, grid = np.linspace(0, 1, g.shape[0]), np.linspace(0, 1, 101)
    measured = measured_grf() if k >= 0 else None
    grf = {"right": np.interp(grid, s, g[:, 0]).round(4).tolist(), "left": np.interp(grid, s, g[:, 1]).round(4).tolist(),
           "measured": None if measured is None else np.interp(grid, np.linspace(0, 1, measured.shape[1]),
                                                             np.nanmean(measured, axis=0)).round(4).tolist(),
           "over": f"% of gait cycle {k + 1}" if k >= 0 else
           f"% of the walk ({rollout.steps * rollout.dt_s:.2f} s, no cycle completed)"}
    with open(run_dir / "generations.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    convergence = [[int(r["generation"]), float(r["best_objective"]), float(r["gen_median"]), float(r["success_rate"])]
                   for r in rows]
    rob = read_json(run_dir / "robustness.json") if (run_dir / "robustness.json").is_file() else None
    return {"cycle": k + 1, "coordinates": coords, "modified": [c.name for c in scen.space.coordinates],
            "limits": {n: [v for v in lim if np.isfinite(v)] for n, lim in scen.sim.condition.limits_deg().items()},
            "grf": grf, "convergence": convergence, "realism": realism_rows(pred.get("realism") or {}),
            "human_like": (pred.get("realism") or {}).get("human_like"),
            "summary": {k2: pred.get(k2) for k2 in ("scenario", "title", "objective", "terms", "generations", "evaluations",
                                                     "search_wall_s", "cycles_completed", "cycles_target", "success",
                                                     "failure", "constraints_met", "parameters")},
            "constraints": [{"description": c["description"], "mean": c["mean_scored"], "violation": c["violation"]}
                            for c in pred.get("constraints", [])],
            "robustness": None if rob is None else {k2: rob[k2] for k2 in ("n", "walked", "constraints_held", "cycles",
                                                                            "jitter")},
            "seeds": seeds_band(run_dir)}


def seeds_band(run_dir: Path) -> dict | None:
    """When ``run_dir`` is a seed of a several-seeds run: its consensus, as the plots draw it (the
    seeds, the one shown, and per coordinate the mean of the seeds' mean scored cycles and their
    spread at each percent of the cycle, in the plots' units); else None."""
    parent = Path(run_dir).parent
    if not (parent / SEEDS_FILE).is_file() or not (parent / CONSENSUS_FILE).is_file():
        return None
    listing = read_listing(parent)
    if Path(run_dir).name not in listing["dirs"]:
        return None
    c = read_json(parent / CONSENSUS_FILE)
    to_view = {"cm": 0.01, "deg": 1.0}
    return {"seeds": listing["seeds"], "walked": c["walked"], "prediction_seed": c["prediction_seed"],
            "coordinates": {r["coordinate"]: {"mean": [v * to_view[r["unit"]] for v in r["mean_cycle"]],
                                              "spread": [v * to_view[r["unit"]] for v in r["spread_band"]],
                                              "small": r["small"]} for r in c["coordinates"]}}
