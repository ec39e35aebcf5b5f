// The mission page: every record of the mission log arrives by Server-Sent Events (the whole log
// from its first line, then each record as the monitor writes it) and the page is drawn from them
// alone. The slider replays the steps; "follow" keeps the newest one in view.

import { betaChart, lineChart } from "./charts.js";
import { CRASH_COLOURS, drawEncounter, drawGrid, policySlice, stateTable } from "./map.js";
import { bounds, clear, fmt, html, manoeuvreColours, num } from "./svg.js";

const $ = (id) => document.getElementById(id);
const view = { header: null, steps: [], summary: null, policy: null, policies: new Map(), explanations: new Map(), follow: true, source: null };
const rel = location.pathname.startsWith("/mission/") ? location.pathname.slice("/mission/".length) : "";
if (rel.includes("/")) $("up").href = "/campaign/" + rel.slice(0, rel.lastIndexOf("/")) + "/";
$("up").hidden = !rel;

function connection(text, cls) {
  const c = $("connection");
  c.textContent = text;
  c.className = "connection " + cls;
}

function connect() {
  const es = new EventSource("/events/log/" + rel);
  view.source = es;
  es.addEventListener("open", () => connection("live", "live"));
  es.addEventListener("hello", (e) => {
    $("logname").textContent = JSON.parse(e.data).log;
  });
  es.addEventListener("record", (e) => take(JSON.parse(e.data)));
  es.addEventListener("policy", (e) => policyFile(JSON.parse(e.data)));
  const finish = (text, cls) => (e) => {
    es.close();
    connection(text, cls);
    if (e.data) {
      const msg = JSON.parse(e.data).message;
      if (cls === "problem") showProblem(msg);
    }
  };
  es.addEventListener("end", finish("mission over", "over"));
  es.addEventListener("closed", finish("server stopped", "stopped"));
  es.addEventListener("problem", finish("stopped at a bad line", "problem"));
  es.addEventListener("reset", () => {
    es.close();
    Object.assign(view, { header: null, steps: [], summary: null });
    draw();
    setTimeout(connect, 500);
  });
  es.addEventListener("error", () => {
    if (es.readyState !== EventSource.CLOSED) connection("reconnecting…", "waiting");
  });
}

// The step explanations beside the folder's own mission log (explanation-tN.json), each as its file
// appears or is rewritten -- also after the mission is over (twinguard explain RUN --step T).
function connectExplanations() {
  if (rel) return; // a campaign's mission: its step explanations are not kept beside its log
  const es = new EventSource("/events/explanations/");
  es.addEventListener("explanation", (e) => {
    const x = JSON.parse(e.data);
    if (Number.isInteger(x.t) && Array.isArray(x.paths)) view.explanations.set(x.t, x);
    schedule();
  });
  es.addEventListener("closed", () => es.close());
}

function showProblem(text) {
  const p = $("problem");
  p.textContent = text;
  p.hidden = false;
}

function take(rec) {
  if (rec.kind === "header") view.header = rec;
  else if (rec.kind === "summary") view.summary = rec;
  else if (rec.kind === "step" && Number.isInteger(rec.t)) view.steps[rec.t] = rec;
  schedule();
}

// A policy map beside the log, sent whole by the stream (doc null: too large to draw here).
function policyFile(p) {
  view.policies.set(p.name, p);
  view.policy = [...view.policies.values()].sort((a, b) => b.mtime - a.mtime)[0];
  schedule();
}

let pending = false;
function schedule() {
  if (pending) return;
  pending = true;
  requestAnimationFrame(() => {
    pending = false;
    draw();
  });
}

function shownSteps() {
  const steps = view.steps.filter(Boolean);
  const slider = $("slider");
  slider.max = String(Math.max(0, steps.length - 1));
  if (view.follow) slider.value = slider.max;
  return steps.slice(0, Number(slider.value) + 1);
}

