// Where the asset is: the UAV's grid with its track, the targets and the current policy's moves;
// for a model without a grid (the collision-avoidance encounter) a table of states and the policy
// over own band and time to encounter.

import { clear, html, svg, svgText } from "./svg.js";

const DIRS = { north: [0, 1], south: [0, -1], east: [1, 0], west: [-1, 0] };

// The policy map's decisions (pending sub-step 0) whose variables agree with `fixed`, keyed by the
// values of `free` joined with ",".
export function policySlice(doc, fixed, free) {
  const out = new Map();
  if (!doc || !Array.isArray(doc.variables) || !Array.isArray(doc.states)) return out;
  const vars = doc.variables;
  const idx = (name) => vars.indexOf(name);
  const pend = idx("pending");
  const fixedIdx = Object.entries(fixed).map(([k, v]) => [idx(k), v]);
  if (fixedIdx.some(([i]) => i < 0) || free.some((k) => idx(k) < 0)) return out;
  const freeIdx = free.map(idx);
  for (const row of doc.states) {
    if (!Array.isArray(row) || (pend >= 0 && row[pend] !== 0)) continue;
    if (fixedIdx.every(([i, v]) => row[i] === v)) out.set(freeIdx.map((i) => row[i]).join(","), String(row[row.length - 1]));
  }
  return out;
}

function arrow(parent, cx, cy, dx, dy, colour, cls) {
  const len = 0.32;
  const [x0, y0, x1, y1] = [cx - dx * len, cy - dy * len, cx + dx * len, cy + dy * len];
  const g = svg("g", { class: cls }, parent);
  svg("line", { x1: x0, y1: y0, x2: x1 - dx * 0.12, y2: y1 - dy * 0.12, stroke: colour }, g);
  const [px, py] = [-dy, dx];
  const head = [
    [x1, y1],
    [x1 - dx * 0.2 + px * 0.12, y1 - dy * 0.2 + py * 0.12],
    [x1 - dx * 0.2 - px * 0.12, y1 - dy * 0.2 - py * 0.12],
  ];
  svg("polygon", { points: head.map((p) => p.join(",")).join(" "), fill: colour }, g);
}

// The crash paths of the shown step's plan (its explanation file): each a dashed line through the
// cells of its states, from the UAV to the crash (a ring), one colour a path, shifted apart a little.
export const CRASH_COLOURS = 5;
function crashPaths(node, paths, X, Y) {
  const g = svg("g", { class: "crash-paths" }, node);
  paths.forEach((p, i) => {
    const states = [...(p.steps || []).map((s) => s.state), p.end].filter((s) => s && s.x !== undefined && s.y !== undefined);
    const off = (i - (paths.length - 1) / 2) * 0.08;
    const pts = states.map((s) => [X(Number(s.x)) + off, Y(Number(s.y)) + off]);
    const cls = `crash-path-${i % CRASH_COLOURS}`;
    if (pts.length > 1) svg("polyline", { points: pts.map((q) => q.join(",")).join(" "), class: `crash-path ${cls}`, "data-path": i + 1 }, g);
    if (pts.length) {
      const [ex, ey] = pts[pts.length - 1];
      svg("circle", { cx: ex, cy: ey, r: 0.16, class: `crash-path-end ${cls}` }, g);
    }
  });
}

