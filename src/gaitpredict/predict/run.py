"""The prediction run: CMA-ES (pycma) over the modification vector, resumable per generation.

Everything lives in the run directory: ``config.json``, ``run.json`` (versions, git hash, the
problem's hash), ``state.npz`` (the search after every generation), ``generations.csv``, pycma's
own files under ``cma/``, and at the end ``prediction.json`` plus the best candidate's curves and
rollout.

The search state is data, never code (``search_state``). CMA-ES is deterministic given its seed
and what it was told, so ``resume`` rebuilds pycma's state by replaying the recorded generations
through ask and tell (no simulation), checks each generation's candidates against their digest,
and continues: a killed run ends where an unbroken one ends.

(About 390 lines: the search loop, its stopping rules and the replay that resumes it are one
mechanism and are kept together; the state file is ``search_state``'s, the run-directory plumbing
``rundir``'s.)
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import cma
import numpy as np

from gaitpredict import config as config_util
from gaitpredict.config import NON_NEGATIVE, at_least, between, checked, one_of, zero_or
from gaitpredict.data.writers import write_csv, write_external_loads, write_grf_mot, write_mot
from gaitpredict.errors import GaitError
from gaitpredict.parallel.executors import SerialExecutor
from gaitpredict.predict import evaluate as E
from gaitpredict.predict import objective as O
from gaitpredict.predict import warmstart
from gaitpredict.predict.search_state import SearchState, candidates_digest, load_state, save_state
from gaitpredict.rundir import (
    CsvLog,
    atomic_path,
    problem_hash,
    progress_bar,
    recorded,
    write_json,
    write_run_info,
)
from gaitpredict.sim import realism


@checked(seed=at_least(0), sigma0=between(0.0, 1.0, low_open=True), popsize=zero_or(at_least(2)),
         max_generations=at_least(1), max_minutes=NON_NEGATIVE, restarts=one_of("none", "ipop", "bipop"),
         max_restarts=NON_NEGATIVE, robust_phases=at_least(1), robust_jitter=between(0.0, 0.5), patience=at_least(1),
         min_improvement=between(0.0, 1.0, high_open=True),
         executor=one_of("serial", "pool", "ray"), workers=NON_NEGATIVE)
@dataclass(frozen=True)
class PredictConfig:
    """The prediction search."""

    scenario: E.ScenarioConfig = field(default_factory=E.ScenarioConfig)
    seed: int = 1
    #: Initial step size in the normalised space (each parameter's bounds map to [0, 1]).
    sigma0: float = 0.15
    #: Population size; 0 = pycma's default 4 + 3 ln(n).
    popsize: int = 0
    max_generations: int = 1000
    #: Wall-clock budget of the search (minutes; 0 = none). The default run stops here, about
    #: 10 minutes on 2 cores; for a bit-reproducible search set max_minutes=0 and max_generations.
    max_minutes: float = 10.0
    #: Stop as soon as the best objective is at or below this (0: walks N cycles and meets the target;
    #: below 0: never, the search runs to its generation or time budget).
    target_objective: float = 0.0
    #: "none", "ipop" (restart with doubled population) or "bipop" (alternate large and small populations).
    restarts: str = "none"
    max_restarts: int = 3
    #: With a secondary criterion: stop once the best feasible candidate's secondary value has not
    #: improved by ``min_improvement`` (relative) in ``patience`` generations (converged).
    patience: int = 20
    min_improvement: float = 0.01
    #: Beyond the paper: score each candidate over this many start phases spread within
    #: +-``robust_jitter`` (fraction of cycle) and take the mean objective. 1 = the paper's single phase.
    robust_phases: int = 1
    robust_jitter: float = 0.02
    executor: str = "pool"
    workers: int = 0
    ray_address: str = ""


FULL = dict(max_minutes=90.0, restarts="ipop", max_restarts=6)
#: The columns of ``generations.csv``, one row per generation.
GENERATIONS = ["generation", "restart", "evaluations", "best_objective", "gen_best", "gen_median", "success_rate",
               "best_failure", "best_constraints", "gen_best_failure_term", "gen_best_constraints", "wall_s",
               "best_secondary"]
#: What ``--resume RUN --set`` may change: when to stop and where to evaluate, never the problem.
RESUMABLE = ("max_generations", "max_minutes", "target_objective", "max_restarts", "patience", "min_improvement",
             "executor", "workers", "ray_address")


def problem_of(cfg: PredictConfig) -> str:
    """The hash of what a prediction searches (its config without ``RESUMABLE``)."""
    return problem_hash(config_util.to_dict(cfg), free=RESUMABLE)


def phase_offsets(cfg: PredictConfig) -> np.ndarray:
    if cfg.robust_phases <= 1:
        return np.zeros(1)
    return np.linspace(-cfg.robust_jitter, cfg.robust_jitter, cfg.robust_phases)



class PredictionRun:
    """One CMA-ES search in ``run_dir``."""

    def __init__(self, cfg: PredictConfig, run_dir: Path):
        self.cfg, self.run_dir = cfg, Path(run_dir)
        self.space = cfg.scenario.space
        self.lo, self.hi = self.space.bounds()
        self.offsets = phase_offsets(cfg)
        #: Whether a secondary criterion ranks the feasible candidates (the search then goes on after
        #: the first feasible one, until it converges or its budget ends).
        self.ranks = cfg.scenario.objective.ranks_feasible
        self.warm = warmstart.load(self.run_dir)  # a warm-started run resumes from the same start

    # vectors ---------------------------------------------------------------------------------
    def to_physical(self, x) -> np.ndarray:
        return self.lo + np.clip(np.asarray(x, dtype=float), 0.0, 1.0) * (self.hi - self.lo)

    def x0(self) -> np.ndarray:
        return (E.start_vector(self.cfg.scenario) - self.lo) / (self.hi - self.lo)

    def _new_es(self, restart: int, popsize: int) -> cma.CMAEvolutionStrategy:
        cfg = self.cfg
        seed = int(np.random.SeedSequence([cfg.seed, restart]).generate_state(1)[0] % (2**31 - 2)) + 1
        (self.run_dir / "cma").mkdir(parents=True, exist_ok=True)
        opts = {"seed": seed, "bounds": [0.0, 1.0], "verbose": -3, "verb_disp": 0, "verb_log": 1,
                "verb_filenameprefix": str(self.run_dir / "cma" / f"restart{restart}_"), "maxiter": 10**9}
        if popsize:
            opts["popsize"] = popsize
        if restart == 0 and self.warm is not None:
            return self.warm.strategy(opts)
        sigma = cfg.sigma0
        if cfg.restarts == "bipop" and restart % 2 == 1:
            # BIPOP's small regime: default population, smaller random step size.
            rng = np.random.default_rng(seed)
            sigma = cfg.sigma0 * 10 ** (-2 * rng.random())
            opts.pop("popsize", None)
        return cma.CMAEvolutionStrategy(self.x0(), sigma, opts)

    # evaluation ------------------------------------------------------------------------------
    def evaluate(self, executor, xs: list[np.ndarray]) -> list[dict]:
        """Score candidates: one task per (candidate, start phase); the means over phases of the
        objective and (on a feasible candidate) the secondary criterion, and the ``fitness`` CMA-ES ranks."""
        tasks = [(self.to_physical(x), float(o)) for x in xs for o in self.offsets]
        out = executor.map(E.evaluate_task, tasks, setup=E.ContextSetup(self.cfg.scenario))
        k = len(self.offsets)
        results = []
        for i in range(len(xs)):
            part = out[i * k:(i + 1) * k]
            objective = float(np.mean([p["objective"] for p in part]))
            second = [p["secondary"] for p in part]
            second = float(np.mean(second)) if objective == 0.0 and None not in second else None
            results.append({"objective": objective, "secondary": second, "phases": part,
                            "fitness": O.fitness(objective, second or 0.0, self.ranks),
                            "success_rate": float(np.mean([p["success"] for p in part]))})
        return results

    def improves(self, new: float, old: float) -> bool:
        """Whether fitness ``new`` is a real improvement on ``old``: any, until a candidate is feasible;
        then the secondary value lower by ``min_improvement`` (relative)."""
        if not self.ranks or old >= 0.0:
            return new < old
        return O.secondary_of(new) < O.secondary_of(old) * (1.0 - self.cfg.min_improvement)

    # persistence -----------------------------------------------------------------------------
    @property
    def state_path(self) -> Path:
        return self.run_dir / "state.npz"

    def save_state(self, st: SearchState) -> None:
        save_state(self.state_path, st, problem_of(self.cfg))

    def load_state(self) -> dict:
        return load_state(self.state_path, problem_of(self.cfg))

    def write_run_info(self) -> None:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        write_json(self.run_dir / "config.json", config_util.to_dict(self.cfg))
        scen = self.cfg.scenario
        write_run_info(self.run_dir, problem_sha256=problem_of(self.cfg), versions={"cma": cma.__version__},
                       parameters=self.space.size, labels=self.space.labels(),
                       policy_file_sha256=E.loaded_policy_sha256(scen.policy, scen.sim.model.subject))

    # the loop --------------------------------------------------------------------------------
    def search(self, executor, *, resume: bool = False, progress: bool = True,
               warm_start: warmstart.WarmStart | None = None) -> SearchState:
        """Run (or with ``resume`` continue) the search; ``warm_start``: begin a new one there (``warmstart``)."""
        cfg = self.cfg
        if warm_start is not None and not resume:
            if warm_start.x0.shape != (self.space.size,):
                raise GaitError(f"warm start of {warm_start.x0.size} parameters for a space of {self.space.size}")
            self.run_dir.mkdir(parents=True, exist_ok=True)
            self.warm = warm_start.save(self.run_dir)
        st = SearchState(self._new_es(0, cfg.popsize) if not resume else None, 0, cfg.popsize, 0, 0, self.x0(),
                         float("inf"), {}, 0.0)
        replay: list = []
        if resume:
            saved = self.load_state()  # checked before anything is written
            replay = saved["history"]
            st.es = self._new_es(0, cfg.popsize)
            st.wall_s = saved["wall_s"]
        else:
            self.write_run_info()
        # a resumed run drops the rows of a generation whose state was not saved
        log = CsvLog(self.run_dir / "generations.csv", GENERATIONS, keep_rows=len(replay) if resume else None)
        bar = progress_bar(progress, initial=len(replay), unit="gen")
        try:
            while True:
                replaying = st.generation < len(replay)
                if not replaying:
                    if st.generation == len(replay) and resume:
                        self._replayed(st, saved)
                        resume = False
                    st.stop = self._stop(st)
                    if st.stop:
                        break
                stop = st.es.stop()
                if replaying:  # restarts as recorded (max_restarts may have changed since)
                    restart, popsize, digest, objs = replay[st.generation]
                    if restart != st.restart:
                        st.restart, st.popsize = restart, popsize
                        st.es = self._new_es(restart, popsize)
                elif stop:
                    if cfg.restarts == "none" or st.restart >= cfg.max_restarts:
                        st.stop = f"CMA-ES converged ({', '.join(stop)})" + ("" if cfg.restarts == "none" else
                                                                             ", no restart left")
                        break
                    st.restart += 1
                    base = st.es.popsize
                    st.popsize = base * 2 if cfg.restarts == "ipop" or st.restart % 2 == 0 else base
                    st.es = self._new_es(st.restart, st.popsize)
                t0 = time.perf_counter()
                xs = st.es.ask()
                if replaying:
                    if not np.array_equal(candidates_digest(xs), digest) or len(objs) != len(xs):
                        raise GaitError(f"{self.state_path}: replaying generation {st.generation + 1} gave other "
                                        "candidates than were evaluated (changed code or libraries?); cannot resume")
                    results = None
                else:
                    results = self.evaluate(executor, xs)
                    objs = [r["fitness"] for r in results]
                st.es.tell(xs, objs)
                st.es.logger.add()
                st.generation += 1
                st.evaluations += len(xs) * len(self.offsets)
                st.history.append((st.restart, st.popsize, candidates_digest(xs), list(objs)))
                if st.first_feasible is None:
                    feasible = [k for k, o in enumerate(objs) if (o < 0.0 if self.ranks else o == 0.0)]
                    if feasible:
                        st.first_feasible = (st.generation, np.asarray(xs[feasible[0]]).copy())
                i = int(np.argmin(objs))
                if objs[i] < st.best_objective:
                    if self.improves(objs[i], st.best_objective):
                        st.improved_at = st.generation
                    st.best_objective, st.best_x = objs[i], np.asarray(xs[i]).copy()
                    st.best_summary = results[i] if results else {}
                if replaying:
                    continue
                st.wall_s += time.perf_counter() - t0
                gb, best = results[i]["phases"][0], st.best_summary["phases"][0]
                success = float(np.mean([r["success_rate"] for r in results]))
                log.append([
                    st.generation, st.restart, st.evaluations, round(st.best_objective, 6), round(objs[i], 6),
                    round(float(np.median(objs)), 6), round(success, 4),
                    round(best["terms"].get("failure", float("nan")), 6), round(self._constraints(best), 4),
                    round(gb["terms"].get("failure", float("nan")), 6), round(self._constraints(gb), 4),
                    round(st.wall_s, 2), "" if st.best_summary.get("secondary") is None else
                    round(st.best_summary["secondary"], 6)])
                self.save_state(st)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(best=f"{st.best_objective:.3f}", success=f"{100 * success:.0f}%", **{
                        k.replace(" ", "_"): "-" if v is None else f"{v:.1f}" for k, v in best["constraints"].items()})
        finally:
            log.close()
            if bar is not None:
                bar.close()
        return st

    def _stop(self, st: SearchState) -> str:
        """Why the search stops before its next generation ("" when it goes on)."""
        cfg = self.cfg
        if st.generation >= cfg.max_generations:
            return f"generation budget ({cfg.max_generations})"
        if cfg.max_minutes and st.wall_s > 60.0 * cfg.max_minutes:
            return f"time budget ({cfg.max_minutes:g} min)"
        if self.ranks:
            if st.best_objective < 0.0 and st.generation - st.improved_at >= cfg.patience:
                return (f"converged: the secondary criterion improved by less than {100 * cfg.min_improvement:g} % "
                        f"in {cfg.patience} generations")
        elif st.best_objective <= cfg.target_objective:
            return "target objective reached"
        return ""

    def _constraints(self, summary: dict) -> float:
        """The summed constraint terms of a candidate's summary (deg or m beyond the limits)."""
        return float(sum(summary["terms"].get(t.key, float("nan")) for t in self.cfg.scenario.objective.constraints))

    def _replayed(self, st: SearchState, saved: dict) -> None:
        """After the replay: the search must stand where it was saved; the best candidate's summary
        and numpy's generator come from the state."""
        if (st.generation, st.evaluations, st.restart) != (saved["generation"], saved["evaluations"], saved["restart"]) \
                or st.best_objective != saved["best_objective"] or not np.array_equal(st.best_x, saved["best_x"]):
            raise GaitError(f"{self.state_path}: the replayed search does not reach the saved state; cannot resume")
        st.best_summary = saved["best_summary"]
        np.random.set_state(saved["numpy_rng"])

    def finish(self, st: SearchState) -> dict:
        """Re-simulate the best candidate here, check it reproduces, save the prediction."""
        vector = self.to_physical(st.best_x)
        again = self.evaluate(SerialExecutor(), [st.best_x])[0]
        reproduced = again["fitness"] == st.best_objective
        scen = self.cfg.scenario
        ctx = E.Context(scen)
        curves = ctx.space.apply(ctx.reference, vector, name="prediction")
        with atomic_path(self.run_dir / "best_curves.npz") as tmp:
            curves.save(tmp)
        rollout = ctx.simulate(vector)
        with atomic_path(self.run_dir / "best_rollout.npz") as tmp:
            rollout.save(tmp)
        coords = rollout.coordinates()
        write_mot(self.run_dir / "prediction.mot", rollout.time_s, coords, name="gaitpredict prediction")
        write_grf_mot(self.run_dir / "prediction_grf.mot", rollout)
        write_external_loads(self.run_dir / "prediction_grf.xml", "prediction_grf.mot")
        write_csv(self.run_dir / "prediction.csv", rollout.time_s, coords)
        ref_q = ctx.reference.targets(rollout.start_phase + rollout.time_s / rollout.period_s)
        write_mot(self.run_dir / "reference.mot", rollout.time_s, ref_q, name=f"gaitpredict reference {ctx.reference.name}")
        objective, final = scen.objective, E.summarise(rollout, ctx, vector)
        best = st.best_summary
        pred = {
            "scenario": scen.name, "title": scen.title, "policy": scen.policy,
            "policy_file_sha256": E.loaded_policy_sha256(scen.policy, scen.sim.model.subject),
            "objective": best.get("objective", st.best_objective), "objective_reevaluated": again["objective"],
            "fitness": st.best_objective, "reproduced": reproduced, "stop": st.stop,
            "secondary": best.get("secondary"), "secondary_reevaluated": again["secondary"],
            "secondary_terms": best["phases"][0].get("secondary_terms", {}),
            "secondary_weights": {t.key: t.weight for t in objective.secondary},
            "first_feasible": None if st.first_feasible is None else {
                "generation": st.first_feasible[0], "vector": self.to_physical(st.first_feasible[1]).tolist()},
            "terms": best["phases"][0]["terms"], "generations": st.generation,
            "evaluations": st.evaluations, "search_wall_s": round(st.wall_s, 1), "restarts": st.restart,
            "parameters": self.space.size, "labels": self.space.labels(), "vector": vector.tolist(),
            "cycles_completed": rollout.cycles_completed, "success": rollout.success,
            "failure": rollout.failure or None, "cycles_target": objective.cycles,
            "scored_cycles": objective.scored_cycles, "constraints_met": final["constraints_met"],
            "constraints": [{"term": t.key, "description": O.describe(t), "violation": final["terms"][t.key],
                             "mean_scored": final["constraints"][t.key],
                             "per_cycle": [round(float(v), 3) for v in O.cycle_measure(
                                 rollout, dict(t.params)["coordinate"], dict(t.params)["measure"])]}
                            for t in objective.constraints],
            "robust_phases": self.cfg.robust_phases,
            "realism": realism.summary(rollout, ctx.reference, threshold_n=scen.sim.contact_threshold_n,
                                       skip=max(rollout.cycles_completed - objective.scored_cycles, 0),
                                       model=ctx.sim.model, subject=scen.sim.model.subject),
        }
        write_json(self.run_dir / "prediction.json", pred)
        if not reproduced:
            raise GaitError(f"{self.run_dir}: best candidate re-simulated to fitness {again['fitness']!r}, "
                            f"stored {st.best_objective!r}: the simulation is not deterministic")
        return pred


