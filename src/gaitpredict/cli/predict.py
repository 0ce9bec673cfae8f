"""Prediction: predict a scenario, re-simulate it from jittered phases, report it; the scenario files."""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

from gaitpredict.cli.common import add_executor_args, count, executor, load_cycles, number, print_table
from gaitpredict.errors import GaitError

#: Most searches one ``predict --seeds N`` runs (each takes minutes; the seeds are listed up front).
MAX_SEEDS = 1000


def _resume_key(item: str) -> str:
    return item.split("=", 1)[0].strip().removeprefix("search.")


def _resume_edits(args, resumable) -> list[str]:
    """``--set`` items of a resumed search: only its stopping rules and where it runs may change."""
    for item in args.set:
        if _resume_key(item) not in resumable:
            raise GaitError(f"--resume with --set {item}: only {', '.join(resumable)} (of [search]) can change "
                            "in a running search; start a new run for anything else")
    return [item.strip().removeprefix("search.") for item in args.set]


def cmd_predict(args) -> int:
    from gaitpredict import config as config_util
    from gaitpredict.predict import run as R
    from gaitpredict.predict import seeds as SD
    from gaitpredict.predict.evaluate import load_policy, load_reference, resolve_policy
    from gaitpredict.rundir import check_writable, write_json
    from gaitpredict.scenarios import files as S
    from gaitpredict.scenarios.schema import compile_scenario

    scenario_files = {}
    if args.resume:
        run_dir = Path(args.resume)
        if args.scenario or args.seeds is not None or args.subject is not None:
            raise GaitError("--resume continues the run's own scenario, subject and seeds; --scenario, --subject and "
                            "--seeds start a new run")
        edits = _resume_edits(args, R.RESUMABLE)
        if (run_dir / SD.SEEDS_FILE).is_file():  # a multi-seed run: every seed's search
            listing = SD.read_listing(run_dir)
            dirs = SD.seed_dirs(run_dir, listing["seeds"])
            started = [d for d in dirs if (d / "config.json").is_file()]
            if not started:
                raise GaitError(f"{run_dir}: no seed's search began; start a new run")
            base = config_util.override(R.load_config(started[0]), edits)  # a seed that never began gets its config
            runs = [(d, config_util.override(R.load_config(d), edits) if d in started else dataclasses.replace(base, seed=s))
                    for d, s in zip(dirs, listing["seeds"])]
        else:
            runs = [(run_dir, config_util.override(R.load_config(run_dir), edits))]
        for d, cfg in runs:
            if (d / "config.json").is_file():
                R.check_problem(d, cfg)
    else:
        edits = ([f"search.{k}={v}" for k, v in R.FULL.items()] if args.full else []) + list(args.set)
        edits += [f"subject={args.subject}"] if args.subject is not None else []
        if args.seeds is not None:  # several searches that should agree: the recipe, where nothing else is said
            added = SD.recipe_edits(S.source_of(args.scenario or S.DEFAULT)[1], edits)
            if added:
                print(f"note: --seeds sets {' '.join(added)} (the several-seeds recipe, docs/prediction.md; "
                      "--set any of them to change it)", file=sys.stderr)
            edits = added + edits
        scenario, text = S.load(args.scenario or S.DEFAULT, edits)
        cfg = compile_scenario(scenario)
        note = resolve_policy(scenario.policy, scenario.subject)[1]
        if note:
            print(f"note: {note}", file=sys.stderr)
        scenario_files = {"scenario.toml": text, "scenario_resolved.toml": S.dump(scenario)}
        run_dir = Path(args.run_dir or time.strftime(f"runs/{scenario.name}-%Y%m%d-%H%M%S"))
        if any((run_dir / f).exists() for f in ("state.npz", "state.pkl", "config.json", SD.SEEDS_FILE)):
            raise GaitError(f"{run_dir}: already holds a run; use --resume {run_dir}")
        if args.seeds is None:
            runs = [(run_dir, cfg)]
        else:
            seeds = [cfg.seed + k for k in range(args.seeds)]
            runs = [(d, dataclasses.replace(cfg, seed=s)) for d, s in zip(SD.seed_dirs(run_dir, seeds), seeds)]
            check_writable(run_dir)
            write_json(run_dir / SD.SEEDS_FILE, {"seeds": seeds, "dirs": [d.name for d, _ in runs]})
    cfg = runs[0][1]
    args.executor = args.executor or cfg.executor
    args.workers = cfg.workers if args.workers is None else args.workers
    args.address = cfg.ray_address if args.address is None else args.address
    # bad references and policies (or a policy file changed since the run began) fail here, before any work
    load_reference(cfg.scenario.reference, cfg.scenario.sim.model.subject)
    load_policy(cfg.scenario.policy, cfg.scenario.sim.model.subject, sha256=cfg.scenario.policy_sha256)
    print(f"scenario {cfg.scenario.name}: {cfg.scenario.title}")
    ex = executor(args)
    try:
        for d, cfg_k in runs:
            if len(runs) > 1 and (d / "prediction.json").is_file():
                print(f"{d}: finished")
                continue
            # a seed of a multi-seed run that never began starts now; a lone run resumes from its state or says why not
            resume = bool(args.resume) and (len(runs) == 1 or (d / "state.npz").is_file())
            _predict_one(cfg_k, d, args, ex, resume=resume, scenario_files=scenario_files)
    finally:
        ex.close()
    if len(runs) > 1:
        agreed = SD.consensus(run_dir)
        _print_consensus(agreed)
        if agreed["coordinates"]:
            from gaitpredict.report.plots import plot_consensus

            print(f"consensus figure: {plot_consensus(agreed, run_dir / 'consensus.png')}")
        print(f"results: {run_dir}")
    return 0