// ctx: the scenario's grid; steps: the records up to the shown one; policy: "x,y" -> action at the
// shown step's target and damage (or null); actions: the action table; colours: manoeuvre -> colour;
// paths: the crash paths of the shown step's plan (or none)
export function drawGrid(node, ctx, steps, policy, actions, colours, paths = []) {
  clear(node);
  const W = Number(ctx.width);
  const H = Number(ctx.height);
  node.setAttribute("viewBox", `-0.7 -0.15 ${W + 0.85} ${H + 0.85}`);
  const X = (x) => x + 0.5;
  const Y = (y) => H - y - 0.5;
  const cells = svg("g", { class: "cells" }, node);
  const nofly = new Set((ctx.no_fly || []).map((c) => c.join(",")));
  for (let x = 0; x < W; x += 1) {
    for (let y = 0; y < H; y += 1) {
      svg("rect", { x, y: H - y - 1, width: 1, height: 1, class: nofly.has(`${x},${y}`) ? "cell nofly" : "cell" }, cells);
    }
  }
  for (let x = 0; x < W; x += 1) svgText(node, X(x), H + 0.45, x, { class: "map-tick", "text-anchor": "middle" });
  for (let y = 0; y < H; y += 1) svgText(node, -0.3, Y(y) + 0.12, y, { class: "map-tick", "text-anchor": "middle" });
  const now = steps.length ? steps[steps.length - 1] : null;
  const k = now ? Number(now.state.k) : 0;
  if (policy) {
    const g = svg("g", { class: "policy" }, node);
    for (const [key, act] of policy) {
      const [x, y] = key.split(",").map(Number);
      const effect = actions[act] || {};
      const d = DIRS[effect.direction];
      if (d) arrow(g, X(x), Y(y), d[0], -d[1], colours.get(effect.manoeuvre) || "#777", "policy-arrow");
    }
  }
  const start = ctx.start || [0, 0];
  svg("rect", { x: start[0] + 0.08, y: H - start[1] - 0.92, width: 0.84, height: 0.84, class: "start" }, node);
  (ctx.targets || []).forEach(([tx, ty], i) => {
    const cls = i < k ? "target done" : i === k ? "target next" : "target later";
    svg("circle", { cx: X(tx), cy: Y(ty), r: 0.3, class: cls }, node);
    svgText(node, X(tx), Y(ty) + 0.12, i + 1, { class: "target-label", "text-anchor": "middle" });
  });
  const pts = steps.map((s) => [X(Number(s.state.x)), Y(Number(s.state.y))]);
  if (pts.length > 1) svg("polyline", { points: pts.map((p) => p.join(",")).join(" "), class: "track" }, node);
  steps.forEach((s, i) => {
    if (i === 0 || !s.observation) return;
    const m = (actions[s.observation.action] || {}).manoeuvre;
    svg("circle", { cx: pts[i][0], cy: pts[i][1], r: 0.09, fill: colours.get(m) || "#555", class: "track-dot" }, node);
  });
  crashPaths(node, paths, X, Y);
  const blocked = svg("g", { class: "blocked" }, node); // proposals the shield blocked (monitor --pilot)
  steps.forEach((s, i) => {
    if (!s.shield || !s.shield.blocked) return;
    const d = DIRS[(actions[s.shield.proposed] || {}).direction];
    if (d) arrow(blocked, pts[i][0] + d[0] * 0.3, pts[i][1] - d[1] * 0.3, d[0], -d[1], "#c0392b", "blocked-arrow");
  });
  if (!now) return;
  const [ux, uy] = pts[pts.length - 1];
  if (now.status === "crash") {
    svg("path", { d: `M${ux - 0.25},${uy - 0.25}L${ux + 0.25},${uy + 0.25}M${ux - 0.25},${uy + 0.25}L${ux + 0.25},${uy - 0.25}`, class: "crash" }, node);
  } else {
    svg("circle", { cx: ux, cy: uy, r: 0.2, class: "uav" }, node);
  }
  const act = now.decision && now.decision.action;
  const d = DIRS[(actions[act] || {}).direction];
  if (d) arrow(node, ux + d[0] * 0.45, uy - d[1] * 0.45, d[0], -d[1], "#111", "decision-arrow");
}

// The encounter's policy: own band (rows, highest on top) x time to encounter (columns, counting
// down), each cell coloured by its manoeuvre and marked with its band change; the shown state circled.
export function drawEncounter(node, ctx, state, policy, actions, colours) {
  clear(node);
  const B = Number(ctx.bands);
  const T = Number(ctx.horizon);
  node.setAttribute("viewBox", `-1.2 -0.2 ${T + 1.4} ${B + 1.2}`);
  const col = (t) => T - t; // t = T on the left
  for (let own = 0; own < B; own += 1) {
    svgText(node, -0.5, B - own - 0.38, own, { class: "map-tick", "text-anchor": "middle" });
    for (let t = 1; t <= T; t += 1) {
      const act = policy ? policy.get(`${own},${t}`) : undefined;
      const effect = actions[act] || {};
      const fill = act ? colours.get(effect.manoeuvre) || "#999" : "#f2f2f2";
      svg("rect", { x: col(t), y: B - own - 1, width: 0.96, height: 0.96, fill, class: "enc-cell" }, node);
      if (act) {
        const mv = Number(effect.move || 0);
        const sign = mv > 0 ? "↑" : mv < 0 ? "↓" : "→";
        svgText(node, col(t) + 0.48, B - own - 0.38, sign.repeat(Math.min(Math.abs(mv) || 1, 2)), { class: "enc-move", "text-anchor": "middle" });
      }
    }
  }
  for (let t = 1; t <= T; t += 1) svgText(node, col(t) + 0.48, B + 0.6, t, { class: "map-tick", "text-anchor": "middle" });
  if (state && Number(state.t) >= 1) {
    svg("circle", { cx: col(Number(state.t)) + 0.48, cy: B - Number(state.own) - 0.52, r: 0.42, class: "enc-now" }, node);
  }
  if (state && state.intruder !== undefined) {
    const y = B - Number(state.intruder) - 1;
    svg("rect", { x: 0, y, width: T, height: 1, class: "enc-intruder" }, node);
  }
}

export function stateTable(table, variables, steps) {
  clear(table);
  const head = html("tr", {}, null, html("thead", {}, null, table));
  for (const name of ["step", ...variables, "status", "action"]) html("th", {}, name, head);
  const body = html("tbody", {}, null, table);
  steps.forEach((s, i) => {
    const row = html("tr", { class: i === steps.length - 1 ? "current" : null }, null, body);
    html("td", {}, s.t, row);
    for (const v of variables) html("td", {}, s.state ? s.state[v] : "", row);
    html("td", {}, s.status, row);
    html("td", {}, s.decision ? s.decision.action : "", row);
  });
}
