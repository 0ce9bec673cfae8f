"""A self-contained HTML report per prediction run: summary, plots, video, compensations.

Images and the GIF are embedded (base64); the WebM video and the .mot/.csv exports sit beside the
HTML file in the run directory. The report reads the run's artefacts only.
"""

from __future__ import annotations

import base64
import html
import json
import zipfile
from pathlib import Path

import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.curves.curveset import CurveSet
from gaitpredict.errors import GaitError
from gaitpredict.model import skeleton
from gaitpredict.predict import compensation
from gaitpredict.predict import evaluate as E
from gaitpredict.predict.run import load_config
from gaitpredict.report import plots
from gaitpredict.rundir import check_writable, write_json, write_text
from gaitpredict.sim import realism
from gaitpredict.sim.rollout import Rollout

SHIPPED_TRAINING_CURVE = Path(__file__).parents[1] / "policy" / "shipped" / "training_curve.png"


def _img(path: Path, alt: str) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode()
    mime = "image/gif" if str(path).endswith(".gif") else "image/png"
    alt = html.escape(alt)
    return f'<figure><img alt="{alt}" src="data:{mime};base64,{data}"><figcaption>{alt}</figcaption></figure>'


def _table(rows: list[dict], fmt: str = "{:.2f}") -> str:
    if not rows:
        return "<p>none</p>"
    head = "".join(f"<th>{html.escape(k)}</th>" for k in rows[0])
    body = "".join("<tr>" + "".join(
        f"<td>{fmt.format(v) if isinstance(v, float) else html.escape(str(v))}</td>" for v in r.values()) + "</tr>"
        for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def measured_grf(subject: str = "built-in") -> np.ndarray | None:
    """The measured right-foot vertical GRF of every C0 cycle of the subject (body weights), for the GRF plot."""
    from gaitpredict.data import subjects

    return subjects.measured_grf_bw(subject)


def write_report(run_dir: Path, *, video: bool = True, c1_cycles=()) -> Path:
    """Write ``report.html`` (and its figures, video) into the run directory; returns its path."""
    run_dir = Path(run_dir)
    cfg = load_config(run_dir)
    pred = E.load_json(run_dir / "prediction.json")
    info = E.load_json(run_dir / "run.json")
    rob = E.load_json(run_dir / "robustness.json") if (run_dir / "robustness.json").is_file() else None
    check_writable(run_dir)
    rollout = _read(run_dir / "best_rollout.npz", Rollout.load)
    reference = E.load_reference(cfg.scenario.reference, cfg.scenario.sim.model.subject)
    fig_dir = run_dir / "figures"
    fig_dir.mkdir(exist_ok=True)
    scen = cfg.scenario
    space = scen.space
    model = skeleton.load_model(scen.sim.model, scen.sim.condition.body())

    ref_cycle = compensation.reference_cycle(reference)
    k13 = 12 if len(rollout.cycle_bounds()) > 12 else len(rollout.cycle_bounds()) - 1
    best_cycle = compensation.cycle_coordinates(rollout, k13) if k13 >= 0 else None
    if (run_dir / "robustness_cycles.npz").is_file():
        preds = _read(run_dir / "robustness_cycles.npz", _robustness_cycles)
    else:
        preds = np.array([best_cycle]) if best_cycle is not None else np.zeros((0, 101, 29))
    names = [c.name for c in space.coordinates] + [n for n in plots.MAIN_COORDINATES
                                                     if n not in [c.name for c in space.coordinates]]
    cycle_label = _ordinal(k13 + 1) if k13 >= 0 else "first"
    write_json(fig_dir / "figure1.json", plots.figure1_data(ref_cycle, preds, names, cycle_label))
    figures = [(plots.plot_figure1(ref_cycle, preds, names, fig_dir / "figure1.png",
                                   c1=[c for c in c1_cycles], limits=_limits(scen),
                                   cycle_label=cycle_label),
                f"Figure 1: joint angles during the {_ordinal(k13 + 1)} gait cycle; green C0 reference, red every successful "
                "robustness prediction" + (", blue C1" if c1_cycles else ""))]
    figures.append((plots.plot_convergence(run_dir / "generations.csv", fig_dir / "convergence.png"),
                    "CMA-ES convergence: best and median objective per generation, and each term"))
    constraints = _constraint_rows(scen, pred, ref_cycle)
    if constraints:
        figures.append((plots.plot_constraints_per_cycle(constraints, fig_dir / "constraints_per_cycle.png"),
                        "Each constraint's measure in every gait cycle of the best prediction"))
    bounds = rollout.cycle_bounds()
    if bounds:
        a, b = bounds[k13]
        bw = realism.body_weight_n(model)
        g = rollout.grf_vertical_n[a:b + 1] / bw
        grid = np.linspace(0, 1, 101)
        s = np.linspace(0, 1, g.shape[0])
        sim_bw = np.stack([np.interp(grid, s, g[:, 0]), np.interp(grid, s, g[:, 1])], axis=1)
        figures.append((plots.plot_grf(sim_bw, measured_grf(scen.sim.model.subject), fig_dir / "grf.png"),
                        "Vertical ground reaction force over the gait cycle: simulated vs measured (C0, right foot)"))
    scored = scen.objective.scored_cycles
    real = pred.get("realism") or realism.summary(rollout, reference, threshold_n=scen.sim.contact_threshold_n,
                                                  skip=max(rollout.cycles_completed - scored, 0), model=model,
                                                  subject=scen.sim.model.subject)
    real_rows = realism_rows(real)
    if SHIPPED_TRAINING_CURVE.is_file() and cfg.scenario.policy == "shipped":
        figures.append((SHIPPED_TRAINING_CURVE, "Training curves of the shipped policy"))

    video_html = ""
    if video:
        from gaitpredict.report.video import render_frames, write_video

        ref_qpos = _reference_qpos(reference, rollout)
        frames = render_frames([rollout.qpos, ref_qpos], rollout.dt_s, model_cfg=scen.sim.model,
                               body=scen.sim.condition.body(), max_seconds=8.0)
        write_video(frames, run_dir / "video.webm")
        write_video(frames, run_dir / "video.mp4")
        write_video(frames[::2], run_dir / "video.gif", fps=15)
        video_html = ('<h2>Video</h2><p>Left: prediction. Right: the C0 reference played kinematically.</p>'
                      '<video controls loop muted autoplay width="960" src="video.webm"></video>'
                      '<p><a href="video.mp4">video.mp4</a></p>' + _img(run_dir / "video.gif", "animated preview"))

    comp = []
    if best_cycle is not None:
        comp = [{"coordinate": r["coordinate"], "unit": r["unit"], "range C0": r["range_ref"],
                 "range pred": r["range_pred"], "peak C0": r["peak_ref"], "peak pred": r["peak_pred"],
                 "mean C0": r["mean_ref"], "mean pred": r["mean_pred"], "range change": r["range_change"],
                 "mean change": r["mean_change"]}
                for r in compensation.compensations(best_cycle, ref_cycle)]
        comp.sort(key=lambda r: -abs(r["range change"]) * (1 if r["unit"] == "deg" else 100))
    summary = [
        {"item": "scenario", "value": f"{scen.name}: {scen.title}"},
        {"item": "reference cycle", "value": scen.reference},
        {"item": "policy", "value": scen.policy},
        {"item": "modification space", "value": f"{pred['parameters']} parameters "
                                                  f"({', '.join(c.name for c in space.coordinates)})"},
        {"item": "objective (stored / re-simulated)", "value": f"{pred['objective']:.6g} / {pred['objective_reevaluated']:.6g}"},
        *({"item": f"term {k}", "value": f"{v:.6g}"} for k, v in pred["terms"].items()),
        {"item": "gait cycles walked", "value": f"{pred['cycles_completed']} of {scen.objective.cycles}"},
        *({"item": f"constraint: {c['description']}", "value": (
            f"{c['mean']:.2f} {c['unit']} (mean of the last {scored} cycles; reference {c['reference']:.2f}): "
            + ("met" if c["violation"] == 0 else f"NOT met, {c['violation']:.2f} {c['unit']} beyond")
            if c["mean"] is not None else "n/a")} for c in constraints),
        {"item": "robustness", "value": (f"{rob['walked']}/{rob['n']} walked {rob['cycles']} cycles (start phase "
                                         f"+-{100 * rob['jitter']:.0f} %); every constraint held in "
                                         f"{rob['constraints_held']}") if rob else "not run"},
        {"item": "robust objective phases", "value": cfg.robust_phases},
        *({"item": "secondary criterion (" + ", ".join(f"{w:g} x {k}" for k, w in pred["secondary_weights"].items())
                   + ")", "value": "no feasible candidate" if pred["secondary"] is None else
           f"{pred['secondary']:.4g} (" + ", ".join(f"{k} {v:.4g}" for k, v in pred["secondary_terms"].items()) + ")"}
          for _ in [0] if pred.get("secondary_weights")),
        {"item": "generations / evaluations", "value": f"{pred['generations']} / {pred['evaluations']}"},
        {"item": "search stopped", "value": pred.get("stop") or "?"},
        {"item": "search time", "value": f"{pred['search_wall_s']:.0f} s"},
        {"item": "seed", "value": cfg.seed},
        {"item": "git", "value": info.get("git", "?")},
        {"item": "versions", "value": json.dumps(info.get("versions", {}))},
    ]
    body = f"""<!doctype html><html><head><meta charset="utf-8"><title>gaitpredict report: {html.escape(run_dir.name)}</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}}
table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #ccc;padding:3px 8px;font-size:13px;text-align:right}}
td:first-child,th:first-child{{text-align:left}}img{{max-width:100%}}figure{{margin:1em 0}}
figcaption{{color:#555;font-size:13px}}</style>
</head><body>
<h1>Gait prediction: {html.escape(scen.title)}</h1>
<p>Predicted gait of the subject under the condition of scenario <b>{html.escape(scen.name)}</b>, by forward
simulation: CMA-ES over the control points of the reference curves, each candidate walked by the learned
balance policy, which was never trained on this condition. Angles in degrees, gait2392 sign conventions
(knee flexion negative).</p>
<h2>Summary</h2>{_table(summary)}
<h2>Plots</h2>{"".join(_img(p, cap) for p, cap in figures)}
<h2>Realism of the predicted walk (last {scored} cycles; {"human-like" if real["human_like"] else "not human-like"})</h2>
<p>Contact: vertical force above {cfg.scenario.sim.contact_threshold_n:.0f} N. Human walking: no flight phase,
double support about 20 %, stance about 60 %, vertical GRF 1.0-1.3 BW in a double hump, one contact per foot per
stride.</p>{_table(real_rows)}
{video_html}
<h2>What emerged: changes vs C0 ({_ordinal(k13 + 1)} cycle of the best prediction)</h2>{_table(comp)}
<h2>Files</h2><ul><li><a href="prediction.mot">prediction.mot</a> (OpenSim, degrees)</li>
<li><a href="prediction_grf.mot">prediction_grf.mot</a> with <a href="prediction_grf.xml">prediction_grf.xml</a>
(ground reaction forces, OpenSim external loads)</li>
<li><a href="reference.mot">reference.mot</a></li><li><a href="prediction.csv">prediction.csv</a></li>
<li><a href="config.json">config.json</a></li><li><a href="generations.csv">generations.csv</a></li></ul>
</body></html>"""
    out = run_dir / "report.html"
    return write_text(out, body)


def _limits(scen) -> dict[str, list[tuple[str, float]]]:
    """Per coordinate, the limits the scenario sets (deg or m): its constraints and its devices' stops."""
    out: dict[str, list[tuple[str, float]]] = {}
    for t in scen.objective.constraints:
        p = dict(t.params)
        if p["measure"] != "range":
            out.setdefault(p["coordinate"], []).append((p["bound"].replace("_", " ") + f" {p['limit']:g}", p["limit"]))
    for name, (lo, hi) in scen.sim.condition.limits_deg().items():
        for v in (lo, hi):
            if np.isfinite(v) and v not in [x for _, x in out.get(name, [])]:  # one line per value
                out.setdefault(name, []).append(("stop", v))
    return out


def _constraint_rows(scen, pred: dict, ref_cycle: np.ndarray) -> list[dict]:
    """The prediction's constraints with their limit, unit and the reference cycle's value."""
    rows = []
    for t, c in zip(scen.objective.constraints, pred.get("constraints", [])):
        p = dict(t.params)
        j = C.index(p["coordinate"])
        q = ref_cycle[:, j] if p["coordinate"] in C.TRANSLATIONS else np.degrees(ref_cycle[:, j])
        ref = {"peak": q.max(), "minimum": q.min(), "range": np.ptp(q)}[p["measure"]]
        rows.append({"description": c["description"], "per_cycle": c["per_cycle"], "limit": p["limit"],
                     "reference": float(ref), "mean": c["mean_scored"], "violation": c["violation"],
                     "unit": "m" if p["coordinate"] in C.TRANSLATIONS else "deg"})
    return rows


def _read(path: Path, load):
    """``load(path)``, a damaged archive (truncated, not a zip) as a one-line GaitError."""
    try:
        return load(path)
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        raise GaitError(f"{path}: damaged or not a gaitpredict file ({type(exc).__name__}: {exc})") from None


def _robustness_cycles(path: Path) -> np.ndarray:
    """(n x 101 x 29) gait cycles of ``robustness_cycles.npz``."""
    with np.load(path, allow_pickle=False) as z:
        cycles = z["cycles"]
    if cycles.ndim != 3 or cycles.shape[1:] != (101, 29):
        raise GaitError(f"{path}: cycles of shape {cycles.shape}, expected (n, 101, 29)")
    return cycles


def realism_rows(real: dict) -> list[dict]:
    """The realism summary as table rows: measure, worst cycle, mean, limit, whether it holds."""
    rows = []
    for k, worst in real.get("worst", {}).items():
        kind, lim = realism.LIMITS.get(k, (None, None))
        mean = real.get("mean", {}).get(k)
        rows.append({"measure": k, "worst cycle": "-".join(f"{v:.2f}" for v in worst) if isinstance(worst, list) else worst,
                     "mean": mean if mean is not None else "-",
                     "limit": f"<= {lim}" if kind == "max" else f">= {lim}" if kind == "min" else
                     f"{lim[0]}-{lim[1]}" if kind == "range" else "-",
                     "holds": {True: "yes", False: "NO"}.get(real.get("checks", {}).get(k), "-")})
    return rows


def _ordinal(n: int) -> str:
    return f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"


def _reference_qpos(reference: CurveSet, rollout: Rollout) -> np.ndarray:
    from gaitpredict.model import skeleton

    phases = rollout.start_phase + rollout.time_s / rollout.period_s
    q = skeleton.qpos_from_coordinates(reference.targets(phases))
    q[:, 2] += 1.0  # walk beside the prediction, not through it
    return q
