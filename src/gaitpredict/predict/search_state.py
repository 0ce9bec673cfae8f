"""A prediction search's state: what continues it after a kill, and its file ``state.npz``.

The state is data, never code (``allow_pickle=False``): every generation's objective values, a
digest of its candidates, its restart and population size, numpy's global generator (which pycma
samples from) and the best candidate, with a JSON record. ``PredictionRun.search`` rebuilds pycma
by replaying the recorded generations (``predict.run``).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import cma
import numpy as np

from gaitpredict.errors import NPZ_ERRORS, GaitError, npz_reason
from gaitpredict.rundir import save_npz


def candidates_digest(xs) -> np.ndarray:
    """16 bytes that identify a generation's candidates, bit for bit."""
    return np.frombuffer(hashlib.blake2b(np.ascontiguousarray(np.asarray(xs, dtype=np.float64)).tobytes(),
                                         digest_size=16).digest(), np.uint8)


@dataclass
class SearchState:
    """Everything needed to continue a search after a kill."""

    es: cma.CMAEvolutionStrategy
    restart: int
    popsize: int
    generation: int
    evaluations: int
    best_x: np.ndarray
    best_objective: float
    best_summary: dict
    wall_s: float
    #: Every generation so far: (restart, population size, digest of the candidates, objectives).
    history: list = field(default_factory=list)
    #: The generation of the best candidate's last real improvement (``PredictionRun.improves``).
    improved_at: int = 0
    #: Why the search stopped (set when it does).
    stop: str = ""
    #: (generation, vector in [0, 1]) of the first feasible candidate: what the paper's search,
    #: which stops there, predicts (the first of its generation, as that search picks it).
    first_feasible: tuple[int, np.ndarray] | None = None


def save_state(path: Path, st: SearchState, problem: str) -> None:
    """The search as arrays and JSON (``allow_pickle=False`` reads it), atomically; ``problem``:
    the hash of the problem it searches."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    h = st.history
    meta = {"format": "gaitpredict-cma-1", "problem": problem, "generation": st.generation,
            "evaluations": st.evaluations, "restart": st.restart, "popsize": st.popsize,
            "best_objective": st.best_objective, "best_summary": st.best_summary, "wall_s": st.wall_s,
            "numpy_rng": [kind, int(pos), int(has_gauss), float(cached)]}
    save_npz(path, compressed=False, __kind__=np.array("SearchState"),
             __meta__=np.array(json.dumps(meta, default=float)), best_x=np.asarray(st.best_x, dtype=np.float64),
             restarts=np.array([r for r, _, _, _ in h], np.int64), popsizes=np.array([p for _, p, _, _ in h], np.int64),
             digests=np.array([d for _, _, d, _ in h], np.uint8).reshape(len(h), 16),
             counts=np.array([len(o) for *_, o in h], np.int64),
             objectives=np.concatenate([np.asarray(o, dtype=np.float64) for *_, o in h]) if h else np.zeros(0),
             numpy_keys=np.asarray(keys, np.uint32))


def load_state(path: Path, problem: str) -> dict:
    """``state.npz`` as a dict (meta fields, arrays, ``history``), checked to search ``problem``; a
    bad file is one line."""
    if not path.is_file():
        old = path.parent / "state.pkl"
        raise GaitError(f"{path.parent}: no state.npz to resume from" + (
            " (state.pkl, from an older version, is not read: pickles can run code)" if old.exists() else ""))
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["__kind__"]) != "SearchState":
                raise GaitError(f"{path}: expected a search state, found {z['__kind__']}")
            meta = json.loads(str(z["__meta__"]))
            arrays = {k: z[k] for k in ("best_x", "restarts", "popsizes", "digests", "counts", "objectives",
                                        "numpy_keys")}
        if meta.get("format") != "gaitpredict-cma-1":
            raise GaitError(f"{path}: format gaitpredict-cma-1 expected, found {meta.get('format')!r}")
        bounds = np.cumsum([0, *arrays["counts"].tolist()])
        objs = arrays["objectives"]
        if bounds[-1] != objs.size or arrays["digests"].shape != (len(arrays["counts"]), 16):
            raise ValueError("per-generation arrays of different lengths")
        meta["history"] = [(int(r), int(p), d, objs[a:b].tolist()) for r, p, d, a, b in zip(
            arrays["restarts"], arrays["popsizes"], arrays["digests"], bounds[:-1], bounds[1:])]
        meta["generation"], meta["best_objective"] = int(meta["generation"]), float(meta["best_objective"])
        meta["wall_s"], meta["evaluations"] = float(meta["wall_s"]), int(meta["evaluations"])
        kind, pos, has_gauss, cached = meta["numpy_rng"]
        meta["numpy_rng"] = (str(kind), arrays["numpy_keys"], int(pos), int(has_gauss), float(cached))
        meta["best_x"] = arrays["best_x"]
    except GaitError:
        raise
    except NPZ_ERRORS as exc:
        raise GaitError(f"{path}: damaged or not a search state ({type(exc).__name__}: {npz_reason(exc)})") from None
    if meta["generation"] != len(meta["history"]):
        raise GaitError(f"{path}: records {len(meta['history'])} generations, says {meta['generation']}")
    if meta.get("problem") != problem:
        raise GaitError(f"{path}: the search state belongs to another problem than config.json describes; "
                        "start a new run")
    return meta
