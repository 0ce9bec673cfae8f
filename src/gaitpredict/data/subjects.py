"""Subjects: whose body is simulated and which gait cycles it tracks, resolved by name.

``built-in`` is the C0 subject of Falisse et al. (2019): ``model/subject1.json`` and the library in
``curves/library/``. Any other name is a directory in the data cache written by
``gaitpredict subject add`` (``data.subject_build``)::

    <cache>/subjects/NAME/subject.json        provenance (files and sha256), cycles, fit errors, notes
                          figures.json        segment figures read from the .osim (``model.osim``)
                          model.xml           the MuJoCo skeleton written from them
                          library/C0-k.npz    the fitted cycles (CurveSet), k = 1..n
                          library/grf_vertical_bw.npz   measured right-foot vertical GRF per cycle (BW)
                          policy.npz          the subject's own policy (``train --subject``), when trained
                          policy.json         its provenance: the run, samples, git hash, start, sha256

Every place that used the built-in skeleton or library asks here (``figures``, ``library``,
``measured_grf_bw``, ``policy_file``): ``ModelConfig.subject`` carries the name through every config.
"""

from __future__ import annotations

import hashlib
import json
import re
import time
from pathlib import Path

import numpy as np

from gaitpredict.errors import NPZ_ERRORS, GaitError, npz_reason

BUILT_IN = "built-in"
#: The built-in subject's figures (``model.skeleton.FIGURES``; named here, not imported: the
#: skeleton asks this module for every other subject's).
BUILT_IN_FIGURES = Path(__file__).parents[1] / "model" / "subject1.json"
#: A subject's name names its directory: a letter or digit, then letters, digits, "_" and "-".
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
#: The subject's own policy (``store_policy``) and its provenance, in its directory.
POLICY_FILE, POLICY_INFO = "policy.npz", "policy.json"
NAME_EXPECTED = "built-in or a name of letters, digits, '_' and '-' (at most 64, starting with a letter or digit)"


#: What every cycle and file entry of a ``subject.json`` holds (``subject show`` prints them).
CYCLE_KEYS = {"name", "stride_time_s", "stride_length_m"}
TRIAL_CYCLE_KEYS = CYCLE_KEYS | {"trial", "start_s", "end_s", "speed_m_s", "measured_grf", "fit_worst_deg", "fit_mean_deg"}
FILE_KEYS = {"role", "path", "sha256"}
#: What every body of a subject's figures holds (``skeleton.build_mjcf`` reads them).
BODY_KEYS = {"mass", "mass_center", "inertia_xx_yy_zz", "location_in_parent", "coordinates", "rotation_axes"}


def valid_name(name: str) -> bool:
    return isinstance(name, str) and (name == BUILT_IN or NAME_PATTERN.fullmatch(name) is not None)


def check_name(name: str) -> str:
    """``name`` if it can name a subject (no path separators, no ``..``), else a one-line GaitError."""
    if not valid_name(name):
        raise GaitError(f"subject name {name!r}: expected {NAME_EXPECTED}")
    return name


def root_dir(root: Path | None = None) -> Path:
    """Where subjects live: ``$GAITPREDICT_SUBJECTS`` if set (a data cache shared read-only, say),
    else ``<data cache>/subjects``."""
    import os

    from gaitpredict.data.registry import cache_dir

    if root is None and os.environ.get("GAITPREDICT_SUBJECTS"):
        return Path(os.environ["GAITPREDICT_SUBJECTS"])
    return (root or cache_dir()) / "subjects"


def subject_dir(name: str, *, root: Path | None = None) -> Path:
    if check_name(name) == BUILT_IN:
        raise GaitError("the built-in subject has no directory in the data cache")
    return root_dir(root) / name


def names(*, root: Path | None = None) -> list[str]:
    """The subjects in the data cache (directories holding a subject.json), sorted."""
    d = root_dir(root)
    if not d.is_dir():
        return []
    return sorted(p.name for p in d.iterdir() if valid_name(p.name) and (p / "subject.json").is_file())


def _existing(name: str, root: Path | None) -> Path:
    d = subject_dir(name, root=root)
    if not (d / "subject.json").is_file():
        have = names(root=root)
        raise GaitError(f"subject {name!r}: not in the data cache ({d}); add it with: gaitpredict subject add "
                        f"{name} --model MODEL.osim --trials TRIAL.mot (subjects there: {', '.join(have) or 'none'})")
    return d


