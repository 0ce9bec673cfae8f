"""The ``gaitpredict`` command line. Errors print one line and exit non-zero."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from gaitpredict.errors import GaitError


def _print_table(rows: list[dict]) -> None:
    if not rows:
        return
    keys = list(rows[0])
    widths = {k: max(len(k), *(len(str(r[k])) for r in rows)) for k in keys}
    print("  ".join(k.ljust(widths[k]) for k in keys))
    for r in rows:
        print("  ".join(str(r[k]).ljust(widths[k]) for k in keys))


# -- data -------------------------------------------------------------------------------------

def cmd_data_list(args) -> int:
    from gaitpredict.data import registry

    for ds in registry.DATASETS.values():
        print(f"{ds.name}  ({ds.licence})")
        print(f"  cite: {ds.citation}")
        for f in ds.files:
            state = "cached" if registry.is_cached(ds.name, f.name) else "not cached"
            print(f"  {f.name:32s} {state:11s} {registry.cached_path(ds.name, f.name)}")
    return 0


def cmd_data_fetch(args) -> int:
    from gaitpredict.data import registry

    for p in registry.fetch(args.name, base_url=args.base_url):
        print(p)
    return 0


def cmd_data_import(args) -> int:
    from gaitpredict.data import registry

    for p in registry.import_local(args.name, Path(args.path)):
        print(p)
    return 0


def _load_cycles(name: str, *, model: str | None = None):
    """Gait cycles of a registered dataset name, or of a data file (.mot/.sto/.csv/.mat); ``model``:
    the .osim the file was written for (its own coordinate names are mapped through it)."""
    from gaitpredict.data import preprocess, readers, registry

    if name in registry.DATASETS:
        if name == "opensim-gait2392":
            return preprocess.cycles_from_clip(readers.read_storage(registry.path(name, "subject01_walk1_ik.mot")))
        if name != "falisse2019":
            raise GaitError(f"no cycle loader for dataset {name}")
        return preprocess.falisse_cycles()
    cmap = None
    if model:
        from gaitpredict.model import osim

        cmap = osim.coordinate_map(osim.read_figures(model))
    cycles = []
    for clip in readers.read_any(Path(name), coordinate_map=cmap):
        cycles.extend(preprocess.cycles_from_clip(clip))
    return cycles


def cmd_data_show(args) -> int:
    from gaitpredict import coordinates as C

    cycles = _load_cycles(args.name, model=args.model)
    if args.trial is not None:
        if not 1 <= args.trial <= len(cycles):
            raise GaitError(f"--trial {args.trial}: expected 1..{len(cycles)}")
        cycles = [cycles[args.trial - 1]]
    j = C.index("knee_angle_r")
    angles = [i for i, n in enumerate(C.COORDINATES) if n in C.ANGLES]
    rows = [{"trial": c.info.trial, "stride_time_s": f"{c.stride_time_s:.3f}", "stride_m": f"{c.stride_length_m:.3f}",
             "speed_m_s": f"{c.speed_m_s:.3f}", "peak_knee_flexion_r_deg": f"{np.degrees(-c.values[:, j].min()):.1f}",
             "max_closure_gap_deg": f"{np.degrees(np.abs(c.closure_mismatch[angles])).max():.2f}"}
            for c in cycles]
    _print_table(rows)
    if Path(args.name).suffix:  # a file: say what the reader dropped, flipped, filled or forgave
        notes = list(dict.fromkeys(n for c in cycles for n in c.info.notes))
        for note in notes:
            print(f"note: {note}")
    if args.plot:
        from gaitpredict.report.plots import plot_cycles

        print(f"plot: {plot_cycles(cycles, args.plot, title=f'{args.name}: {len(cycles)} gait cycles')}")
    return 0


# -- model ------------------------------------------------------------------------------------

def cmd_model_build(args) -> int:
    from gaitpredict.model import osim

    out = Path(args.out) if args.out else Path(Path(args.model).stem)
    summary = osim.build(args.model, out)
    print(f"model {summary['model']}: {summary['total_mass_kg']:.2f} kg in the .osim, "
          f"{summary['mujoco_mass_kg']:.2f} kg in MuJoCo, {summary['nv']} DOF, {summary['nu']} servos")
    for note in summary["notes"]:
        print(f"note: {note}")
    print(f"figures: {summary['figures']}")
    print(f"mjcf: {summary['mjcf']}")
    return 0


def _add_model_commands(sub) -> None:
    m = sub.add_parser("model", help="the subject's skeleton: build it from an OpenSim model").add_subparsers(
        dest="model_cmd", required=True)
    b = m.add_parser("build", help="read an OpenSim model (.osim) into segment figures and a MuJoCo model")
    b.add_argument("model", help="OpenSim model file (.osim), gait2392 family")
    b.add_argument("--out", default=None, metavar="DIR", help="output folder (default: the model file's stem)")
    b.set_defaults(func=cmd_model_build)


# -- parser -----------------------------------------------------------------------------------

class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line, like every other error."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _count(lo: int):
    """An argparse type: an integer at least ``lo``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, found {text!r}") from None
        if value < lo:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lo}, found {value}")
        return value
    return parse