function draw() {
  const h = view.header;
  const steps = shownSteps();
  const cur = steps[steps.length - 1];
  const latest = view.steps.filter(Boolean).length - 1;
  if (h) {
    const st = h.settings || {};
    $("title").textContent = `${h.scenario ? h.scenario.name : "mission"}`;
    $("settings").textContent = `${st.estimator} estimate, ${st.mode} mode, threshold ${st.threshold}; ` +
      (st.source === "simulation" ? `simulated (seed ${st.seed})` : `observations from ${String(st.observations).split("/").pop()}`);
  }
  $("now").textContent = cur ? `t = ${cur.t}` : "t = –";
  $("replaying").textContent = cur && cur.t !== latest ? `(replaying; the log holds t = ${latest})` : "";
  $("status").textContent = cur ? cur.status : "waiting for the first step";
  document.title = cur ? `t = ${cur.t} · ${h ? h.scenario.name : "mission"} · twinguard` : "twinguard mission";
  drawOutcome();
  if (!h || !cur) return;
  const ctx = h.scenario_context || {};
  drawAlerts(steps);
  const crash = cur.plan ? view.explanations.get(cur.t) || null : null;
  drawWhere(ctx, h, steps, cur, crash);
  drawCrashPaths(cur, crash);
  drawDecision(cur);
  drawDamage(ctx, cur);
  drawPosteriors(h, cur);
  drawSafety(steps, h);
  drawCost(steps);
  drawShield(cur, steps, h);
}

function drawOutcome() {
  const s = view.summary;
  const o = $("outcome");
  if (!s) {
    o.textContent = "";
    return;
  }
  const red = s.cost_reduction_percent === null ? "" : `, ${fmt(s.cost_reduction_percent, 2)} % below the expected ${fmt(s.initial_expected_cost, 1)}`;
  o.textContent = `Mission over: ${s.outcome} after ${s.steps} steps, cost ${fmt(s.actual_cost, 2)}${red}; ${s.alerts} alert(s).`;
  o.className = "outcome " + (s.outcome === "crash" ? "bad" : s.outcome === "goal" && !s.alerts ? "good" : "warn");
}

function drawAlerts(steps) {
  const list = clear($("alerts"));
  const alerts = steps.filter((s) => s.alert);
  $("no-alerts").hidden = alerts.length > 0;
  for (const s of alerts) {
    const li = html("li", { "data-kind": s.alert.kind, "data-t": s.t }, null, list);
    html("span", { class: "alert-t" }, `t = ${s.t}`, li);
    html("span", { class: "alert-kind" }, s.alert.kind, li);
    html("span", { class: "alert-message" }, s.alert.message, li);
  }
}

function policyCaption(slice, cur) {
  const p = view.policy;
  if (!p) return "no policy map yet";
  if (!p.doc) return `policy map: ${p.name} is too large to draw here (${p.size} bytes)`;
  const what = p.doc.objective || "policy";
  const none = slice && slice.size === 0 && cur.status === "flying";
  return `policy map: ${what} (${p.name})` + (none ? "; it has no decision at this target and damage" : "");
}

function drawWhere(ctx, h, steps, cur, crash) {
  const actions = ctx.actions || {};
  const colours = manoeuvreColours(ctx.manoeuvres);
  const c = ctx.context || {};
  const grid = c.width !== undefined && c.height !== undefined && cur.state.x !== undefined;
  const enc = c.bands !== undefined && c.horizon !== undefined && cur.state.own !== undefined;
  $("map").hidden = !(grid || enc);
  const doc = view.policy ? view.policy.doc : null;
  let slice = null;
  if (grid) {
    slice = doc ? policySlice(doc, { k: cur.state.k, z1: cur.state.z1, z2: cur.state.z2 }, ["x", "y"]) : null;
    drawGrid($("map"), c, steps, slice, actions, colours, crash ? crash.paths : []);
  } else if (enc) {
    const fixed = { intruder: cur.state.intruder, z1: cur.state.z1, z2: cur.state.z2 };
    slice = doc ? policySlice(doc, fixed, ["own", "t"]) : null;
    drawEncounter($("map"), c, cur.state, slice, actions, colours);
  }
  $("states").hidden = grid;
  if (!grid) stateTable($("states"), h.variables || Object.keys(cur.state), steps);
  $("policy-caption").textContent = grid || enc ? policyCaption(slice, cur) : "";
  const legend = clear($("map-legend"));
  for (const [m, colour] of colours) {
    const item = html("span", { class: "legend-item" }, null, legend);
    html("span", { class: "swatch" }, null, item).style.background = colour;
    item.appendChild(document.createTextNode(m));
  }
}