def _json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise GaitError(f"{path}: cannot read ({getattr(exc, 'strerror', None) or exc})") from None
    except json.JSONDecodeError as exc:
        raise GaitError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    if not isinstance(data, dict):
        raise GaitError(f"{path}: expected a JSON object")
    return data


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _cycle_entry(c) -> bool:
    """A cycle of a ``subject.json``: its keys, numbers where numbers are printed."""
    keys = TRIAL_CYCLE_KEYS if isinstance(c, dict) and "trial" in c else CYCLE_KEYS
    return (isinstance(c, dict) and keys <= c.keys()
            and all(_number(c[k]) for k in keys - {"name", "trial", "measured_grf"}))


def info(name: str, *, root: Path | None = None) -> dict:
    """The subject's ``subject.json`` (provenance, cycles, fit errors, notes)."""
    if check_name(name) == BUILT_IN:
        from gaitpredict.curves.curveset import default_library

        return {"name": BUILT_IN, "model": "subject1 (Falisse et al. 2019), model/subject1.json",
                "cycles": [{"name": c.name, "stride_time_s": c.stride_time_s, "stride_length_m": c.stride_length_m}
                           for c in default_library()], "notes": []}
    path = _existing(name, root) / "subject.json"
    rec = _json(path)
    cycles = rec.get("cycles")
    if (not isinstance(rec.get("name"), str) or not isinstance(cycles, list) or not isinstance(rec.get("files", []), list)
            or not _number(rec.get("total_mass_kg", 0)) or not all(_cycle_entry(c) for c in cycles)
            or not all(isinstance(f, dict) and FILE_KEYS <= f.keys() for f in rec.get("files", []))):
        raise GaitError(f"{path}: expected a subject record (name, files, cycles with {', '.join(sorted(CYCLE_KEYS))}; "
                        "gaitpredict subject add)")
    return rec


def figures(name: str = BUILT_IN, *, root: Path | None = None) -> dict:
    """The subject's segment figures (``skeleton.build_mjcf``'s input)."""
    if check_name(name) == BUILT_IN:
        return json.loads(BUILT_IN_FIGURES.read_text())
    path = _existing(name, root) / "figures.json"
    fig = _json(path)
    if not isinstance(fig.get("bodies"), dict) or not isinstance(fig.get("contacts"), dict):
        raise GaitError(f"{path}: expected segment figures with 'bodies' and 'contacts' (gaitpredict model build)")
    from gaitpredict.model.joints import ARM_BODIES, LEG_BODIES

    bad = [b for b in LEG_BODIES + ARM_BODIES
           if not isinstance(fig["bodies"].get(b), dict) or not BODY_KEYS <= fig["bodies"][b].keys()]
    if bad:
        raise GaitError(f"{path}: body {bad[0]}: missing, or without {', '.join(sorted(BODY_KEYS))} "
                        "(gaitpredict model build writes the figures)")
    return fig


def library(name: str = BUILT_IN, *, root: Path | None = None) -> list:
    """The subject's cycle library: CurveSets ``C0-1`` .. ``C0-n``, in order."""
    from gaitpredict import coordinates as C
    from gaitpredict.curves.curveset import CurveSet, default_library

    if check_name(name) == BUILT_IN:
        return default_library()
    lib = _existing(name, root) / "library"
    files = sorted(lib.glob("C0-*.npz"), key=lambda p: int(p.stem.split("-")[1]) if p.stem.split("-")[1].isdigit() else 0)
    if not files:
        raise GaitError(f"{lib}: no cycles (C0-1.npz, ...); add the subject again with gaitpredict subject add")
    sets = [CurveSet.load(f) for f in files]
    for f, s in zip(files, sets):
        if s.coordinate_names != C.COORDINATES:
            raise GaitError(f"{f}: its coordinates do not match the skeleton's")
    return sets


def measured_grf_file(name: str = BUILT_IN, *, root: Path | None = None) -> Path:
    if check_name(name) == BUILT_IN:
        from gaitpredict.curves.curveset import LIBRARY_DIR

        return LIBRARY_DIR / "grf_vertical_bw.npz"
    return _existing(name, root) / "library" / "grf_vertical_bw.npz"


