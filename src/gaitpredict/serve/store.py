"""The app's store is the runs folder: one run directory per prediction, nothing else kept.

A run started from the app has ``serve.json`` (what was asked: the scenario, the edits, the warm
start's source) beside the prediction's own files; its worker writes ``job.json`` (stage, state,
error). A several-seeds run (``gaitpredict predict --seeds N`` into the folder) is one run of the
list once its consensus is written: it shows the seed its consensus chose, with the seeds' spread.
Uploaded scenario files live in ``<runs>/_scenarios/``. Every name that arrives in a request
(a run id, a file name, a scenario name) is checked against a pattern before it touches a path, and
the path is resolved and checked to lie inside the folder it belongs to.
"""

from __future__ import annotations

import csv
import json
import re
import secrets
import time
from pathlib import Path

from gaitpredict.errors import GaitError
from gaitpredict.predict.seeds import CONSENSUS_FILE, SEEDS_FILE, read_listing
from gaitpredict.rundir import read_json, write_json, write_text

RUN_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,99}")
UPLOAD_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}\.toml")
UPLOAD_DIR = "_scenarios"
#: The largest scenario file an upload may be (bytes); the built-in ones are 2-3 KB.
MAX_UPLOAD_BYTES = 64 * 1024
#: The files of a run that can be downloaded.
DOWNLOADS = ("prediction.mot", "prediction_grf.mot", "prediction_grf.xml", "prediction.csv", "reference.mot",
             "report.html", "prediction.json", "robustness.json", "scenario_resolved.toml")