// The k most probable crash paths of the shown step's plan, from its explanation file: each with its
// exact probability (the product of its transitions' at the step's estimates), its actions and the
// crash state it ends in; and the share of the plan's crash probability they cover.
function drawCrashPaths(cur, crash) {
  const list = clear($("crash-paths"));
  $("crash-paths-empty").hidden = crash !== null;
  $("crash-paths-caption").textContent = "";
  if (!crash) return;
  if (!crash.paths.length) {
    $("crash-paths-caption").textContent =
      `the ${crash.objective || ""} plan at t = ${crash.t} has no crash path: its crash probability is ${fmt(bounds(crash.crash_probability)[0], 6)} (${crash.name})`;
    return;
  }
  const cov = crash.coverage || {};
  const share = cov.share ? `, ${fmt(100 * num(cov.share.value), 4)} % of its crash probability ${fmt(bounds(crash.crash_probability)[0], 6)}` : "";
  $("crash-paths-caption").textContent =
    `the ${crash.paths.length} most probable crash paths of the ${crash.objective || ""} plan at t = ${crash.t} (${crash.name})` +
    `; together ${fmt(bounds(cov.probability)[0], 6)}${share}. ${crash.source || ""}`;
  crash.paths.forEach((p, i) => {
    const prob = bounds(p.probability)[0];
    const li = html("li", { "data-t": crash.t, "data-probability": String(prob) }, null, list);
    html("span", { class: `swatch crash-path-${i % CRASH_COLOURS}` }, null, li);
    const acts = (p.steps || []).map((s) => s.action);
    const end = Object.entries(p.end || {}).map(([k, v]) => `${k}=${v}`).join(", ");
    html("span", { class: "crash-path-probability" }, String(prob), li);
    li.appendChild(document.createTextNode(` in ${(p.steps || []).length} steps: ${acts.join(" ")} -> ${end}`));
  });
}

function row(dl, key, value) {
  html("dt", {}, key, dl);
  html("dd", {}, value, dl);
}

function boundsText(b) {
  const [v, lo, hi] = bounds(b);
  return Number.isNaN(v) ? "–" : `${fmt(v, 6)} [${fmt(lo, 6)}, ${fmt(hi, 6)}]`;
}

function drawDecision(cur) {
  const dl = clear($("decision"));
  const obs = cur.observation;
  if (obs) row(dl, "flown to get here", `${obs.action} (cost ${fmt(obs.cost, 2)}${obs.deviation ? `; planned ${obs.deviation.planned}` : ""})`);
  row(dl, "next manoeuvre", cur.decision ? `${cur.decision.action} (${cur.decision.policy} policy)` : "none");
  const p = cur.plan;
  if (p) {
    row(dl, "verdict", `${p.verdict} (threshold ${p.threshold})`);
    row(dl, "safety of the flown policy", boundsText(p.safety));
    row(dl, "best achievable safety", boundsText(p.max_safety));
    row(dl, "expected cost to go", boundsText(p.expected_cost_to_go));
    if (p.route) row(dl, "how it was decided", p.route + (p.certificate_ok === false ? " (certificate failed)" : ""));
  }
  row(dl, "cost paid", fmt(cur.cumulative_cost, 2));
}