def load_config(run_dir: Path) -> PredictConfig:
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise GaitError(f"{run_dir}: not a prediction run (no config.json)")
    data = E.load_json(path)
    try:
        return config_util.from_dict(PredictConfig, data)
    except GaitError as exc:
        raise GaitError(f"{path}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise GaitError(f"{path}: not a prediction config ({exc})") from None


def check_problem(run_dir: Path, cfg: PredictConfig) -> None:
    """A one-line error unless ``cfg`` is the problem the run in ``run_dir`` was started on, with the
    policy weights it was started with (``check_policy``)."""
    if recorded(run_dir) != problem_of(cfg):
        raise GaitError(f"{Path(run_dir) / 'config.json'}: does not describe the problem this run was started on "
                        f"(run.json records another; edited by hand?); nothing was changed")
    check_policy(run_dir, cfg)


def check_policy(run_dir: Path, cfg: PredictConfig) -> None:
    """A one-line error when the policy ``cfg`` names is no longer the file the run was started with
    (the shipped policy of another version). A policy file the config names with its digest is
    checked as it loads; runs recorded before ``run.json`` held the digest are not checked."""
    was = recorded(run_dir, "policy_file_sha256")
    if not was or cfg.scenario.policy_sha256:
        return
    now = E.loaded_policy_sha256(cfg.scenario.policy, cfg.scenario.sim.model.subject)
    if now != was:
        raise GaitError(f"{run_dir}: started with policy '{cfg.scenario.policy}' of sha256 {was[:12]}..., which is now "
                        f"{now[:12] or 'unreadable'}... (another version): continued or re-simulated, the run would mix "
                        "the two policies' results; start a new run")
