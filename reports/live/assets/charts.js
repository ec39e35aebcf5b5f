// The page's charts, drawn as SVG from the log's numbers: lines over the steps (safety, cost) and
// Beta densities (the posteriors).

import { clear, fmt, svg, svgText } from "./svg.js";

const WIDE = 640;
const M = { left: 60, right: 14, top: 12, bottom: 34 };

function niceTicks(lo, hi, count = 5, integer = false) {
  if (!(hi > lo)) return [lo];
  const raw = Math.max((hi - lo) / count, integer ? 1 : 0);
  const mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 2.5, 5, 10].map((f) => f * mag).find((s) => s >= raw) || raw;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Number(v.toPrecision(12)));
  return out;
}

function frame(node, height, x0, x1, y0, y1, labels, W = WIDE) {
  clear(node);
  node.setAttribute("viewBox", `0 0 ${W} ${height}`);
  const pw = W - M.left - M.right;
  const ph = height - M.top - M.bottom;
  const sx = (x) => M.left + ((x - x0) / (x1 - x0 || 1)) * pw;
  const sy = (y) => M.top + ph - ((y - y0) / (y1 - y0 || 1)) * ph;
  const axes = svg("g", { class: "axes" }, node);
  svg("rect", { x: M.left, y: M.top, width: pw, height: ph, class: "plot-area" }, axes);
  for (const v of niceTicks(y0, y1, 4)) {
    svg("line", { x1: M.left, x2: M.left + pw, y1: sy(v), y2: sy(v), class: "grid" }, axes);
    svgText(axes, M.left - 6, sy(v) + 4, fmt(v, 4), { class: "tick", "text-anchor": "end" });
  }
  for (const v of niceTicks(x0, x1, 8, labels.integer)) {
    svgText(axes, sx(v), M.top + ph + 16, fmt(v, 3), { class: "tick", "text-anchor": "middle" });
  }
  svgText(axes, M.left + pw / 2, height - 4, labels.x, { class: "axis-label", "text-anchor": "middle" });
  const yl = svgText(axes, 14, M.top + ph / 2, labels.y, { class: "axis-label", "text-anchor": "middle" });
  yl.setAttribute("transform", `rotate(-90 14 ${M.top + ph / 2})`);
  return { sx, sy, pw, ph };
}

function path(points, sx, sy) {
  let d = "";
  let pen = false;
  for (const [x, y] of points) {
    if (!Number.isFinite(y)) {
      pen = false;
      continue;
    }
    d += `${pen ? "L" : "M"}${sx(x).toFixed(2)},${sy(y).toFixed(2)}`;
    pen = true;
  }
  return d;
}

// spec: {xs, series: [{ys, cls, label, step}], bands: [{lo, hi, cls, label}], hlines: [{y, cls, label}],
//        marks: [x] (alert steps), cursor: x, y0, y1, xLabel, yLabel}; returns the legend's entries
export function lineChart(node, spec) {
  const height = 250;
  const xs = spec.xs;
  const x1 = Math.max(1, ...xs);
  const values = [];
  for (const s of spec.series) values.push(...s.ys);
  for (const b of spec.bands || []) values.push(...b.lo, ...b.hi);
  for (const h of spec.hlines || []) values.push(h.y);
  const finite = values.filter(Number.isFinite);
  let y0 = spec.y0 !== undefined ? spec.y0 : Math.min(...finite);
  let y1 = spec.y1 !== undefined ? spec.y1 : Math.max(...finite);
  if (!finite.length) [y0, y1] = [0, 1];
  if (spec.fitLow && finite.length) y0 = Math.max(0, Math.min(...finite) - 0.02);
  if (!(y1 > y0)) y1 = y0 + 1;
  const { sx, sy, ph } = frame(node, height, 0, x1, y0, y1, { x: spec.xLabel, y: spec.yLabel, integer: true });
  const g = svg("g", { class: "data" }, node);
  for (const t of spec.marks || []) {
    svg("line", { x1: sx(t), x2: sx(t), y1: M.top, y2: M.top + ph, class: "alert-mark" }, g);
  }
  for (const b of spec.bands || []) {
    const top = xs.map((x, i) => [x, b.hi[i]]);
    const low = xs.map((x, i) => [x, b.lo[i]]).reverse();
    const ok = top.every(([, y]) => Number.isFinite(y)) && low.every(([, y]) => Number.isFinite(y));
    if (ok && xs.length) svg("path", { d: path(top, sx, sy) + path(low, sx, sy).replace(/^M/, "L") + "Z", class: b.cls }, g);
  }
  for (const h of spec.hlines || []) {
    if (Number.isFinite(h.y)) svg("line", { x1: sx(0), x2: sx(x1), y1: sy(h.y), y2: sy(h.y), class: h.cls }, g);
  }
  for (const s of spec.series) {
    let pts = xs.map((x, i) => [x, s.ys[i]]);
    if (s.step) pts = pts.flatMap((p, i) => (i ? [[p[0], pts[i - 1][1]], p] : [p]));
    svg("path", { d: path(pts, sx, sy), class: s.cls }, g);
    if (s.dots) {
      xs.forEach((x, i) => {
        if (Number.isFinite(s.ys[i])) svg("circle", { cx: sx(x), cy: sy(s.ys[i]), r: 2.2, class: s.cls + " dot" }, g);
      });
    }
  }
  if (spec.cursor !== undefined && spec.cursor !== null) {
    svg("line", { x1: sx(spec.cursor), x2: sx(spec.cursor), y1: M.top, y2: M.top + ph, class: "cursor" }, g);
  }
}