def _predict_one(cfg, run_dir: Path, args, ex, *, resume: bool, scenario_files: dict) -> dict:
    """One search in ``run_dir`` (new or resumed), its robustness and report; prints its outcome."""
    from gaitpredict import config as config_util
    from gaitpredict.predict.run import PredictionRun
    from gaitpredict.rundir import check_writable, write_json, write_text

    run = PredictionRun(cfg, run_dir)
    check_writable(run_dir)
    for name, text in scenario_files.items():
        write_text(run_dir / name, text)
    if resume:
        run.load_state()  # a bad or foreign state fails here, before anything is written
        if args.set:
            write_json(run_dir / "config.json", config_util.to_dict(cfg))
    print(f"run directory: {run_dir}  ({run.space.size} parameters, seed {cfg.seed}, executor {args.executor})")
    st = run.search(ex, resume=resume)
    pred = run.finish(st)
    if not args.no_robustness:
        from gaitpredict.predict.robustness import robustness

        print(_robustness_line(robustness(run_dir, ex, n=args.robustness_n, jitter=cfg.robust_jitter)))
    print(f"best objective {pred['objective']:.4f} (re-simulated: {pred['objective_reevaluated']:.4f}); "
          f"cycles walked {pred['cycles_completed']} of {pred['cycles_target']}")
    if pred["secondary_weights"]:
        print("  secondary criterion: " + ("no feasible candidate" if pred["secondary"] is None else f"{pred['secondary']:.4g} ("
              + ", ".join(f"{k} {v:.4g}" for k, v in pred["secondary_terms"].items()) + ")"))
    print(f"  search stopped: {pred['stop']} after {pred['generations']} generations")
    for c in pred["constraints"]:
        if c["mean_scored"] is None:
            print(f"  {c['description']}: not scored (no cycle completed)")
        else:
            print(f"  {c['description']}: {c['mean_scored']:.2f} (mean of the last {pred['scored_cycles']} cycles): "
                  f"{'met' if c['violation'] == 0 else 'NOT met'}")
    if not args.no_report:
        from gaitpredict.report.html import write_report

        print(f"report: {write_report(run_dir)}")
    print(f"results: {run_dir}")
    return pred


def _print_consensus(c: dict) -> None:
    n = len(c["seeds"])
    print(f"consensus of {n} seeds: {c['feasible']} feasible, {c['walked']} walked every cycle; "
          f"the prediction is seed {c['prediction_seed']} ({c['prediction_dir']})")
    small = [r for r in c["coordinates"] if r["small"]]
    print(f"  spread small (at most {100 * 0.25:.0f} % of the predicted change, or 1.5 deg) on {len(small)} of "
          f"{len(c['coordinates'])} coordinates")
    for r in sorted(c["coordinates"], key=lambda r: -r["change"])[:8]:
        print(f"  {r['coordinate']:18s} change {r['change']:6.2f} {r['unit']}, spread {r['spread']:5.2f} {r['unit']}"
              f"{'' if r['small'] else '  (seeds disagree)'}")
    for a in c["agreed"][:8]:
        print(f"  every seed: {a['text']}")
    robust = [s for s in c["seeds"] if s.get("robustness")]
    if robust:
        print("  jittered start phases that walk every cycle and hold every constraint: " + ", ".join(
            f"seed {s['seed']} {s['robustness']['constraints_held']}/{s['robustness']['n']}" for s in robust))


def _robustness_line(rb: dict) -> str:
    return (f"robustness: {rb['walked']}/{rb['n']} walked {rb['cycles']} cycles; every constraint "
            f"({'; '.join(rb['constraints']) or 'none'}) held in {rb['constraints_held']} of them")


def cmd_robustness(args) -> int:
    from gaitpredict.predict.robustness import robustness
    from gaitpredict.predict.run import check_policy, load_config
    from gaitpredict.rundir import check_writable

    cfg = load_config(Path(args.run))  # a bad run fails before any simulation
    check_policy(Path(args.run), cfg)
    args.workers = cfg.workers if args.workers is None else args.workers
    args.address = cfg.ray_address if args.address is None else args.address
    check_writable(Path(args.run))
    ex = executor(args)
    try:
        rb = robustness(Path(args.run), ex, n=args.n, jitter=args.jitter, seed=args.seed)
    finally:
        ex.close()
    print(_robustness_line(rb))
    return 0