function drawDamage(ctx, cur) {
  const box = clear($("damage"));
  const fail = Number((ctx.damage || {}).failure_level || 1);
  const panels = ["z1", "z2"].filter((z) => cur.state[z] !== undefined);
  for (const z of panels) {
    const level = Number(cur.state[z]);
    const line = html("div", { class: "damage-row" }, null, box);
    html("span", { class: "damage-name" }, `panel ${z}`, line);
    const bar = html("span", { class: "damage-bar" }, null, line);
    const fill = html("span", { class: level >= fail ? "damage-fill failed" : "damage-fill" }, null, bar);
    fill.style.width = `${Math.min(100, (100 * level) / fail)}%`;
    html("span", { class: "damage-level" }, `${level} of ${fail} (failure)`, line);
  }
  const tw = cur.twin;
  if (tw) {
    const dl = html("dl", { class: "twin" }, null, box);
    const pair = (v) => (v ? `(${v.z1}, ${v.z2})` : "–");
    row(dl, "the twin's estimate (sensed)", pair(tw.estimate));
    row(dl, "filtered most probable", pair(tw.filtered_map));
    row(dl, "filtered mean", Array.isArray(tw.filtered_mean) ? `(${tw.filtered_mean.map((v) => fmt(v, 2)).join(", ")})` : "–");
    row(dl, "physical truth (simulated)", pair(tw.truth));
  }
}

function drawPosteriors(h, cur) {
  const box = clear($("posteriors"));
  const truth = (h.settings || {}).source === "simulation" ? (h.settings.true_q || {}) : {};
  for (const name of Object.keys(cur.posteriors || {})) {
    const d = cur.posteriors[name];
    const fig = html("figure", { class: "posterior", "data-parameter": name }, null, box);
    const node = document.createElementNS("http://www.w3.org/2000/svg", "svg");
    fig.appendChild(node);
    const mean = d.alpha / (d.alpha + d.beta);
    const est = num((cur.estimates || {})[name]);
    const tq = num(truth[name]);
    betaChart(node, {
      posterior: d,
      prior: (h.priors || {})[name] || null,
      marks: [
        { x: est, cls: "mark-estimate" },
        { x: mean, cls: "mark-mean" },
        { x: tq, cls: "mark-true" },
      ],
    });
    const cap = `${name}: Be(${fmt(d.alpha, 3)}, ${fmt(d.beta, 3)}), mean ${fmt(mean, 4)}, ${h.settings.estimator} estimate ${fmt(est, 4)}` +
      (Number.isFinite(tq) ? `, true ${fmt(tq, 4)}` : "");
    html("figcaption", {}, cap, fig);
  }
}

function drawSafety(steps, h) {
  const planned = steps.filter((s) => s.plan && typeof s.plan === "object");
  const b = planned.map((s) => bounds(s.plan.safety));
  lineChart($("safety"), {
    xs: planned.map((s) => s.t),
    series: [
      { ys: planned.map((s) => bounds(s.plan.max_safety)[0]), cls: "line-best" },
      { ys: b.map((v) => v[0]), cls: "line-flown", dots: true },
    ],
    bands: [{ lo: b.map((v) => v[1]), hi: b.map((v) => v[2]), cls: "band-flown" }],
    hlines: [{ y: num((h.settings || {}).threshold), cls: "line-threshold" }],
    marks: steps.filter((s) => s.alert).map((s) => s.t),
    fitLow: true,
    y1: 1.002,
    xLabel: "step t",
    yLabel: "P[!crash U goal]",
  });
}

function drawCost(steps) {
  const planned = steps.filter((s) => s.plan && typeof s.plan === "object");
  const togo = new Map(planned.map((s) => [s.t, bounds(s.plan.expected_cost_to_go)]));
  const xs = steps.map((s) => s.t);
  const paid = steps.map((s) => num(s.cumulative_cost));
  const exp = steps.map((s) => (togo.has(s.t) ? togo.get(s.t)[0] : NaN));
  lineChart($("cost"), {
    xs,
    series: [
      { ys: paid, cls: "line-paid", step: true },
      { ys: exp, cls: "line-togo", dots: true },
      { ys: exp.map((v, i) => v + paid[i]), cls: "line-total" },
    ],
    bands: [],
    marks: steps.filter((s) => s.alert).map((s) => s.t),
    y0: 0,
    xLabel: "step t",
    yLabel: "cost",
  });
}

