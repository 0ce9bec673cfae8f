"""Rajagopal-family models through ``gaitpredict model build``: the pin knee's error on real models.

For each model: its sha256, where it came from, the build time, the notes, the total mass of the
.osim against the skeleton's (figures and compiled MuJoCo model), and per coupled knee the fitted
pin's error as ``model build`` measures it (its own evaluation of the model's SpatialTransform)
and, when the ``opensim`` package is installed, the same error measured against OpenSim's own
kinematics of the model (tibia origin and ankle centre in the femur frame, every 5 deg), which
checks the reader's transform. Writes benchmarks/results/rajagopal_knee.json. Run:

    .venv/bin/python benchmarks/rajagopal_knee.py Rajagopal2016.osim --source URL [MORE.osim --source URL ...]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

OUT = Path(__file__).parent / "results" / "rajagopal_knee.json"


def against_opensim(path: Path, figures: dict) -> dict:
    """Per coupled knee: the pin in the figures against OpenSim's kinematics of the model: largest
    distance (mm) of the tibia origin and ankle centre over 0-75 deg and the coordinate's range,
    every 5 deg."""
    import opensim

    model = opensim.Model(str(path))
    state = model.initSystem()
    coords = model.getCoordinateSet()
    out = {}
    for joint, pin in figures["knee_pins"].items():
        side = joint[-1]
        tibia, talus = figures["bodies"][f"tibia_{side}"], figures["bodies"][f"talus_{side}"]
        axis = np.array(tibia["rotation_axes"][0]["axis"])  # gait2392's sign: negative in flexion
        sign = figures["coordinate_map"][pin["coordinate"]][1]
        centre, offset = np.array(pin["centre_in_femur_m"]), np.array(pin["tibia_origin_from_centre_m"])
        ankle = np.array(talus["location_in_parent"]) - offset  # in the model's tibia frame
        femur, tib, tal = (model.getBodySet().get(f"{b}_{side}") for b in ("femur", "tibia", "talus"))
        rows = []
        for deg in np.arange(pin["model_range_deg"][0], pin["model_range_deg"][1] + 1e-9, 5.0):
            q = math.radians(float(deg))
            coords.get(pin["coordinate"]).setValue(state, q, False)  # the tibia and talus do not hang on the patella
            model.realizePosition(state)
            o = tib.findStationLocationInAnotherFrame(state, opensim.Vec3(0, 0, 0), femur)
            a = tal.findStationLocationInAnotherFrame(state, opensim.Vec3(0, 0, 0), femur)
            o, a = (np.array([v.get(i) for i in range(3)]) for v in (o, a))
            R = Rotation.from_rotvec(axis * sign * q).as_matrix()
            rows.append((deg, np.linalg.norm(centre + R @ offset - o), np.linalg.norm(centre + R @ (offset + ankle) - a)))
        rows = np.array(rows)
        walk = rows[rows[:, 0] <= 75.0 + 1e-9]
        parts = ((1, "tibia_origin"), (2, "ankle_centre"))
        out[joint] = {f"{name}_{part}_max_mm": 1000 * float(r[:, k].max())
                      for name, r in (("walking", walk), ("model_range", rows)) for k, part in parts}
    return out


def measure(path: Path, source: str | None) -> dict:
    from gaitpredict.model import osim

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = osim.build(path, Path(tmp) / "out")
        build_s = time.perf_counter() - t0
        figures = json.loads(Path(summary["figures"]).read_text())
    rec = {"model": summary["model"], "file": path.name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
           "source": source, "build_s": round(build_s, 3), "total_mass_kg": summary["total_mass_kg"],
           "skeleton_mass_kg": float(sum(b["mass"] for b in figures["bodies"].values())),
           "mujoco_mass_kg": summary["mujoco_mass_kg"], "nv": summary["nv"], "nu": summary["nu"],
           "knee_pins": summary["knee_pins"], "notes": summary["notes"]}
    try:
        rec["pin_against_opensim"] = against_opensim(path, figures)
    except ImportError:
        rec["pin_against_opensim"] = "opensim not installed"
    return rec


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("models", nargs="+", type=Path, metavar="MODEL.osim")
    ap.add_argument("--source", action="append", default=[], metavar="URL", help="where each model came from, in order")
    ap.add_argument("--licence", default=None, help="the models' licence, as their source states it")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_intermixed_args()
    sources = args.source + [None] * (len(args.models) - len(args.source))
    results = []
    for path, source in zip(args.models, sources):
        rec = measure(path, source)
        w = rec["knee_pins"].get("walker_knee_r", {}).get("walking", {})
        print(f"{rec['model']}: built in {rec['build_s']:.2f} s, {rec['total_mass_kg']:.3f} kg (.osim) / "
              f"{rec['skeleton_mass_kg']:.3f} kg (skeleton); right knee pin over walking: tibia origin "
              f"{w.get('tibia_origin_max_mm', float('nan')):.2f} mm max, ankle centre "
              f"{w.get('ankle_centre_max_mm', float('nan')):.2f} mm max", flush=True)
        results.append(rec)
    import mujoco

    out = {"what": "Rajagopal-family models through gaitpredict model build: the pin knee's error (mm) against "
                   "the model's coupled knee, the patella's mass, the masses",
           "licence": args.licence, "python": platform.python_version(), "mujoco": mujoco.__version__,
           "machine": platform.machine(), "models": results}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
