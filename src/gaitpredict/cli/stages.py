"""The stages on one walk: simulate a cycle, train the correction policy, walk-test policies."""

from __future__ import annotations

import json
from pathlib import Path

from gaitpredict.cli.common import count, library_cycle, number, policy_arg, print_table
from gaitpredict.cli.subject import subject_arg
from gaitpredict.errors import GaitError


def cmd_simulate(args) -> int:
    from gaitpredict import config as config_util
    from gaitpredict.sim import realism as R
    from gaitpredict.sim.config import SimConfig
    from gaitpredict.sim.simulator import Simulator

    cfg = config_util.override(SimConfig(), [f"model.subject={args.subject}"] + args.set)
    curves = library_cycle(args.cycle, cfg.model.subject)
    policy, used = policy_arg(args.policy, cfg.model.subject)
    if args.out:  # before the simulation, not after it
        from gaitpredict.rundir import check_writable

        if Path(args.out).exists() and not Path(args.out).is_dir():
            raise GaitError(f"--out {args.out}: exists and is not a directory; expected an output folder")
        check_writable(args.out)
    sim = Simulator(cfg)
    r = sim.run(curves, start_phase=args.phase, cycles=args.cycles, policy=policy)
    realism = R.summary(r, curves, threshold_n=cfg.contact_threshold_n, model=sim.model, subject=cfg.model.subject)
    summary = {"subject": cfg.model.subject, "cycle": curves.name, "policy": used} | r.summary() | {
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
    from gaitpredict.data.subjects import BUILT_IN, store_policy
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
        if args.subject not in ("built-in", cfg.env.sim.model.subject) or args.init is not None:
            raise GaitError(f"--resume continues the run's own subject ({cfg.env.sim.model.subject}) and start; "
                            "--subject and --init start a new run")
    else:
        cfg = PPOConfig(clips=args.clips or _all_cycles(args.subject), seed=args.seed)
        init = [] if args.init is None else [f"init_from={args.init}", *FINE_TUNE]
        cfg = config_util.override(cfg, [f"env.sim.model.subject={args.subject}"] + init + steps + args.set)
        who = "" if args.subject == "built-in" else f"{args.subject}-"
        run_dir = Path(args.run_dir or f"runs/train-{who}{cfg.clips}-seed{cfg.seed}")
        if (run_dir / "checkpoint.pt").exists() or (run_dir / "run.json").exists():
            raise GaitError(f"{run_dir}: already holds a run; use --resume {run_dir} or another --run-dir")
    print(f"run directory: {run_dir}")
    policy = Trainer(cfg, run_dir).train(resume=bool(args.resume))  # returns only at the end of its budget
    print(f"policy: {run_dir / 'policy.npz'}")
    subject = cfg.env.sim.model.subject
    if subject != BUILT_IN:
        try:
            stored = store_policy(subject, policy, run_dir=run_dir)
        except GaitError as exc:
            raise GaitError(f"{exc}; the trained policy is kept in {run_dir / 'policy.npz'}") from None
        print(f"stored as subject {subject}'s own policy: {stored} (policy 'subject': the default of evaluate-policy "
              "and predict)")
    return 0


#: ``train --init``: fine-tuning a walking policy, as the shipped policy's own later stages were
#: (docs/subjects.md): a lower learning rate, the action noise of a trained policy, the body and
#: reference variation of the general controller, and a budget of about 20 minutes on 2 cores.
FINE_TUNE = ("learning_rate=0.0001", "log_std_init=-1.8", "log_std_final=-2.0", "env.variation_share=0.5",
             "total_steps=4000000", "checkpoint_every_s=60")


def _all_cycles(subject: str) -> str:
    """Every cycle of a subject's library ("1-8" for the built-in one: its training set)."""
    from gaitpredict.data.subjects import BUILT_IN, library

    return "1-8" if subject == BUILT_IN else f"1-{len(library(subject))}"


def _realism_columns(real: dict) -> dict:
    """The realism measures of one walk as table columns (worst cycle)."""
    w = real.get("worst", {})
    ds = w.get("double_support_pct", [float("nan")] * 2)
    cols = {"flight %": w.get("flight_pct"), "double support %": f"{ds[0]:.1f}-{ds[1]:.1f}",
            "GRF p95 BW": w.get("grf_p95_bw"), "GRF r corr": w.get("grf_corr_r"),
            "onsets r/l": f"{w.get('onsets_r', 0):.0f}/{w.get('onsets_l', 0):.0f}",
            "of them breaks r/l": f"{w.get('breaks_r', 0):.0f}/{w.get('breaks_l', 0):.0f}",
            "joint RMS deg": w.get("joint_rms_mean_deg")}
    return {k: (round(v, 2) if isinstance(v, float) else v) for k, v in cols.items()}


def cmd_evaluate_policy(args) -> int:
    from gaitpredict import config as config_util
    from gaitpredict.policy.evaluation import evaluate_policy
    from gaitpredict.sim.config import SimConfig

    tables = {}
    cfg = config_util.override(SimConfig(), [f"model.subject={args.subject}"])
    for spec in args.policy:
        policy, _ = policy_arg(spec, cfg.model.subject)
        tables[spec] = evaluate_policy(policy, cycles=args.cycles, knee_brace_deg=args.brace, cfg=cfg)
        tables[spec]["samples"] = policy.meta.get("samples") if policy is not None else 0
    if args.json:
        print(json.dumps(tables[args.policy[0]] if len(tables) == 1 else tables, indent=1))
        return 0
    if len(tables) == 1:
        table = tables[args.policy[0]]
        print_table([{k: v for k, v in row.items() if k not in ("failure_time_s", "realism")}
                      | _realism_columns(row["realism"]) for row in table["rows"]])
        print(f"training cycles walked {args.cycles} cycles: {table['train_success']}/{table['train_total']}; "
              f"held out: {table['heldout_success']}/{table['heldout_total']}; "
              f"human-like walks (every limit of sim.realism.LIMITS): {table['human_like']}/{len(table['rows'])}")
        return 0
    # several policies: the success matrix (cycles walked per C0 cycle)
    print_table([{"policy": spec, "samples": t["samples"],
                   **{r["cycle"]: f"{r['cycles_walked']}{'' if r['success'] else ' (' + r['failure'] + ')'}"
                      for r in t["rows"]},
                   "train": f"{t['train_success']}/{t['train_total']}",
                   "held out": f"{t['heldout_success']}/{t['heldout_total']}"} for spec, t in tables.items()])
    return 0


def add_commands(sub) -> None:
    s = sub.add_parser("simulate", help="simulate a built-in C0 cycle, open loop or with a policy")
    s.add_argument("--cycle", type=int, default=1, help="1-based C0 cycle (1..11)")
    s.add_argument("--cycles", type=count(1), default=15)
    s.add_argument("--phase", type=number(0.0, 1.0, high_open=True), default=0.0, help="start phase in [0, 1)")
    s.add_argument("--policy", default=None, help="'subject' (the subject's own policy, stored by train --subject, "
                   "else the shipped one), 'shipped' or a policy .npz (default: open loop)")
    s.add_argument("--json", action="store_true")
    s.add_argument("--video", default=None, help="render an mp4 offscreen")
    s.add_argument("--out", default=None, metavar="DIR",
                   help="write OpenSim files (kinematics .mot, GRF .mot + ExternalLoads .xml), the rollout and its realism")
    s.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="edit SimConfig")
    subject_arg(s)
    s.set_defaults(func=cmd_simulate)

    t = sub.add_parser("train", help="PPO training of the correction policy")
    t.add_argument("--clips", default=None, help="1-based cycles, e.g. 1-8 or 3 (default: 1-8 of the built-in "
                   "subject, every cycle of another)")
    t.add_argument("--init", default=None, metavar="shipped|POLICY",
                   help="start from the shipped policy, a policy .npz or a run's checkpoint.pt (fine-tuning)")
    subject_arg(t)
    t.add_argument("--steps", type=count(1), default=None, help="total policy steps")
    t.add_argument("--seed", type=count(0), default=1)
    t.add_argument("--resume", default=None, metavar="RUN")
    t.add_argument("--run-dir", default=None)
    t.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="edit PPOConfig")
    t.set_defaults(func=cmd_train)

    e = sub.add_parser("evaluate-policy", help="walk test of policies on all 11 C0 cycles")
    e.add_argument("policy", nargs="*", default=["subject"],
                   help="'subject' (default: the subject's own policy, stored by train --subject, else the shipped "
                   "one), 'shipped' or a policy .npz; several: their success matrix")
    e.add_argument("--cycles", type=count(1), default=15)
    e.add_argument("--brace", type=number(0.0, 120.0, low_open=True, high_open=True), default=None, metavar="DEG",
                   help="brace the right knee at DEG flexion and clip each reference's knee there")
    e.add_argument("--json", action="store_true")
    subject_arg(e)
    e.set_defaults(func=cmd_evaluate_policy)