// Records of a later issue (shields, explanations, crash paths): shown as they are logged.
function tree(value, depth = 0) {
  if (value === null || typeof value !== "object") return html("span", { class: "leaf" }, value === null ? "null" : String(value));
  if (depth > 6) return html("span", { class: "leaf" }, "…");
  if (Array.isArray(value)) {
    const ol = html("ol", {});
    value.slice(0, 50).forEach((v) => html("li", {}, null, ol).appendChild(tree(v, depth + 1)));
    if (value.length > 50) html("li", {}, `… ${value.length - 50} more`, ol);
    return ol;
  }
  const dl = html("dl", {});
  for (const [k, v] of Object.entries(value).slice(0, 50)) {
    html("dt", {}, k, dl);
    html("dd", {}, null, dl).appendChild(tree(v, depth + 1));
  }
  return dl;
}

function drawShield(cur, steps, h) {
  const box = clear($("shield"));
  const sh = cur.shield && typeof cur.shield === "object" ? cur.shield : null;
  const keys = ["explanation", "blocked", "crash_paths"].filter((k) => cur[k] !== undefined && cur[k] !== null);
  $("shield-empty").hidden = sh !== null || keys.length > 0;
  if (sh) shieldPart(box, sh, steps, h);
  for (const k of keys) {
    const part = html("div", { class: "shield-part", "data-key": k }, null, box);
    html("h3", {}, k.replace("_", " "), part);
    part.appendChild(tree(cur[k]));
  }
}

// A step's shield record (monitor --pilot): who proposed and who flew, the budget and Q_L of the
// flown action, and every proposal blocked up to the shown step (also drawn on the map).
function shieldPart(box, sh, steps, h) {
  const part = html("div", { class: "shield-part", "data-key": "shield" }, null, box);
  html("h3", {}, "shield", part);
  const dl = html("dl", { id: "shield-now" }, null, part);
  const row = (k, v) => {
    html("dt", {}, k, dl);
    html("dd", { "data-field": k }, v, dl);
  };
  row("pilot", (h.settings || {}).pilot || "–");
  row("budget", fmt(sh.budget, 6));
  row("proposed", sh.proposed === null || sh.proposed === undefined ? "–" : sh.proposed);
  row("allowed", (sh.allowed || []).join(", ") || "none");
  row("flown", sh.flown === null || sh.flown === undefined ? "–" : `${sh.flown} (${sh.by})`);
  row("Q_L of the flown action", fmt(sh.q_lower, 6));
  row("blocked", sh.blocked ? "yes" : "no");
  if (sh.alert) row("guarantee fell", sh.alert.message);
  const blocked = steps.filter((s) => s.shield && s.shield.blocked);
  html("h4", {}, `blocked proposals up to t = ${cur(steps)} (${blocked.length})`, part);
  const list = html("ul", { id: "shield-blocked" }, null, part);
  for (const s of blocked) {
    const b = s.shield;
    html(
      "li",
      { "data-t": s.t, "data-proposed": b.proposed, "data-flown": b.flown },
      `t = ${s.t}: ${b.proposed} blocked at budget ${fmt(b.budget, 4)}; ${b.flown} flown (${b.by}, Q_L ${fmt(b.q_lower, 4)})`,
      list,
    );
  }
}

function cur(steps) {
  return steps.length ? steps[steps.length - 1].t : "–";
}

$("slider").addEventListener("input", () => {
  const s = $("slider");
  view.follow = s.value === s.max;
  $("follow").checked = view.follow;
  schedule();
});
$("follow").addEventListener("change", () => {
  view.follow = $("follow").checked;
  schedule();
});
connect();
connectExplanations();
