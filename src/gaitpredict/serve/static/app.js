// The page: the form generated from the scenario schema, the job's live progress (server-sent events),
// a finished run's 3D playback, plots, realism and downloads, the list of runs and a comparison run.
"use strict";

const $ = (id) => document.getElementById(id);
const state = { fields: [], shown: null, compare: null, active: null, activeLive: false, runs: [], viewer: null };
const MAIN = ["pelvis_tilt", "hip_flexion_r", "hip_flexion_l", "knee_angle_l", "ankle_angle_r", "ankle_angle_l"];
const COLOURS = { prediction: [0.85, 0.35, 0.25], reference: [0.31, 0.65, 0.42], compare: [0.25, 0.44, 0.85] };

async function api(path, options = {}) {
  const r = await fetch(path, options);
  const body = await r.json().catch(() => ({ error: `${path}: answer ${r.status}` }));
  if (!r.ok) throw new Error(body.error || `${path}: answer ${r.status}`);
  return body;
}
function say(text, error = false) { $("message").textContent = text; $("message").className = error ? "error" : ""; }
function node(tag, attrs = {}, text = "") {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text) e.textContent = text;
  return e;
}
const fmt = (v, d = 3) => (v === null || v === undefined ? "-" : typeof v === "number" ? (+v.toPrecision(d)).toString() : String(v));

// -- the form ----------------------------------------------------------------------------------
function fieldInput(f) {
  const row = node("div", { class: "field" });
  row.appendChild(node("span", { class: "key", title: f.note || f.key }, f.key.replace(/^(condition|objective|search)\./, "")));
  const val = node("span", { class: "val" });
  let input;
  if (f.kind === "switch") {
    input = node("input", { type: "checkbox" }); input.checked = !!f.value;
  } else if (f.kind === "choice") {
    input = node("select");
    for (const c of f.choices) { const o = node("option", { value: c }, c); if (c === f.value) o.selected = true; input.appendChild(o); }
  } else if (f.kind === "number" || f.kind === "integer") {
    input = node("input", { type: "number", step: f.kind === "integer" ? "1" : "any" });
    input.value = f.value === null ? "" : f.value;
    if (f.optional) input.placeholder = "none";
    if (f.min !== null && f.max !== null) {
      const slider = node("input", { type: "range", min: f.min, max: f.max, step: f.kind === "integer" ? 1 : (f.max - f.min) / 200 });
      slider.value = f.value === null ? f.min : f.value;
      slider.addEventListener("input", () => { input.value = slider.value; });
      input.addEventListener("input", () => { if (input.value !== "") slider.value = input.value; });
      val.appendChild(slider);
    }
  } else {
    input = node("input", { type: "text" }); input.value = f.value ?? "";
  }
  input.dataset.key = f.key;
  val.appendChild(input);
  row.appendChild(val);
  return row;
}

function renderForm(data) {
  state.fields = data.fields;
  $("scenario-title").textContent = data.title;
  $("scenario-title").title = data.description;
  const form = $("form");
  form.replaceChildren();
  const groups = { condition: "Condition (what is applied to the body)", "": "Walk", objective: "Objective", search: "Search" };
  for (const [prefix, title] of Object.entries(groups)) {
    const fs = data.fields.filter((f) => (prefix ? f.key.startsWith(prefix + ".") : !f.key.includes(".")));
    if (!fs.length) continue;
    const box = prefix === "condition" ? node("fieldset") : node("details");
    box.appendChild(node(prefix === "condition" ? "legend" : "summary", {}, title));
    fs.forEach((f) => box.appendChild(fieldInput(f)));
    form.appendChild(box);
  }
}

function formValues() {
  const out = {};
  for (const f of state.fields) {
    const input = $("form").querySelector(`[data-key="${CSS.escape(f.key)}"]`);
    let v;
    if (f.kind === "switch") v = input.checked;
    else if (f.kind === "number" || f.kind === "integer") {
      if (input.value.trim() === "") v = null;
      else { v = Number(input.value); if (!Number.isFinite(v)) throw new Error(`${f.key}: expected a number, found ${input.value}`); }
    } else v = input.value;
    if (v !== f.value && !(f.value === null && v === "")) out[f.key] = v;
  }
  return out;
}

async function loadForm() {
  try { renderForm(await api(`/api/scenarios/${encodeURIComponent($("scenario").value)}/form`)); say(""); }
  catch (e) { say(e.message, true); }
}

async function loadScenarios(select) {
  const list = await api("/api/scenarios");
  const s = $("scenario");
  s.replaceChildren(...list.map((x) => node("option", { value: x.id }, `${x.id.replace(/^upload:/, "uploaded: ")}: ${x.title}`)));
  s.value = select || (list.some((x) => x.id === "knee_brace") ? "knee_brace" : list[0].id);
  await loadForm();
}

