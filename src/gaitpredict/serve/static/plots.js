// Line plots as SVG: axes, ticks, labelled series, shaded bands, horizontal marker lines. Written for this page.
"use strict";

const Plots = (() => {
  const NS = "http://www.w3.org/2000/svg";
  const el = (name, attrs, parent) => {
    const e = document.createElementNS(NS, name);
    for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
    if (parent) parent.appendChild(e);
    return e;
  };

  function ticks(lo, hi, n = 4) {
    const span = hi - lo || 1, step0 = span / n, mag = Math.pow(10, Math.floor(Math.log10(step0)));
    const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= step0) || step0;
    const out = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9; v += step) out.push(Math.abs(v) < 1e-12 ? 0 : v);
    return out;
  }

  // spec: {title, xlabel, ylabel, width, height, series: [{x, y, colour, width, opacity, dash, label}],
  //        bands: [{x, lo, hi, colour, opacity, label}] (shaded between lo and hi, under the series), hlines: [{y, label}]}
  function line(spec) {
    const W = spec.width || 300, H = spec.height || 190, m = { l: 44, r: 8, t: 20, b: 30 };
    const svg = el("svg", { width: W, height: H, viewBox: `0 0 ${W} ${H}`, class: "plot" });
    const series = spec.series.filter((s) => s.y && s.y.length);
    const bands = (spec.bands || []).filter((b) => b.lo && b.lo.length);
    const xs = series.flatMap((s) => s.x), ys = series.flatMap((s) => s.y).concat((spec.hlines || []).map((h) => h.y),
                                                                                 bands.flatMap((b) => b.lo.concat(b.hi)));
    const finite = (a) => a.filter((v) => v !== null && Number.isFinite(v));
    let [x0, x1] = [Math.min(...finite(xs)), Math.max(...finite(xs))], [y0, y1] = [Math.min(...finite(ys)), Math.max(...finite(ys))];
    if (!Number.isFinite(x0)) { x0 = 0; x1 = 1; }
    if (!Number.isFinite(y0)) { y0 = 0; y1 = 1; }
    if (y1 - y0 < 1e-9) { y0 -= 1; y1 += 1; }
    const pad = 0.06 * (y1 - y0); y0 -= pad; y1 += pad;
    const X = (v) => m.l + (v - x0) / (x1 - x0 || 1) * (W - m.l - m.r), Y = (v) => H - m.b - (v - y0) / (y1 - y0) * (H - m.t - m.b);
    el("rect", { x: m.l, y: m.t, width: W - m.l - m.r, height: H - m.t - m.b, fill: "#fff", stroke: "#bbb" }, svg);
    for (const v of ticks(y0, y1)) {
      el("line", { x1: m.l, x2: W - m.r, y1: Y(v), y2: Y(v), stroke: "#eee" }, svg);
      el("text", { x: m.l - 4, y: Y(v) + 3, "text-anchor": "end", class: "tick" }, svg).textContent = +v.toPrecision(3);
    }
    for (const v of ticks(x0, x1, 5)) {
      el("text", { x: X(v), y: H - m.b + 12, "text-anchor": "middle", class: "tick" }, svg).textContent = +v.toPrecision(3);
    }
    for (const h of spec.hlines || []) {
      el("line", { x1: m.l, x2: W - m.r, y1: Y(h.y), y2: Y(h.y), stroke: "#555", "stroke-dasharray": "4 3" }, svg);
    }
    for (const b of bands) {
      const upper = b.hi.map((v, i) => `${X(b.x[i]).toFixed(1)},${Y(v).toFixed(1)}`);
      const lower = b.lo.map((v, i) => `${X(b.x[i]).toFixed(1)},${Y(v).toFixed(1)}`).reverse();
      el("path", { d: `M${upper.join("L")}L${lower.join("L")}Z`, fill: b.colour, opacity: b.opacity ?? 0.25, stroke: "none",
                   class: "band" }, svg).dataset.label = b.label || "";
    }
    for (const s of series) {
      const pts = s.y.map((v, i) => (v === null || !Number.isFinite(v) ? null : `${X(s.x[i]).toFixed(1)},${Y(v).toFixed(1)}`));
      const d = pts.reduce((acc, p, i) => (p === null ? acc : acc + (i && pts[i - 1] !== null ? "L" : "M") + p), "");
      el("path", { d, fill: "none", stroke: s.colour, "stroke-width": s.width || 1.5, opacity: s.opacity ?? 1,
                   "stroke-dasharray": s.dash || "", class: "series" }, svg).dataset.label = s.label || "";
    }
    el("text", { x: m.l, y: 13, class: "ptitle" }, svg).textContent = spec.title || "";
    if (spec.xlabel) el("text", { x: W - m.r, y: H - 4, "text-anchor": "end", class: "tick" }, svg).textContent = spec.xlabel;
    if (spec.ylabel) el("text", { x: W - m.r, y: 13, "text-anchor": "end", class: "tick" }, svg).textContent = spec.ylabel;
    return svg;
  }

  return { line };
})();