// -- Beta densities --

const LANCZOS = [
  0.99999999999980993, 676.5203681218851, -1259.1392167224028, 771.32342877765313, -176.61502916214059,
  12.507343278686905, -0.13857109526572012, 9.9843695780195716e-6, 1.5056327351493116e-7,
];

function lnGamma(z) {
  if (z < 0.5) return Math.log(Math.PI / Math.sin(Math.PI * z)) - lnGamma(1 - z);
  const x = z - 1;
  let a = LANCZOS[0];
  const t = x + 7.5;
  for (let i = 1; i < 9; i += 1) a += LANCZOS[i] / (x + i);
  return 0.5 * Math.log(2 * Math.PI) + (x + 0.5) * Math.log(t) - t + Math.log(a);
}

export function betaDensity(a, b, x) {
  if (x <= 0 || x >= 1) return 0;
  const lnB = lnGamma(a) + lnGamma(b) - lnGamma(a + b);
  return Math.exp((a - 1) * Math.log(x) + (b - 1) * Math.log1p(-x) - lnB);
}

function betaSpread(d) {
  const n = d.alpha + d.beta;
  const mean = d.alpha / n;
  return { mean, sd: Math.sqrt((d.alpha * d.beta) / (n * n * (n + 1))) };
}

// spec: {posterior: {alpha, beta}, prior: {alpha, beta} | null, marks: [{x, cls, label}]}
export function betaChart(node, spec) {
  const height = 190;
  const post = betaSpread(spec.posterior);
  let hi = post.mean + 5 * post.sd;
  if (spec.prior) {
    const pr = betaSpread(spec.prior);
    hi = Math.max(hi, pr.mean + 4 * pr.sd);
  }
  for (const m of spec.marks) if (Number.isFinite(m.x)) hi = Math.max(hi, m.x * 1.15);
  hi = Math.min(1, hi);
  const xs = Array.from({ length: 241 }, (_, i) => (hi * i) / 240);
  const curves = [[spec.posterior, "posterior"]];
  if (spec.prior) curves.push([spec.prior, "prior"]);
  const ys = curves.map(([d]) => xs.map((x) => betaDensity(d.alpha, d.beta, x)));
  const top = Math.max(1e-9, ...ys.flat().filter(Number.isFinite)) * 1.08;
  const { sx, sy, ph } = frame(node, height, 0, hi, 0, top, { x: "q", y: "density" }, 380);
  const g = svg("g", { class: "data" }, node);
  curves.forEach(([, cls], i) => {
    svg("path", { d: path(xs.map((x, j) => [x, ys[i][j]]), sx, sy), class: cls }, g);
  });
  for (const m of spec.marks) {
    if (Number.isFinite(m.x)) svg("line", { x1: sx(m.x), x2: sx(m.x), y1: M.top, y2: M.top + ph, class: m.cls }, g);
  }
}