async function upload(file) {
  try {
    const r = await api(`/api/scenarios?name=${encodeURIComponent(file.name)}`, { method: "POST", body: await file.arrayBuffer() });
    await loadScenarios(r.id);
    say(`${file.name}: read and checked`);
  } catch (e) { say(e.message, true); }
}

// -- jobs ----------------------------------------------------------------------------------------
async function start() {
  try {
    const body = { subject: $("subject").value, scenario: $("scenario").value, values: formValues(),
                   warm: $("warm").checked, robustness_n: Number($("robustness").value) || 0 };
    const r = await api("/api/runs", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
    state.active = r.id; state.activeLive = true;
    say(`${r.id}: ${r.place ? `waiting (${r.place} ahead)` : "started"}${r.warm_from ? `, warm start from ${r.warm_from}` : ", cold start"}`
        + (r.edits.length ? `; edits ${r.edits.join(", ")}` : ""));
    $("cancel").disabled = false;
    refreshRuns();
  } catch (e) { say(e.message, true); }
}

async function cancel() {
  if (!state.active) return;
  try { await api(`/api/runs/${state.active}/cancel`, { method: "POST" }); say(`${state.active}: cancelled`); }
  catch (e) { say(e.message, true); }
}

function renderProgress(e) {
  const p = $("progress");
  p.replaceChildren();
  const t = node("table");
  const rows = [["run", e.run], ["state", e.state + (e.stage ? ` (${e.stage})` : "")], ["generation", e.generation],
    ["best objective", fmt(e.best_objective, 6)], ["walk (share of candidates)", e.success_rate === undefined ? "-" : `${Math.round(100 * e.success_rate)} %`],
    ["search time", e.wall_s === undefined ? "-" : `${e.wall_s.toFixed(1)} s`]];
  for (const [k, v] of Object.entries(e.terms || {})) rows.push([`term ${k}`, fmt(v, 4)]);
  if (e.error) rows.push(["error", e.error]);
  for (const [k, v] of rows) { const tr = node("tr"); tr.append(node("th", {}, k), node("td", {}, String(v ?? "-"))); t.appendChild(tr); }
  p.appendChild(t);
  if (e.history && e.history.length > 1) {
    p.appendChild(Plots.line({ title: "best objective per generation", xlabel: "generation", ylabel: "log10(1 + objective)", width: 340, height: 150,
      series: [{ x: e.history.map((h) => h[0]), y: e.history.map((h) => Math.log10(1 + Math.max(h[1], 0))), colour: "#d9593f" }] }));
  }
}

function onEvent(e) {
  // Follow one job: this tab's own, else whichever is queued or running (every tab sees every job).
  const live = ["queued", "running"].includes(e.state);
  if (!state.active || (live && !state.activeLive)) state.active = e.run;
  if (e.run !== state.active) return;
  state.activeLive = live;
  renderProgress(e);
  $("cancel").disabled = !live;
  if (e.state === "finished") { say(`${e.run}: finished, objective ${fmt(e.objective, 6)}`); showRun(e.run); refreshRuns(); }
  else if (e.state === "failed") { say(`${e.run}: ${e.error || "failed"}`, true); refreshRuns(); }
  else if (e.state === "cancelled") refreshRuns();
}

// -- results -------------------------------------------------------------------------------------
async function showRun(id) {
  try {
    const [plots, scene] = await Promise.all([api(`/api/runs/${id}/plots`), api(`/api/runs/${id}/scene`)]);
    let cmp = null;
    if (state.compare && state.compare !== id) {
      cmp = await Promise.all([api(`/api/runs/${state.compare}/plots`), api(`/api/runs/${state.compare}/scene`)]);
    }
    state.shown = id;
    const run = state.runs.find((r) => r.id === id), edits = run && run.edits.length ? ` (edited: ${run.edits.join(", ")})` : "";
    $("result-title").textContent = `${id}: ${plots.summary.title}${edits}`;
    renderSummary(plots, cmp && cmp[0]);
    renderPlots(plots, cmp && cmp[0]);
    const actors = [{ label: "prediction", colour: COLOURS.prediction, scene, track: "prediction" },
                    { label: "reference", colour: COLOURS.reference, scene, track: "reference" }];
    if (cmp) actors.push({ label: state.compare, colour: COLOURS.compare, scene: cmp[1], track: "prediction" });
    $("cmp-label").textContent = cmp ? `comparison: ${state.compare}` : "comparison run (none)";
    state.viewer.setActors(actors);
    $("seek").max = Math.max(0, state.viewer.frames - 1);
    renderDownloads(id);
    markRuns();
  } catch (e) { say(e.message, true); }
}

function renderSummary(p, c) {
  const s = p.summary, t = node("table");
  const rows = [["objective", fmt(s.objective, 6)], ["cycles walked", `${s.cycles_completed} of ${s.cycles_target}`],
    ["generations / evaluations", `${s.generations} / ${s.evaluations}`], ["search time", `${fmt(s.search_wall_s)} s`],
    ...Object.entries(s.terms || {}).map(([k, v]) => [`term ${k}`, fmt(v, 4)]),
    ...p.constraints.map((x) => [x.description, x.mean === null ? "not scored (no cycle completed)"
      : `${fmt(x.mean)} (mean of the scored cycles; ${x.violation === 0 ? "met" : "NOT met"})`]),
    ["robustness", p.robustness ? `${p.robustness.walked}/${p.robustness.n} walked ${p.robustness.cycles} cycles; constraints held in ${p.robustness.constraints_held}` : "not run"]];
  if (p.seeds) rows.push(["seeds", `${p.seeds.seeds.length} searches (seeds ${p.seeds.seeds.join(", ")}), ${p.seeds.walked} walked; `
    + `shown: seed ${p.seeds.prediction_seed}, the best secondary criterion; purple band: the seeds' mean scored cycle +- their spread`]);
  if (c) rows.push(["comparison objective", fmt(c.summary.objective, 6)]);
  for (const [k, v] of rows) { const tr = node("tr"); tr.append(node("th", {}, k), node("td", {}, String(v))); t.appendChild(tr); }
  $("summary").replaceChildren(t);
}

function renderPlots(p, c) {
  const pct = Array.from({ length: 101 }, (_, i) => i);
  const names = [...p.modified, ...MAIN.filter((n) => !p.modified.includes(n))];
  const fig = $("fig1");
  fig.replaceChildren();
  for (const n of names) {
    const d = p.coordinates[n];
    const series = d.robustness.map((y) => ({ x: pct, y, colour: "#d9593f", width: 0.6, opacity: 0.35 }));
    series.push({ x: pct, y: d.reference, colour: "#2e8b57", width: 2, label: "reference" });
    if (d.prediction) series.push({ x: pct, y: d.prediction, colour: "#d9593f", width: 2, label: "prediction" });
    if (c && c.coordinates[n] && c.coordinates[n].prediction) series.push({ x: pct, y: c.coordinates[n].prediction, colour: "#3f6fd9", width: 2, dash: "5 3", label: "comparison" });
    const hlines = (p.limits[n] || []).map((y) => ({ y }));
    const seeds = p.seeds && p.seeds.coordinates[n], bands = [];
    if (seeds) {  // the seeds' mean scored cycle, +- their spread
      bands.push({ x: pct, lo: seeds.mean.map((v, i) => v - seeds.spread[i]), hi: seeds.mean.map((v, i) => v + seeds.spread[i]),
                   colour: "#8a5bd6", opacity: 0.25, label: "seeds' spread" });
      series.push({ x: pct, y: seeds.mean, colour: "#8a5bd6", width: 1.5, dash: "2 2", label: "seeds' mean" });
    }
    fig.appendChild(Plots.line({ title: `${n} (${d.unit})`, series, bands, hlines,
      xlabel: p.cycle ? `% of gait cycle ${p.cycle}` : "reference only: no cycle completed" }));
  }
  const grf = $("grf");
  grf.replaceChildren();
  if (p.grf) {
    const series = [{ x: pct, y: p.grf.right, colour: "#d9593f", width: 2, label: "right" }, { x: pct, y: p.grf.left, colour: "#d9593f", dash: "4 3", label: "left" }];
    if (p.grf.measured) series.push({ x: pct, y: p.grf.measured, colour: "#2e8b57", width: 2, label: "measured C0" });
    if (c && c.grf) series.push({ x: pct, y: c.grf.right, colour: "#3f6fd9", width: 2, label: "comparison right" });
    grf.appendChild(Plots.line({ title: "vertical GRF (body weights): right solid, left dashed", xlabel: p.grf.over, series, width: 420 }));
  }
  const conv = p.convergence;
  const cs = [{ x: conv.map((r) => r[0]), y: conv.map((r) => Math.log10(1 + Math.max(r[1], 0))), colour: "#d9593f", width: 2 },
              { x: conv.map((r) => r[0]), y: conv.map((r) => Math.log10(1 + Math.max(r[2], 0))), colour: "#999" }];
  if (c) cs.push({ x: c.convergence.map((r) => r[0]), y: c.convergence.map((r) => Math.log10(1 + Math.max(r[1], 0))), colour: "#3f6fd9", width: 2 });
  grf.appendChild(Plots.line({ title: "convergence: best (red) and median, log10(1 + objective)", xlabel: "generation", series: cs, width: 420 }));
  const t = node("table");
  const head = node("tr"); ["measure", "worst cycle", "mean", "limit", "holds"].forEach((h) => head.appendChild(node("th", {}, h)));
  t.appendChild(head);
  for (const r of p.realism) {
    const tr = node("tr");
    ["measure", "worst cycle", "mean", "limit", "holds"].forEach((k) => tr.appendChild(node("td", {}, fmt(r[k]))));
    t.appendChild(tr);
  }
  $("realism").replaceChildren(node("p", { class: "note" }, p.human_like ? "human-like on every measure" : "not human-like on every measure"), t);
}

function renderDownloads(id) {
  const files = [["prediction.mot", "kinematics (.mot, degrees)"], ["prediction_grf.mot", "ground reaction forces (.mot)"],
    ["prediction_grf.xml", "external loads (.xml)"], ["reference.mot", "reference kinematics (.mot)"], ["report.html", "report"],
    ["prediction.json", "prediction (.json)"]];
  const ul = node("ul");
  for (const [f, what] of files) {
    const li = node("li"), a = node("a", { href: `/api/runs/${id}/files/${f}`, target: f.endsWith(".html") ? "_blank" : "" }, f);
    li.append(a, document.createTextNode(` ${what}`));
    ul.appendChild(li);
  }
  $("downloads").replaceChildren(ul);
}

// -- runs ----------------------------------------------------------------------------------------
async function refreshRuns() {
  try { state.runs = await api("/api/runs"); } catch (e) { say(e.message, true); return; }
  const t = node("table"), head = node("tr");
  ["run", "state", "objective", "generations", "search s", "warm start from", "edits", ""].forEach((h) => head.appendChild(node("th", {}, h)));
  t.appendChild(head);
  for (const r of state.runs) {
    const tr = node("tr", { "data-run": r.id });
    [r.seeds ? `${r.id} (${r.seeds} seeds)` : r.id, r.state + (r.error ? `: ${r.error}` : ""), fmt(r.objective, 5), fmt(r.generations), fmt(r.search_wall_s), r.warm_from || "-",
     (r.edits || []).join(", ") || "-"].forEach((v) => tr.appendChild(node("td", {}, String(v))));
    const act = node("td");
    if (r.state === "finished") {
      const show = node("button", { type: "button", class: "show" }, "show"); show.onclick = () => showRun(r.id);
      const cmp = node("button", { type: "button", class: "compare" }, "compare"); cmp.onclick = () => { state.compare = r.id; if (state.shown) showRun(state.shown); };
      act.append(show, cmp);
    } else if (["cancelled", "failed", "unknown"].includes(r.state)) {
      const res = node("button", { type: "button" }, "resume");
      res.onclick = async () => { try { await api(`/api/runs/${r.id}/resume`, { method: "POST" }); state.active = r.id; state.activeLive = true; refreshRuns(); } catch (e) { say(e.message, true); } };
      act.appendChild(res);
    }
    tr.appendChild(act);
    t.appendChild(tr);
  }
  $("runs").replaceChildren(t);
  markRuns();
}
function markRuns() {
  document.querySelectorAll("#runs tr[data-run]").forEach((tr) => tr.classList.toggle("shown", tr.dataset.run === state.shown));
}

async function init() {
  state.viewer = new View3D.Viewer($("viewer"));
  state.viewer.onframe = (f, n) => { $("seek").value = f; $("time").textContent = `${(f / 30).toFixed(1)} s`; };
  $("play").onclick = () => { state.viewer.playing = !state.viewer.playing; $("play").textContent = state.viewer.playing ? "Pause" : "Play"; };
  $("seek").oninput = () => { state.viewer.playing = false; $("play").textContent = "Play"; state.viewer.seek(Number($("seek").value)); };
  const subjects = await api("/api/subjects");
  $("subject").replaceChildren(...subjects.map((s) => node("option", { value: s.id }, s.title)));
  $("scenario").onchange = loadForm;
  $("upload").onchange = () => { if ($("upload").files.length) upload($("upload").files[0]); };
  $("start").onclick = start;
  $("cancel").onclick = cancel;
  await loadScenarios();
  await refreshRuns();
  const events = new EventSource("/api/events");
  events.onmessage = (m) => onEvent(JSON.parse(m.data));
  const done = state.runs.find((r) => r.state === "finished");
  if (done) showRun(done.id);
  document.body.dataset.ready = "1";
}
init().catch((e) => say(e.message, true));
