"""Commands on data: datasets (list, fetch, import, show), the skeleton (model build), NURBS curves."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from gaitpredict.cli.common import count, load_cycles, print_table
from gaitpredict.errors import GaitError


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


def cmd_data_show(args) -> int:
    from gaitpredict import coordinates as C

    cycles = load_cycles(args.name, model=args.model)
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
    print_table(rows)
    if Path(args.name).suffix:  # a file: say what the reader dropped, flipped, filled or forgave
        notes = list(dict.fromkeys(n for c in cycles for n in c.info.notes))
        for note in notes:
            print(f"note: {note}")
    if args.plot:
        from gaitpredict.report.plots import plot_cycles

        print(f"plot: {plot_cycles(cycles, args.plot, title=f'{args.name}: {len(cycles)} gait cycles')}")
    return 0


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


def cmd_curves_fit(args) -> int:
    from gaitpredict.curves.report import fit_report

    library = None
    if args.name == "falisse2019" and not args.refit:
        from gaitpredict.curves.curveset import default_library

        library = default_library()
    summary = fit_report(load_cycles(args.name), Path(args.report), ks=tuple(args.k_sweep), library=library)
    print_table(summary["table"])
    print(f"report: {args.report}")
    return 0


def cmd_curves_build_library(args) -> int:
    from gaitpredict.curves.curveset import LIBRARY_DIR
    from gaitpredict.curves.fit import build_library, max_abs_error

    out = Path(args.out) if args.out else LIBRARY_DIR
    build_library(load_cycles("falisse2019"), out, progress=lambda c, s: print(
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


def add_commands(sub) -> None:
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
    s.add_argument("--trial", type=count(1), default=None, help="1-based cycle number")
    s.add_argument("--plot", default=None, help="write a PNG of all cycles per coordinate (deg)")
    s.add_argument("--model", default=None, metavar="MODEL.osim",
                   help="the OpenSim model the file was written for: its coordinate names and signs")
    s.set_defaults(func=cmd_data_show)


    m = sub.add_parser("model", help="the subject's skeleton: build it from an OpenSim model").add_subparsers(
        dest="model_cmd", required=True)
    b = m.add_parser("build", help="read an OpenSim model (.osim) into segment figures and a MuJoCo model")
    b.add_argument("model", help="OpenSim model file (.osim), gait2392 or Rajagopal family")
    b.add_argument("--out", default=None, metavar="DIR", help="output folder (default: the model file's stem)")
    b.set_defaults(func=cmd_model_build)

    c = sub.add_parser("curves", help="NURBS curves: fit report, built-in library, presets").add_subparsers(
        dest="curves_cmd", required=True)
    cf = c.add_parser("fit", help="fit every cycle and coordinate; write a report")
    cf.add_argument("name", help="dataset name (falisse2019) or a data file")
    cf.add_argument("--report", required=True, metavar="DIR")
    cf.add_argument("--k-sweep", type=count(4), nargs="*", default=[4, 6, 8, 12, 16, 24])
    cf.add_argument("--refit", action="store_true", help="fit every cycle again instead of measuring the library")
    cf.set_defaults(func=cmd_curves_fit)
    cb = c.add_parser("build-library", help="regenerate the built-in reference library (needs falisse2019)")
    cb.add_argument("--out", default=None)
    cb.set_defaults(func=cmd_curves_build_library)
    c.add_parser("presets", help="modification-space presets and their parameter counts").set_defaults(
        func=cmd_curves_presets)
