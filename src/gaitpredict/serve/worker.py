"""One prediction job, in its own process: ``python -m gaitpredict.serve.worker RUN_DIR [--resume]``.

The server starts one of these per job (cancel = kill its process group; a killed job resumes
through the search's own resume). It reads ``serve.json`` (what the page asked), runs the search
(warm-started when ``serve.json`` names a source run), finishes the prediction, runs robustness
when asked, and records its stage in ``job.json``. The HTML report is written by the server when it
is first downloaded (``views.report``), so the page shows the result without waiting for it. Progress is read from the
run directory by the server, never sent by this process.
"""

from __future__ import annotations

import sys
import time
import traceback
from pathlib import Path

from gaitpredict.errors import GaitError
from gaitpredict.rundir import read_json, write_json


def _stage(run_dir: Path, stage: str, state: str = "running", **extra) -> None:
    write_json(run_dir / "job.json", {"state": state, "stage": stage, "time": time.time(), **extra})


def config_of(spec: dict):
    """The scenario and ``PredictConfig`` of a job's ``serve.json`` (``scenario_file``: the copy of the
    scenario file in the run directory)."""
    from gaitpredict.scenarios import files as S
    from gaitpredict.scenarios.schema import compile_scenario

    scenario, _ = S.load(spec["scenario_file"], list(spec.get("edits", [])))
    return scenario, compile_scenario(scenario)


def run_job(run_dir: Path, *, resume: bool = False) -> dict:
    from gaitpredict.parallel.executors import make_executor
    from gaitpredict.predict import run as R
    from gaitpredict.predict import warmstart
    from gaitpredict.rundir import write_text
    from gaitpredict.scenarios import files as S

    run_dir = Path(run_dir)
    spec = read_json(run_dir / "serve.json") | {"scenario_file": str(run_dir / "scenario.toml")}
    resume = resume and (run_dir / "state.npz").is_file()
    if resume:
        cfg = R.load_config(run_dir)
        R.check_problem(run_dir, cfg)
    else:
        scenario, cfg = config_of(spec)
        write_text(run_dir / "scenario_resolved.toml", S.dump(scenario))
    run = R.PredictionRun(cfg, run_dir)
    warm = None
    if not resume and spec.get("warm_from"):
        source = run_dir.parent / spec["warm_from"]
        warm = warmstart.from_run(source, run.space.labels(), run.lo, run.hi, sigma_max=cfg.sigma0)
    _stage(run_dir, "search")
    ex = make_executor(cfg.executor, workers=int(spec.get("workers", 0)) or cfg.workers, address=cfg.ray_address)
    try:
        st = run.search(ex, resume=resume, progress=False, warm_start=warm)
        warmstart.save_final(run_dir, st.es, st.best_x, run.space.labels(), run.lo, run.hi)
        _stage(run_dir, "finish")
        pred = run.finish(st)
        n = int(spec.get("robustness_n", 0))
        if n > 0:
            from gaitpredict.predict.robustness import robustness

            _stage(run_dir, "robustness")
            robustness(run_dir, ex, n=n, jitter=cfg.robust_jitter)
    finally:
        ex.close()
    _stage(run_dir, "done", "finished", objective=pred["objective"])  # the report is written when first asked for
    return pred


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    run_dir = Path(argv[0])
    try:
        run_job(run_dir, resume="--resume" in argv)
    except GaitError as exc:
        _stage(run_dir, "error", "failed", error=str(exc))
        return 2
    except Exception as exc:  # recorded for the page in one line; the detail goes to the job's log
        traceback.print_exc()
        _stage(run_dir, "error", "failed", error=f"{type(exc).__name__}: {str(exc).splitlines()[0][:300] if str(exc) else ''}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
