"""Commands on subjects: add one from an OpenSim model and its trials, list them, show one."""

from __future__ import annotations

from gaitpredict.cli.common import count, print_table


def cmd_subject_add(args) -> int:
    from gaitpredict.curves.fit import FitConfig
    from gaitpredict.data import subject_build

    fit = FitConfig() if args.fit_evaluations is None else FitConfig(max_evaluations=args.fit_evaluations)
    record = subject_build.add(args.name, args.model, args.trials, grf=args.grf or (), loads=args.loads,
                               replace_existing=args.replace, fit_cfg=fit, workers=args.workers,
                               progress=lambda text: print(text, flush=True))
    print(f"subject {record['name']}: model {record['model']}, {record['total_mass_kg']:.2f} kg "
          f"({record['mujoco_mass_kg']:.2f} kg in MuJoCo), {len(record['cycles'])} cycle(s)")
    for note in record["notes"]:
        print(f"note: {note}")
    from gaitpredict.data import subjects

    print(f"stored: {subjects.subject_dir(args.name)}")
    return 0


def cmd_subject_list(args) -> int:
    from gaitpredict.data import subjects

    built_in = subjects.figures(subjects.BUILT_IN)["total_mass_kg"]
    rows = [{"name": subjects.BUILT_IN, "model": "subject1 (Falisse et al. 2019)", "mass_kg": f"{built_in:.2f}",
             "cycles": len(subjects.library(subjects.BUILT_IN)), "policy": "shipped", "where": "built in"}]
    for name in subjects.names():
        rec = subjects.info(name)
        own = subjects.policy_info(name)
        policy = "shipped" if own is None else "own"
        if own is not None and own["matches"] and isinstance(own.get("samples"), int):
            policy = f"own ({own['samples']:,} samples)"
        rows.append({"name": name, "model": rec.get("model", "?"), "mass_kg": f"{rec.get('total_mass_kg', 0):.2f}",
                     "cycles": len(rec.get("cycles", [])), "policy": policy, "where": str(subjects.subject_dir(name))})
    print_table(rows)
    return 0


def cmd_subject_show(args) -> int:
    from gaitpredict.data import subjects

    rec = subjects.info(args.name)
    if args.name != subjects.BUILT_IN:
        print(f"subject {rec['name']}: model {rec.get('model')}, {rec.get('total_mass_kg', 0):.2f} kg, "
              f"added {rec.get('created', '?')}")
        for f in rec.get("files", []):
            print(f"  {f['role']:6s} {f['path']}  sha256 {f['sha256'][:16]}...")
        print(f"policy: {_policy_line(args.name)}")
    rows = []
    for c in rec["cycles"]:
        row = {"cycle": c["name"], "stride_time_s": f"{c['stride_time_s']:.3f}", "stride_m": f"{c['stride_length_m']:.3f}"}
        if "trial" in c:
            row |= {"trial": c["trial"], "from_s": f"{c['start_s']:.3f}", "to_s": f"{c['end_s']:.3f}",
                    "speed_m_s": f"{c['speed_m_s']:.3f}", "measured_grf": "yes" if c["measured_grf"] else "no",
                    "fit_worst_deg": f"{c['fit_worst_deg']:.4f}", "fit_mean_deg": f"{c['fit_mean_deg']:.5f}"}
        rows.append(row)
    print_table(rows)
    for note in rec.get("notes", []):
        print(f"note: {note}")
    if args.plot:
        import numpy as np

        from gaitpredict.report.plots import plot_cycles

        lib = subjects.library(args.name)
        phase = np.arange(100) / 100
        cycles = [_as_cycle(cs, phase) for cs in lib]
        print(f"plot: {plot_cycles(cycles, args.plot, title=f'{args.name}: {len(cycles)} fitted gait cycles')}")
    return 0


def _policy_line(name: str) -> str:
    """The subject's own policy and where it came from, or that it has none (``subject show``)."""
    from gaitpredict.data import subjects
    from gaitpredict.errors import GaitError
    from gaitpredict.predict.evaluate import load_policy

    own = subjects.policy_info(name)
    if own is None:
        return f"none of its own (gaitpredict train --subject {name} stores one): the shipped policy"
    try:
        load_policy(own["file"])
    except GaitError as exc:
        return f"unusable: {exc}"
    return f"own, {subjects.describe_policy(own)}"


def _as_cycle(curves, phase):
    """A CurveSet sampled as a GaitCycle (what ``plot_cycles`` draws)."""
    import numpy as np

    from gaitpredict import coordinates as C
    from gaitpredict.data.artefacts import ClipInfo, GaitCycle

    q, _ = curves.evaluate(phase)
    q[:, C.index("pelvis_tx")] -= curves.stride_length_m * phase
    info = ClipInfo(source=curves.name, subject="", trial=curves.name, coordinate_names=C.COORDINATES,
                    units=tuple("m" if n in C.TRANSLATIONS else "rad" for n in C.COORDINATES),
                    stride_time_s=curves.stride_time_s)
    return GaitCycle(info=info, values=q, stride_time_s=curves.stride_time_s, stride_length_m=curves.stride_length_m,
                     closure_mismatch=np.zeros(len(C.COORDINATES)))


def add_commands(sub) -> None:
    s = sub.add_parser("subject", help="subjects: add one from an OpenSim model and its trials, list, show")
    sp = s.add_subparsers(dest="subject_cmd", required=True)
    a = sp.add_parser("add", help="build a subject: skeleton, cycles cut at right heel strikes, fitted curves")
    a.add_argument("name", help="the subject's name (letters, digits, '_' and '-')")
    a.add_argument("--model", required=True, metavar="MODEL.osim", help="the subject's scaled OpenSim model")
    a.add_argument("--trials", required=True, nargs="+", metavar="TRIAL", help="walking trials (.mot/.sto/.csv) "
                   "from inverse kinematics with this model")
    a.add_argument("--grf", nargs="+", default=None, metavar="GRF.mot",
                   help="ground reaction forces, one file per trial in the same order (heel strikes and measured GRF)")
    a.add_argument("--loads", default=None, metavar="LOADS.xml",
                   help="ExternalLoads .xml naming each force's foot (default: from the column names or the "
                   "centre of pressure)")
    a.add_argument("--replace", action="store_true", help="build an existing subject again")
    a.add_argument("--workers", type=count(1), default=None, help="processes for the curve fit (default: all cores)")
    a.add_argument("--fit-evaluations", type=count(1), default=None,
                   help="CMA-ES evaluations per curve (default: the fit's 1500)")
    a.set_defaults(func=cmd_subject_add)
    sp.add_parser("list", help="the built-in subject and those in the data cache").set_defaults(func=cmd_subject_list)
    sh = sp.add_parser("show", help="a subject's provenance, its own policy, cycles, fit errors and notes")
    sh.add_argument("name")
    sh.add_argument("--plot", default=None, metavar="PNG", help="write a PNG of its fitted cycles per coordinate (deg)")
    sh.set_defaults(func=cmd_subject_show)


def subject_arg(p) -> None:
    """``--subject NAME`` on a command (``data.subjects``)."""
    p.add_argument("--subject", default="built-in", metavar="NAME",
                   help="whose body and cycles: built-in (default) or a subject added with gaitpredict subject add")