def cmd_scenarios_list(args) -> int:
    from gaitpredict.scenarios import files as S

    print_table([{"name": n, "title": S.load(n)[0].title} for n in S.builtin_names()])
    return 0


def cmd_scenarios_show(args) -> int:
    from gaitpredict.scenarios import files as S

    print(S.dump(S.load(args.scenario, args.set)[0]), end="")
    return 0


def cmd_scenarios_new(args) -> int:
    from gaitpredict.rundir import write_text
    from gaitpredict.scenarios import files as S
    from gaitpredict.scenarios.schema import NAME

    if not NAME.ok(args.name):
        raise GaitError(f"scenario name {args.name!r}: expected {NAME.expected}")
    out = Path(args.out or f"{args.name}.toml")
    if out.suffix != ".toml":
        raise GaitError(f"{out}: a scenario file's name ends in .toml")
    if out.exists():
        raise GaitError(f"{out}: already exists; nothing was written")
    write_text(out, S.copy_text(args.source, args.name))
    print(f"{out}: a copy of {args.source} to edit (every key documented in docs/scenarios.md); run it with "
          f"gaitpredict predict --scenario {out}")
    return 0


def cmd_report(args) -> int:
    from gaitpredict.predict.compensation import gait_cycle_samples
    from gaitpredict.report.html import write_report

    c1 = [gait_cycle_samples(c) for f in args.c1 for c in load_cycles(f)]
    print(write_report(Path(args.run), video=not args.no_video, c1_cycles=c1))
    return 0


def add_commands(sub) -> None:
    p = sub.add_parser("predict", help="predict the gait of a scenario (CMA-ES over the reference curves)")
    p.add_argument("--scenario", default=None, metavar="NAME|FILE.toml",
                   help="a built-in scenario (gaitpredict scenarios list) or a scenario file; default knee_brace")
    p.add_argument("--full", action="store_true", help="paper-scale search (longer, with IPOP restarts)")
    p.add_argument("--seeds", type=count(2, MAX_SEEDS), default=None, metavar="N",
                   help="N independent searches (seeds s..s+N-1, each in RUN/seed-K) and their consensus, with "
                   "the several-seeds recipe wherever the scenario and --set leave it open")
    p.add_argument("--subject", default=None, metavar="NAME", help="whose body and cycles (default: the scenario's "
                   "subject key, built-in unless it says otherwise); the scenario's reference names a cycle of it")
    p.add_argument("--resume", default=None, metavar="RUN")
    p.add_argument("--run-dir", default=None)
    p.add_argument("--robustness-n", type=count(1), default=100)
    p.add_argument("--no-robustness", action="store_true")
    p.add_argument("--no-report", action="store_true")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="edit the scenario, e.g. --set search.max_minutes=5 --set condition.stops.0.min_deg=-25")
    add_executor_args(p)
    p.set_defaults(func=cmd_predict)

    r = sub.add_parser("robustness", help="re-simulate a prediction from jittered start phases")
    r.add_argument("run")
    r.add_argument("--n", type=count(1), default=100)
    r.add_argument("--jitter", type=number(0.0, 0.5), default=0.02, help="fraction of a cycle, in [0, 0.5]")
    r.add_argument("--seed", type=count(0), default=1)
    add_executor_args(r)
    r.set_defaults(func=cmd_robustness, executor="pool")

    rp = sub.add_parser("report", help="HTML report of a prediction run")
    rp.add_argument("run")
    rp.add_argument("--no-video", action="store_true")
    rp.add_argument("--c1", nargs="*", default=[], metavar="FILE",
                    help="measured trials of the braced condition (.mot/.sto/.csv), drawn in blue")
    rp.set_defaults(func=cmd_report)

    sc = sub.add_parser("scenarios", help="prediction scenarios: list, show, copy to edit").add_subparsers(
        dest="scenarios_cmd", required=True)
    sc.add_parser("list", help="the built-in scenarios").set_defaults(func=cmd_scenarios_list)
    ss = sc.add_parser("show", help="a scenario with every default filled in (TOML)")
    ss.add_argument("scenario", metavar="NAME|FILE.toml")
    ss.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="edit it first")
    ss.set_defaults(func=cmd_scenarios_show)
    sn = sc.add_parser("new", help="write a copy of a scenario to edit")
    sn.add_argument("name")
    sn.add_argument("--from", dest="source", default="knee_brace", metavar="NAME|FILE.toml")
    sn.add_argument("--out", default=None, metavar="FILE.toml", help="default: NAME.toml here")
    sn.set_defaults(func=cmd_scenarios_new)