def measured_grf_bw(name: str = BUILT_IN, *, root: Path | None = None) -> np.ndarray | None:
    """Measured right-foot vertical GRF of the subject's cycles, (k x samples) body weights over
    each cycle from right heel strike; None when the subject has none."""
    path = measured_grf_file(name, root=root)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            g = np.asarray(z["grf"], dtype=float)
    except NPZ_ERRORS as exc:
        raise GaitError(f"{path}: cannot read the measured GRF ({npz_reason(exc)})") from None
    if g.ndim != 2 or g.shape[0] == 0 or not np.all(np.isfinite(g)):
        raise GaitError(f"{path}: expected a (cycles x samples) array of finite forces, found shape {g.shape}")
    return g


def resolve_reference(ref: str, name: str = BUILT_IN):
    """A library cycle of the subject by name (``C0-1`` ..), or a CurveSet .npz path."""
    from gaitpredict.curves.curveset import CurveSet

    if ref.endswith(".npz"):
        return CurveSet.load(ref)
    lib = library(name)
    for c in lib:
        if c.name == ref:
            return c
    who = "" if name == BUILT_IN else f" of subject {name}"
    raise GaitError(f"reference {ref!r}: not a library cycle{who} ({lib[0].name}..{lib[-1].name}) nor a CurveSet .npz")


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def policy_file(name: str = BUILT_IN, *, root: Path | None = None) -> Path | None:
    """The subject's own policy (``policy.npz`` in its directory), None when it has none (the
    built-in subject's is the shipped one)."""
    if check_name(name) == BUILT_IN:
        return None
    path = _existing(name, root) / POLICY_FILE
    return path if path.is_file() else None


def policy_info(name: str = BUILT_IN, *, root: Path | None = None) -> dict | None:
    """The subject's own policy: its provenance (``policy.json``) with ``file`` (the .npz) and
    ``matches`` (whether the provenance's sha256 is the file's: false when the store was cut off
    between its two files, or either was replaced by hand); None when it has none."""
    path = policy_file(name, root=root)
    if path is None:
        return None
    try:  # the policy is usable without its provenance
        rec = _json(path.with_name(POLICY_INFO))
    except GaitError:
        rec = {}
    try:
        matches = rec.get("sha256") == file_sha256(path)
    except OSError as exc:
        raise GaitError(f"{path}: cannot read ({exc.strerror or exc})") from None
    return rec | {"file": str(path), "matches": matches}


def store_policy(name: str, policy, *, run_dir: str | Path, root: Path | None = None) -> Path:
    """Keep ``policy`` (a ``NumpyPolicy``: a training run's at the end of its budget) as subject
    ``name``'s own: ``policy.npz`` in its directory, then ``policy.json`` beside it (the run
    directory, samples, seed, git hash, what it started from, the file's sha256), each written
    atomically; the previous policy, if any, is replaced. Returns the .npz's path."""
    from gaitpredict.rundir import write_json

    if check_name(name) == BUILT_IN:
        raise GaitError("the built-in subject's policy is the shipped one (python -m gaitpredict.policy.ship RUN)")
    d = _existing(name, root)
    path = d / POLICY_FILE
    policy.save(path)
    meta = policy.meta
    record = {"subject": name, "run_dir": str(Path(run_dir).resolve()), "samples": meta.get("samples"),
              "trained_on": meta.get("trained_on"), "seed": meta.get("seed"), "init_from": meta.get("init_from"),
              "wall_s": meta.get("wall_s"), "git": meta.get("git"), "stored": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
              "sha256": file_sha256(path)}
    write_json(d / POLICY_INFO, record)
    return path


def describe_policy(info: dict) -> str:
    """One line of a stored policy's provenance (``policy_info``)."""
    if not info.get("matches"):
        return f"{info['file']} (its provenance, {POLICY_INFO}, does not describe this file)"
    samples = info.get("samples")
    n = f"{samples:,}" if isinstance(samples, int) else "?"
    return (f"{info['file']} ({n} samples from run {info.get('run_dir', '?')}, started from "
            f"{info.get('init_from') or 'scratch'}, git {str(info.get('git', '?'))[:10]})")