class Store:
    """The runs folder ``root``."""

    def __init__(self, root: Path):
        self.root = Path(root).resolve()
        self.root.mkdir(parents=True, exist_ok=True)
        (self.root / UPLOAD_DIR).mkdir(exist_ok=True)

    # names from requests ---------------------------------------------------------------------
    def run_dir(self, run_id: str, *, exists: bool = True) -> Path:
        """The directory of run ``run_id``; a GaitError for a malformed id or (``exists``) an unknown run."""
        if not isinstance(run_id, str) or not RUN_ID.fullmatch(run_id):
            raise GaitError(f"run id {str(run_id)[:40]!r}: expected letters, digits, '_' and '-'")
        path = (self.root / run_id).resolve()
        if path.parent != self.root:
            raise GaitError(f"run id {run_id!r}: not a run of this folder")
        if exists and not any((path / f).is_file() for f in ("config.json", "serve.json", SEEDS_FILE)):
            raise GaitError(f"run {run_id!r}: no such run")
        return path

    def prediction_dir(self, run_id: str) -> Path:
        """Where run ``run_id``'s prediction lies: its own directory or, for a several-seeds run, the
        directory of the seed its consensus chose (one of its listed seeds)."""
        return self._prediction(run_id)[0]

    def _prediction(self, run_id: str) -> tuple[Path, int | None]:
        """``prediction_dir`` and how many seeds the run has (None: a single search)."""
        d = self.run_dir(run_id)
        if not (d / SEEDS_FILE).is_file():
            return d, None
        listing = read_listing(d)
        if not (d / CONSENSUS_FILE).is_file():
            raise GaitError(f"run {run_id}: no consensus of its seeds (yet)")
        chosen = read_json(d / CONSENSUS_FILE).get("prediction_dir")
        if chosen not in listing["dirs"]:
            raise GaitError(f"run {run_id}: {CONSENSUS_FILE}: 'prediction_dir' expected one of {listing['dirs']}, "
                            f"found {str(chosen)[:40]!r}")
        return d / chosen, len(listing["seeds"])

    def download(self, run_id: str, name: str) -> Path:
        if name not in DOWNLOADS:
            raise GaitError(f"{name[:40]!r}: not a file a run offers ({', '.join(DOWNLOADS)})")
        path = self.prediction_dir(run_id) / name
        if not path.is_file():
            raise GaitError(f"run {run_id}: no {name} (yet)")
        return path

    def upload_path(self, name: str) -> Path:
        if not isinstance(name, str) or not UPLOAD_NAME.fullmatch(name):
            raise GaitError(f"file name {str(name)[:40]!r}: expected letters, digits, '_' and '-' ending in .toml")
        return self.root / UPLOAD_DIR / name

    # scenarios -------------------------------------------------------------------------------
    def scenario_spec(self, name: str) -> str:
        """What ``scenarios.files.load`` is given for a scenario the page names: a built-in name or
        ``upload:FILE.toml`` (a file in the uploads folder)."""
        from gaitpredict.scenarios import files as S

        if isinstance(name, str) and name.startswith("upload:"):
            path = self.upload_path(name.removeprefix("upload:"))
            if not path.is_file():
                raise GaitError(f"{name}: no such uploaded scenario")
            return str(path)
        if name not in S.builtin_names():
            raise GaitError(f"scenario {str(name)[:40]!r}: not a built-in scenario ({', '.join(S.builtin_names())})")
        return name

    def scenarios(self) -> list[dict]:
        from gaitpredict.scenarios import files as S

        out = [{"id": n, "title": S.parse(S.source_of(n)[1], n).title, "uploaded": False} for n in S.builtin_names()]
        for p in sorted((self.root / UPLOAD_DIR).glob("*.toml")):
            try:
                out.append({"id": f"upload:{p.name}", "title": S.parse(p.read_text(), p.name).title, "uploaded": True})
            except (GaitError, OSError):
                continue
        return out

    def save_upload(self, name: str, data: bytes) -> str:
        """Check an uploaded scenario file with the strict reader and keep it; returns its scenario id."""
        from gaitpredict.predict.evaluate import SUBJECT_POLICY, load_policy, load_reference
        from gaitpredict.scenarios import files as S
        from gaitpredict.scenarios.schema import compile_scenario

        path = self.upload_path(name)
        if len(data) > MAX_UPLOAD_BYTES:
            raise GaitError(f"{name}: {len(data)} bytes; a scenario file may have at most {MAX_UPLOAD_BYTES}")
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError:
            raise GaitError(f"{name}: not UTF-8 text") from None
        scenario = S.parse(text, name)
        # An uploaded file may not point the server at files on its disk.
        if (scenario.reference.endswith(".npz") or "/" in scenario.reference
                or scenario.policy not in ("shipped", SUBJECT_POLICY)):
            raise GaitError(f"{name}: an uploaded scenario uses a library cycle (C0-1..C0-11) and the shipped policy "
                            "or the subject's own (policy 'shipped' or 'subject')")
        try:
            compile_scenario(scenario)
            load_reference(scenario.reference)
            load_policy(scenario.policy, scenario.subject)
        except GaitError as exc:
            raise GaitError(f"{name}: {exc}") from None
        write_text(path, text)
        return f"upload:{name}"

    # runs ------------------------------------------------------------------------------------
    def new_run_id(self, family: str) -> str:
        return f"{family[:60]}-{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(2)}"

    def runs(self) -> list[dict]:
        """Every prediction run in the folder, newest first."""
        out = []
        for p in self.root.iterdir():
            if p.is_dir() and RUN_ID.fullmatch(p.name) and any((p / f).is_file() for f in ("serve.json", "prediction.json",
                                                                                        CONSENSUS_FILE)):
                try:
                    out.append(self.summary(p.name))
                except (GaitError, OSError, ValueError, KeyError):
                    continue
        return sorted(out, key=lambda r: r["created"], reverse=True)

    def summary(self, run_id: str) -> dict:
        d, seeds = self._prediction(run_id)
        spec = read_json(d / "serve.json") if (d / "serve.json").is_file() else {}
        job = read_json(d / "job.json") if (d / "job.json").is_file() else {}
        pred = read_json(d / "prediction.json") if (d / "prediction.json").is_file() else None
        state = job.get("state") or ("finished" if pred else "unknown")
        if spec.get("cancelled") and state not in ("finished", "failed"):
            state = "cancelled"
        return {"id": run_id, "subject": spec.get("subject", "built-in"),
                "scenario": spec.get("scenario", pred.get("scenario") if pred else "?"),
                "family": spec.get("family", pred.get("scenario") if pred else "?"), "edits": spec.get("edits", []),
                "warm_from": spec.get("warm_from"), "created": spec.get("created", (d / "config.json").stat().st_mtime
                                                                         if (d / "config.json").is_file() else 0.0),
                "state": state, "stage": job.get("stage"), "error": job.get("error"),
                "objective": pred["objective"] if pred else None, "generations": pred["generations"] if pred else None,
                "search_wall_s": pred["search_wall_s"] if pred else None, "title": pred.get("title") if pred else None,
                "robustness": (d / "robustness.json").is_file(),
                "seeds": seeds}

    def write_spec(self, run_id: str, spec: dict) -> None:
        write_json(self.run_dir(run_id, exists=False) / "serve.json", spec)

    def spec(self, run_id: str) -> dict:
        return read_json(self.run_dir(run_id) / "serve.json")


def progress(run_dir: Path) -> dict:
    """How far a search is: the last row of ``generations.csv`` and the best candidate's terms."""
    out: dict = {"generation": 0}
    path = Path(run_dir) / "generations.csv"
    if path.is_file():
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        if rows:
            last = rows[-1]
            out = {"generation": int(last["generation"]), "evaluations": int(last["evaluations"]),
                   "best_objective": float(last["best_objective"]), "gen_best": float(last["gen_best"]),
                   "success_rate": float(last["success_rate"]), "wall_s": float(last["wall_s"]),
                   "history": [[int(r["generation"]), float(r["best_objective"]), float(r["success_rate"])] for r in rows]}
    state = Path(run_dir) / "state.npz"
    if state.is_file():
        import numpy as np

        try:
            with np.load(state, allow_pickle=False) as z:
                meta = json.loads(str(z["__meta__"]))
            phases = meta.get("best_summary", {}).get("phases") or [{}]
            out["terms"] = phases[0].get("terms", {})
        except (OSError, ValueError, KeyError):
            pass  # being replaced this instant: the next poll reads it
    return out
