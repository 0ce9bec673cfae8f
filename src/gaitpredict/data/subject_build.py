"""``gaitpredict subject add``: an OpenSim model and its walking trials become a subject
(``data.subjects``): the skeleton, the trials cut into cycles, closed, fitted and stored.

1. **Skeleton**: ``model.osim.read_figures`` (joints by the bodies they connect), written to MJCF
   and compiled.
2. **Trials**: each read through the model's coordinate map (``readers.read_any``).
3. **Gait events**: right heel strikes from the trial's ground reaction forces when given (the right
   foot's vertical force rising through 20 N after at least 0.15 s unloaded), from the kinematics
   (``preprocess.detect_right_heel_strikes``) beyond the forces' time span or without them.
4. **Treadmill**: in mid-stance (10-30 % of the cycle) a foot on the ground does not move; on a
   treadmill it moves back with the belt. When the right heel, posed by the trial on the skeleton,
   moves faster than ``TREADMILL_M_S`` there, the pelvis is carried with the belt (its mean
   velocity there, reversed, added to the pelvis translation): the trial as it would be over
   ground, so the stride length and the walking speed are the walk's, not about 0.
5. **Cycles**: cut, closed and resampled (``preprocess.cycle_from_segment``); a stride outside
   0.6-2.5 s is dropped with a note; each is ground-aligned on this skeleton
   (``calibrate.ground_aligned``) and fitted (``curves.fit``, 8 control points per coordinate).
6. **Measured GRF**: per cycle covered by the forces, the right foot's vertical force in body
   weights (the model's mass), 100 samples from heel strike.

The subject directory is written next to its final place and renamed into it, so a failed or
interrupted ``add`` leaves no half subject.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.data import subjects
from gaitpredict.errors import GaitError

#: A right heel faster than this in mid-stance (m/s): the trial was walked on a treadmill.
TREADMILL_M_S = 0.3
MID_STANCE = (0.10, 0.30)
STRIDE_S = (0.6, 2.5)
GRAVITY = 9.81


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _coordinates(clip) -> np.ndarray:
    """The clip as skeleton coordinates (n x 29); coordinates it lacks at 0."""
    from gaitpredict.data.preprocess import to_model_names

    cols = to_model_names(clip)
    q = np.zeros((len(clip.time), len(C.COORDINATES)))
    for j, name in enumerate(C.COORDINATES):
        if name in cols:
            q[:, j] = cols[name]
    return q


def heel_velocity_m_s(model, clip, strikes: np.ndarray) -> np.ndarray:
    """Mean horizontal velocity (x, z) m/s of the right heel (calcaneus origin) over mid-stance of
    every stride between ``strikes`` (sample indices), the skeleton posed by the trial."""
    import mujoco

    from gaitpredict.model import skeleton

    data = mujoco.MjData(model)
    qpos = skeleton.qpos_from_coordinates(_coordinates(clip))
    body = model.body("calcn_r").id
    t = clip.time
    vel = []
    for a, b in zip(strikes[:-1], strikes[1:]):
        ends = []
        for frac in MID_STANCE:
            k = int(round(a + frac * (b - a)))
            data.qpos[:] = qpos[k]
            mujoco.mj_kinematics(model, data)
            ends.append((t[k], data.xpos[body][[0, 2]].copy()))
        (t0, p0), (t1, p1) = ends
        if t1 > t0:
            vel.append((p1 - p0) / (t1 - t0))
    return np.mean(vel, axis=0) if vel else np.zeros(2)


def over_ground(clip, model, strikes: np.ndarray):
    """The clip with the pelvis carried with a treadmill's belt (module docstring, step 4), and
    the note saying so; unchanged (note None) over ground."""
    if not {"pelvis_tx", "pelvis_tz"} <= set(clip.info.coordinate_names):
        return clip, None  # cutting the cycle says what is missing
    v = heel_velocity_m_s(model, clip, strikes)
    speed = float(np.linalg.norm(v))
    if speed < TREADMILL_M_S:
        return clip, None
    names = list(clip.info.coordinate_names)
    values = clip.values.copy()
    dt = clip.time - clip.time[0]
    for k, axis in ((0, "pelvis_tx"), (1, "pelvis_tz")):
        values[:, names.index(axis)] -= v[k] * dt
    note = (f"treadmill trial: the right heel moves at {speed:.2f} m/s in mid-stance ({MID_STANCE[0]:.0%}-"
            f"{MID_STANCE[1]:.0%} of the cycle); the pelvis is carried with the belt at that speed")
    return replace(clip, values=values), note


def _strikes(clip, forces, notes: list[str]) -> np.ndarray:
    """Right heel strikes as sample indices of the clip (module docstring, step 3)."""
    from gaitpredict.data.preprocess import detect_right_heel_strikes

    kinematic = clip.time[detect_right_heel_strikes(clip)]
    if forces is None:
        times = kinematic
    else:
        lo, hi = float(forces.time[0]), float(forces.time[-1])
        measured = [s for s in forces.heel_strikes_s("r") if clip.time[0] <= s <= clip.time[-1]]
        outside = [s for s in kinematic if (s < lo or s > hi) and all(abs(s - m) >= STRIDE_S[0] for m in measured)]
        times = np.array(sorted(measured + outside))
        if outside:
            notes.append(f"{Path(clip.info.source).name}: right heel strikes from the ground reaction forces within "
                         f"{lo:.2f}-{hi:.2f} s, from the kinematics at {', '.join(f'{s:.2f}' for s in outside)} s")
    return np.unique([int(np.argmin(np.abs(clip.time - s))) for s in times])


def _cycles(path: Path, cmap, model, figures, forces, notes: list[str]) -> list:
    """Every gait cycle of one trial file (module docstring, steps 2-6), with ``grf_vertical_bw``
    set only where the forces cover the whole cycle."""
    from gaitpredict.data import preprocess, readers

    out = []
    bw = float(figures["total_mass_kg"]) * GRAVITY
    clips = readers.read_any(path, coordinate_map=cmap)
    for clip in clips:
        if clip.info.stride_time_s is not None:  # one time-normalised cycle (Falisse's .mat)
            out.append((preprocess.cycle_from_segment(clip, 0, len(clip.time) - 1), float(clip.time[0]),
                        float(clip.time[-1])))
            continue
        strikes = _strikes(clip, forces, notes)
        if len(strikes) < 2:
            if len(clips) == 1 and preprocess.single_cycle(clip):
                strikes = np.array([0, len(clip.time) - 1])
                notes.append(f"{path.name}: holds a single gait cycle: used whole")
            else:
                raise GaitError(f"{path}: found {len(strikes)} right heel strike(s); need two for a gait cycle")
        clip, note = over_ground(clip, model, strikes)
        if note:
            notes.append(f"{path.name}: {note}")
        if forces is not None:
            grf = np.interp(clip.time, forces.time, forces.vertical_n("r") / bw, left=np.nan, right=np.nan)
            clip = replace(clip, grf_vertical_bw=grf)
        for k, (a, b) in enumerate(zip(strikes[:-1], strikes[1:])):
            period = float(clip.time[b] - clip.time[a])
            label = f"{clip.info.trial}-{k + 1}"
            if not STRIDE_S[0] <= period <= STRIDE_S[1]:
                notes.append(f"{path.name}: stride {label} ({clip.time[a]:.2f}-{clip.time[b]:.2f} s, {period:.2f} s) "
                             f"dropped: outside {STRIDE_S[0]}-{STRIDE_S[1]} s")
                continue
            c = preprocess.cycle_from_segment(clip, int(a), int(b), trial=label)
            if c.grf_vertical_bw.size and not np.all(np.isfinite(c.grf_vertical_bw)):
                c = replace(c, grf_vertical_bw=np.zeros(0))
            out.append((c, float(clip.time[a]), float(clip.time[b])))
    return out


def add(name: str, model_path: str | Path, trials: list[str | Path], *, grf: list[str | Path] = (),
        loads: str | Path | None = None, replace_existing: bool = False, root: Path | None = None,
        fit_cfg=None, workers: int | None = None, progress=None) -> dict:
    """Build subject ``name`` (module docstring) and store it; returns its ``subject.json``.

    ``grf``: one ground reaction force file per trial (in the order of ``trials``) or none;
    ``loads``: the ExternalLoads .xml that names each force's foot (``data.grf``)."""
    import mujoco

    from gaitpredict.curves.fit import FitConfig, max_abs_error
    from gaitpredict.data.grf import read_grf
    from gaitpredict.model import osim, skeleton
    from gaitpredict.model.calibrate import ground_aligned

    if subjects.check_name(name) == subjects.BUILT_IN:
        raise GaitError("subject name 'built-in' is the built-in subject's; choose another name")
    if not trials:
        raise GaitError("expected at least one trial (--trials T1.mot ...)")
    if loads is not None and not grf:
        raise GaitError(f"--loads {loads}: names the feet of the GRF files; expected --grf too (one per trial)")
    if grf and len(grf) != len(trials):
        raise GaitError(f"{len(grf)} GRF file(s) for {len(trials)} trial(s); expected one per trial, in the same order")
    final = subjects.subject_dir(name, root=root)
    if final.exists() and not replace_existing:
        raise GaitError(f"subject {name!r} already exists ({final}); use --replace to build it again")
    say = progress or (lambda text: None)
    model_path, trials = Path(model_path), [Path(t) for t in trials]
    figures = osim.read_figures(model_path)
    text = skeleton.build_mjcf(skeleton.ModelConfig(), figures=figures)
    try:
        model = mujoco.MjModel.from_xml_string(text)
    except ValueError as exc:
        raise GaitError(f"{model_path}: the skeleton written from this model does not compile ({osim.one_line(exc)})") from None
    cmap = osim.coordinate_map(figures)
    notes: list[str] = [f"model: {n}" for n in figures["notes"]]
    found = []
    for k, path in enumerate(trials):
        forces = read_grf(grf[k], loads=loads) if grf else None
        if forces is not None:
            notes += [f"{Path(grf[k]).name}: {n}" for n in forces.notes]
        found += _cycles(path, cmap, model, figures, forces, notes)
    if not found:
        raise GaitError(f"no gait cycle of {STRIDE_S[0]}-{STRIDE_S[1]} s in {', '.join(str(t) for t in trials)}")
    for c, _, _ in found:
        notes += [f"{c.info.trial}: {n}" for n in c.info.notes if not n.startswith("left side")]
    notes = list(dict.fromkeys(notes))
    say(f"{len(found)} gait cycle(s); fitting {len(C.COORDINATES)} curves each")
    cycles = [ground_aligned(c, figures=figures) for c, _, _ in found]
    cfg = fit_cfg or FitConfig()
    sets = _fit_all(cycles, cfg, workers)
    tmp = final.parent / f".{name}.part-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "library").mkdir(parents=True)
    rows = []
    for k, ((c, t0, t1), cyc, s) in enumerate(zip(found, cycles, sets), start=1):
        s = replace(s, name=f"C0-{k}")
        s.save(tmp / "library" / f"C0-{k}.npz")
        err = max_abs_error(s, cyc)
        ang = [j for j, n in enumerate(C.COORDINATES) if n in C.ANGLES]
        rows.append({"name": s.name, "trial": c.info.trial, "start_s": round(t0, 4), "end_s": round(t1, 4),
                     "stride_time_s": round(c.stride_time_s, 4), "stride_length_m": round(c.stride_length_m, 4),
                     "speed_m_s": round(c.speed_m_s, 4), "measured_grf": bool(c.grf_vertical_bw.size),
                     "fit_worst_deg": float(np.degrees(err[ang].max())), "fit_mean_deg": float(np.degrees(err[ang].mean())),
                     "filled_coordinates": list(c.info.filled_coordinates)})
        say(f"{s.name} ({c.info.trial}, {t0:.2f}-{t1:.2f} s): {c.stride_time_s:.3f} s, {c.stride_length_m:.3f} m; "
            f"fit worst {rows[-1]['fit_worst_deg']:.4f} deg, mean {rows[-1]['fit_mean_deg']:.5f} deg")
    with_grf = [(r["name"], c.grf_vertical_bw) for r, (c, _, _) in zip(rows, found) if c.grf_vertical_bw.size]
    if with_grf:
        np.savez_compressed(tmp / "library" / "grf_vertical_bw.npz", grf=np.array([g for _, g in with_grf]),
                            trials=np.array([n for n, _ in with_grf]))
    (tmp / "figures.json").write_text(json.dumps(figures, indent=1) + "\n")
    (tmp / "model.xml").write_text(text + "\n")
    from gaitpredict.provenance import git_hash

    files = [{"role": "model", "path": str(model_path.resolve()), "sha256": _sha256(model_path)}]
    files += [{"role": "trial", "path": str(t.resolve()), "sha256": _sha256(t)} for t in trials]
    files += [{"role": "grf", "path": str(Path(g).resolve()), "sha256": _sha256(Path(g))} for g in grf]
    if loads is not None:
        files.append({"role": "loads", "path": str(Path(loads).resolve()), "sha256": _sha256(Path(loads))})
    record = {"name": name, "model": figures["model_name"], "total_mass_kg": figures["total_mass_kg"],
              "mujoco_mass_kg": float(model.body_mass.sum()), "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
              "git": git_hash(), "files": files, "fit": {"n_control": cfg.n_control, "max_evaluations": cfg.max_evaluations,
                                                          "seed": cfg.seed},
              "cycles": rows, "notes": notes}
    (tmp / "subject.json").write_text(json.dumps(record, indent=1) + "\n")
    old = final.parent / f".{name}.old-{os.getpid()}"
    if final.exists():
        final.rename(old)
    tmp.rename(final)
    shutil.rmtree(old, ignore_errors=True)
    return record


def _fit_all(cycles: list, cfg, workers: int | None) -> list:
    """Fitted CurveSets of the cycles, in a process pool (the fit is CMA-ES per coordinate)."""
    from gaitpredict.curves.fit import _fit_one

    n = min(len(cycles), workers or os.cpu_count() or 1)
    if n <= 1:
        return [_fit_one((c, cfg)) for c in cycles]
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(n) as pool:
        return list(pool.imap(_fit_one, [(c, cfg) for c in cycles]))