def _number(lo: float, hi: float, *, low_open: bool = False, high_open: bool = False):
    """An argparse type: a finite number in [lo, hi] (either end open)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, found {text!r}") from None
        inside = (value > lo if low_open else value >= lo) and (value < hi if high_open else value <= hi)
        if not inside:  # NaN is never inside
            span = f"{'(' if low_open else '['}{lo}, {hi}{')' if high_open else ']'}"
            raise argparse.ArgumentTypeError(f"expected a number in {span}, found {text}")
        return value
    return parse


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="gaitpredict", description="Predictive gait simulation.")
    sub = p.add_subparsers(dest="command", required=True)

    data = sub.add_parser("data", help="datasets: list, fetch, import, show").add_subparsers(dest="data_cmd",
                                                                                          required=True)
    data.add_parser("list", help="registered datasets and their cache state").set_defaults(func=cmd_data_list)
    f = data.add_parser("fetch", help="download a dataset into the cache")
    f.add_argument("name")
    f.add_argument("--base-url", default=None, help=argparse.SUPPRESS)
    f.set_defaults(func=cmd_data_fetch)
    i = data.add_parser("import", help="import a local copy of a dataset (a folder of its files)")
    i.add_argument("name")
    i.add_argument("path")
    i.set_defaults(func=cmd_data_import)
    s = data.add_parser("show", help="summary table and plot of a dataset's or a file's gait cycles")
    s.add_argument("name", help="dataset name (falisse2019) or a .mot/.sto/.csv/.mat file")
    s.add_argument("--trial", type=_count(1), default=None, help="1-based cycle number")
    s.add_argument("--plot", default=None, help="write a PNG of all cycles per coordinate (deg)")
    s.add_argument("--model", default=None, metavar="MODEL.osim",
                   help="the OpenSim model the file was written for: its coordinate names and signs")
    s.set_defaults(func=cmd_data_show)

    _add_stage_commands(sub)
    _add_model_commands(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage errors (one line, _Parser) and --help
        return exc.code if isinstance(exc.code, int) else 2
    try:
        return int(args.func(args) or 0)
    except GaitError as exc:
        print(f"gaitpredict: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file the user named, or the disk: one line, not a traceback
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"gaitpredict: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gaitpredict: interrupted", file=sys.stderr)
        return 130



# -- stages -----------------------------------------------------------------------------------

def _policy_arg(spec: str | None):
    from gaitpredict.predict.evaluate import load_policy

    return None if spec in (None, "none") else load_policy(spec)


def _library_cycle(k: int):
    from gaitpredict.curves.curveset import default_library

    lib = default_library()
    if not 1 <= k <= len(lib):
        raise GaitError(f"--cycle {k}: expected 1..{len(lib)}")
    return lib[k - 1]


def cmd_simulate(args) -> int:
    from gaitpredict import config as config_util
    from gaitpredict.sim import realism as R
    from gaitpredict.sim.config import SimConfig
    from gaitpredict.sim.simulator import Simulator

    cfg = config_util.override(SimConfig(), args.set)
    curves = _library_cycle(args.cycle)
    policy = _policy_arg(args.policy)
    sim = Simulator(cfg)
    r = sim.run(curves, start_phase=args.phase, cycles=args.cycles, policy=policy)
    realism = R.summary(r, curves, threshold_n=cfg.contact_threshold_n, model=sim.model)
    summary = {"cycle": curves.name, "policy": args.policy or "none"} | r.summary() | {
        "human_like": realism["human_like"], "realism_worst": realism.get("worst", {})}
    if args.out:
        from gaitpredict.data.writers import write_opensim

        out = Path(args.out)
        files = write_opensim(out, r)
        r.save(out / "rollout.npz")
        (out / "realism.json").write_text(json.dumps(realism, indent=1))
        summary["files"] = {k: str(v) for k, v in files.items()} | {"realism": str(out / "realism.json")}
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        for k, v in summary.items():
            print(f"{k:26s} {v}")
    if args.video:
        from gaitpredict.report.video import render_rollouts

        print(f"video: {render_rollouts([(r, curves.name)], args.video, model_cfg=cfg.model)}")
    return 0


def cmd_train(args) -> int:
    from gaitpredict import config as config_util
    from gaitpredict.policy.ppo import RESUMABLE, PPOConfig, Trainer, problem_hash

    steps = [] if args.steps is None else [f"total_steps={args.steps}"]
    if args.resume:
        run_dir = Path(args.resume)
        info = run_dir / "run.json"
        if not info.is_file():
            raise GaitError(f"{run_dir}: not a training run (no run.json)")
        # --set on resume changes when to stop or how fast to run, recorded in run.json; never the problem
        for item in args.set:
            if item.split("=", 1)[0].strip() not in RESUMABLE:
                raise GaitError(f"--resume with --set {item}: only {', '.join(RESUMABLE)} can change in a "
                                "running training; start a new run (--set init_from=RUN/checkpoint.pt) for anything else")
        from gaitpredict.rundir import read_json

        recorded = read_json(info)
        try:
            cfg = config_util.from_dict(PPOConfig, recorded["config"])
        except (KeyError, TypeError) as exc:
            raise GaitError(f"{info}: not a training run's record ({type(exc).__name__}: {exc})") from None
        except GaitError as exc:
            raise GaitError(f"{info}: {exc}") from None
        if recorded.get("problem_sha256") != problem_hash(cfg):
            raise GaitError(f"{info}: its config no longer matches the problem the run was started on "
                            "(edited by hand?); nothing was changed")
        cfg = config_util.override(cfg, steps + args.set)
    else:
        cfg = PPOConfig(clips=args.clips, seed=args.seed)
        cfg = config_util.override(cfg, steps + args.set)
        run_dir = Path(args.run_dir or f"runs/train-{cfg.clips}-seed{cfg.seed}")
        if (run_dir / "checkpoint.pt").exists() or (run_dir / "run.json").exists():
            raise GaitError(f"{run_dir}: already holds a run; use --resume {run_dir} or another --run-dir")
    print(f"run directory: {run_dir}")
    Trainer(cfg, run_dir).train(resume=bool(args.resume))
    print(f"policy: {run_dir / 'policy.npz'}")
    return 0


def _realism_columns(real: dict) -> dict:
    """The realism measures of one walk as table columns (worst cycle)."""
    w = real.get("worst", {})
    ds = w.get("double_support_pct", [float("nan")] * 2)
    cols = {"flight %": w.get("flight_pct"), "double support %": f"{ds[0]:.1f}-{ds[1]:.1f}",
            "GRF p95 BW": w.get("grf_p95_bw"), "GRF r corr": w.get("grf_corr_r"),
            "onsets r/l": f"{w.get('onsets_r', 0):.0f}/{w.get('onsets_l', 0):.0f}",
            "joint RMS deg": w.get("joint_rms_mean_deg")}
    return {k: (round(v, 2) if isinstance(v, float) else v) for k, v in cols.items()}


def cmd_evaluate_policy(args) -> int:
    from gaitpredict.policy.evaluation import evaluate_policy

    tables = {}
    for spec in args.policy:
        policy = _policy_arg(spec)
        tables[spec] = evaluate_policy(policy, cycles=args.cycles, knee_brace_deg=args.brace)
        tables[spec]["samples"] = policy.meta.get("samples") if policy is not None else 0
    if args.json:
        print(json.dumps(tables[args.policy[0]] if len(tables) == 1 else tables, indent=1))
        return 0
    if len(tables) == 1:
        table = tables[args.policy[0]]
        _print_table([{k: v for k, v in row.items() if k not in ("failure_time_s", "realism")}
                      | _realism_columns(row["realism"]) for row in table["rows"]])
        print(f"training cycles walked {args.cycles} cycles: {table['train_success']}/{table['train_total']}; "
              f"held out: {table['heldout_success']}/{table['heldout_total']}; "
              f"human-like walks (every limit of sim.realism.LIMITS): {table['human_like']}/{len(table['rows'])}")
        return 0
    # several policies: the success matrix (cycles walked per C0 cycle)
    _print_table([{"policy": spec, "samples": t["samples"],
                   **{r["cycle"]: f"{r['cycles_walked']}{'' if r['success'] else ' (' + r['failure'] + ')'}"
                      for r in t["rows"]},
                   "train": f"{t['train_success']}/{t['train_total']}",
                   "held out": f"{t['heldout_success']}/{t['heldout_total']}"} for spec, t in tables.items()])
    return 0


def _executor(args):
    from gaitpredict.parallel.executors import make_executor

    return make_executor(args.executor, workers=args.workers, address=args.address)


def _resume_key(item: str) -> str:
    return item.split("=", 1)[0].strip().removeprefix("search.")


def cmd_predict(args) -> int:
    from gaitpredict import config as config_util
    from gaitpredict.predict import run as R
    from gaitpredict.rundir import check_writable, write_text
    from gaitpredict.scenarios import files as S
    from gaitpredict.scenarios.schema import compile_scenario

    scenario_files = {}
    if args.resume:
        run_dir = Path(args.resume)
        if args.scenario:
            raise GaitError("--resume continues the run's own scenario; --scenario starts a new run")
        # --set on resume extends the stopping rules (e.g. --set search.max_minutes=30), recorded in config.json
        for item in args.set:
            if _resume_key(item) not in R.RESUMABLE:
                raise GaitError(f"--resume with --set {item}: only {', '.join(R.RESUMABLE)} (of [search]) can change "
                                "in a running search; start a new run for anything else")
        cfg = config_util.override(R.load_config(run_dir), [item.strip().removeprefix("search.") for item in args.set])
        R.check_problem(run_dir, cfg)
    else:
        edits = ([f"search.{k}={v}" for k, v in R.FULL.items()] if args.full else []) + list(args.set)
        scenario, text = S.load(args.scenario or S.DEFAULT, edits)
        cfg = compile_scenario(scenario)
        scenario_files = {"scenario.toml": text, "scenario_resolved.toml": S.dump(scenario)}
        run_dir = Path(args.run_dir or time.strftime(f"runs/{scenario.name}-%Y%m%d-%H%M%S"))
        if any((run_dir / f).exists() for f in ("state.npz", "state.pkl", "config.json")):
            raise GaitError(f"{run_dir}: already holds a run; use --resume {run_dir}")
    args.executor = args.executor or cfg.executor
    args.workers = cfg.workers if args.workers is None else args.workers
    args.address = cfg.ray_address if args.address is None else args.address
    from gaitpredict.predict.evaluate import load_policy, load_reference

    load_reference(cfg.scenario.reference)  # bad references and policies fail here, before any work
    load_policy(cfg.scenario.policy)
    run = R.PredictionRun(cfg, run_dir)
    check_writable(run_dir)
    for name, text in scenario_files.items():
        write_text(run_dir / name, text)
    if args.resume:
        run.load_state()  # a bad or foreign state fails here, before anything is written
        if args.set:
            from gaitpredict.rundir import write_json

            write_json(run_dir / "config.json", config_util.to_dict(cfg))
    print(f"scenario {cfg.scenario.name}: {cfg.scenario.title}")
    print(f"run directory: {run_dir}  ({run.space.size} parameters, executor {args.executor})")
    ex = _executor(args)
    try:
        st = run.search(ex, resume=bool(args.resume))
        pred = run.finish(st)
        if not args.no_robustness:
            from gaitpredict.predict.robustness import robustness

            print(_robustness_line(robustness(run_dir, ex, n=args.robustness_n, jitter=cfg.robust_jitter)))
    finally:
        ex.close()
    print(f"best objective {pred['objective']:.4f} (re-simulated: {pred['objective_reevaluated']:.4f}); "
          f"cycles walked {pred['cycles_completed']} of {pred['cycles_target']}")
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
    return 0


def _robustness_line(rb: dict) -> str:
    return (f"robustness: {rb['walked']}/{rb['n']} walked {rb['cycles']} cycles; every constraint "
            f"({'; '.join(rb['constraints']) or 'none'}) held in {rb['constraints_held']} of them")


def cmd_robustness(args) -> int:
    from gaitpredict.predict.robustness import robustness
    from gaitpredict.predict.run import load_config
    from gaitpredict.rundir import check_writable

    cfg = load_config(Path(args.run))  # a bad run fails before any simulation
    args.workers = cfg.workers if args.workers is None else args.workers
    args.address = cfg.ray_address if args.address is None else args.address
    check_writable(Path(args.run))
    ex = _executor(args)
    try:
        rb = robustness(Path(args.run), ex, n=args.n, jitter=args.jitter, seed=args.seed)
    finally:
        ex.close()
    print(_robustness_line(rb))
    return 0


def cmd_scenarios_list(args) -> int:
    from gaitpredict.scenarios import files as S

    _print_table([{"name": n, "title": S.load(n)[0].title} for n in S.builtin_names()])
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

    c1 = [gait_cycle_samples(c) for f in args.c1 for c in _load_cycles(f)]
    print(write_report(Path(args.run), video=not args.no_video, c1_cycles=c1))
    return 0


def cmd_curves_fit(args) -> int:
    from gaitpredict.curves.report import fit_report

    library = None
    if args.name == "falisse2019" and not args.refit:
        from gaitpredict.curves.curveset import default_library

        library = default_library()
    summary = fit_report(_load_cycles(args.name), Path(args.report), ks=tuple(args.k_sweep), library=library)
    _print_table(summary["table"])
    print(f"report: {args.report}")
    return 0


def cmd_curves_build_library(args) -> int:
    from gaitpredict.curves.curveset import LIBRARY_DIR
    from gaitpredict.curves.fit import build_library, max_abs_error

    out = Path(args.out) if args.out else LIBRARY_DIR
    build_library(_load_cycles("falisse2019"), out, progress=lambda c, s: print(
        f"{c.info.trial}: worst error {np.degrees(max_abs_error(s, c)).max():.3f} deg", flush=True))
    print(f"library: {out}")
    return 0


def cmd_curves_presets(args) -> int:
    from gaitpredict.curves.modification import PRESETS

    for name, make in PRESETS.items():
        space = make()
        print(f"{name}: {space.size} parameters ({', '.join(c.name for c in space.coordinates)}); "
              f"with phase shifts: {make(phase_shift=True).size}")
    return 0


def _add_executor_args(p) -> None:
    p.add_argument("--executor", choices=("serial", "pool", "ray"), default=None)
    p.add_argument("--workers", type=_count(0), default=None,
                   help="pool/ray workers (0: all cores; default: the config's workers)")
    p.add_argument("--address", default=None, help="Ray cluster address ('' starts a local instance; "
                   "default: the config's ray_address)")


def _add_stage_commands(sub) -> None:
    s = sub.add_parser("simulate", help="simulate a built-in C0 cycle, open loop or with a policy")
    s.add_argument("--cycle", type=int, default=1, help="1-based C0 cycle (1..11)")
    s.add_argument("--cycles", type=_count(1), default=15)
    s.add_argument("--phase", type=_number(0.0, 1.0, high_open=True), default=0.0, help="start phase in [0, 1)")
    s.add_argument("--policy", default=None, help="'shipped' or a policy .npz (default: open loop)")
    s.add_argument("--json", action="store_true")
    s.add_argument("--video", default=None, help="render an mp4 offscreen")
    s.add_argument("--out", default=None, metavar="DIR",
                   help="write OpenSim files (kinematics .mot, GRF .mot + ExternalLoads .xml), the rollout and its realism")
    s.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="edit SimConfig")
    s.set_defaults(func=cmd_simulate)

    t = sub.add_parser("train", help="PPO training of the correction policy")
    t.add_argument("--clips", default="1-8", help="1-based C0 cycles, e.g. 1-8 or 3")
    t.add_argument("--steps", type=_count(1), default=None, help="total policy steps")
    t.add_argument("--seed", type=_count(0), default=1)
    t.add_argument("--resume", default=None, metavar="RUN")
    t.add_argument("--run-dir", default=None)
    t.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="edit PPOConfig")
    t.set_defaults(func=cmd_train)

    e = sub.add_parser("evaluate-policy", help="walk test of policies on all 11 C0 cycles")
    e.add_argument("policy", nargs="+", help="'shipped' or a policy .npz; several: their success matrix")
    e.add_argument("--cycles", type=_count(1), default=15)
    e.add_argument("--brace", type=_number(0.0, 120.0, low_open=True, high_open=True), default=None, metavar="DEG",
                   help="brace the right knee at DEG flexion and clip each reference's knee there")
    e.add_argument("--json", action="store_true")
    e.set_defaults(func=cmd_evaluate_policy)

    p = sub.add_parser("predict", help="predict the gait of a scenario (CMA-ES over the reference curves)")
    p.add_argument("--scenario", default=None, metavar="NAME|FILE.toml",
                   help="a built-in scenario (gaitpredict scenarios list) or a scenario file; default knee_brace")
    p.add_argument("--full", action="store_true", help="paper-scale search (longer, with IPOP restarts)")
    p.add_argument("--resume", default=None, metavar="RUN")
    p.add_argument("--run-dir", default=None)
    p.add_argument("--robustness-n", type=_count(1), default=100)
    p.add_argument("--no-robustness", action="store_true")
    p.add_argument("--no-report", action="store_true")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="edit the scenario, e.g. --set search.max_minutes=5 --set condition.stops.0.min_deg=-25")
    _add_executor_args(p)
    p.set_defaults(func=cmd_predict)

    r = sub.add_parser("robustness", help="re-simulate a prediction from jittered start phases")
    r.add_argument("run")
    r.add_argument("--n", type=_count(1), default=100)
    r.add_argument("--jitter", type=_number(0.0, 0.5), default=0.02, help="fraction of a cycle, in [0, 0.5]")
    r.add_argument("--seed", type=_count(0), default=1)
    _add_executor_args(r)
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

    c = sub.add_parser("curves", help="NURBS curves: fit report, built-in library, presets").add_subparsers(
        dest="curves_cmd", required=True)
    cf = c.add_parser("fit", help="fit every cycle and coordinate; write a report")
    cf.add_argument("name", help="dataset name (falisse2019) or a data file")
    cf.add_argument("--report", required=True, metavar="DIR")
    cf.add_argument("--k-sweep", type=_count(4), nargs="*", default=[4, 6, 8, 12, 16, 24])
    cf.add_argument("--refit", action="store_true", help="fit every cycle again instead of measuring the library")
    cf.set_defaults(func=cmd_curves_fit)
    cb = c.add_parser("build-library", help="regenerate the built-in reference library (needs falisse2019)")
    cb.add_argument("--out", default=None)
    cb.set_defaults(func=cmd_curves_build_library)
    c.add_parser("presets", help="modification-space presets and their parameter counts").set_defaults(
        func=cmd_curves_presets)


if __name__ == "__main__":
    sys.exit(main())
