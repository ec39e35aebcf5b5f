// A campaign page (its missions, each linked to its own page) or a sweep page (its configurations,
// each linked to its campaign), from the listing the server reads out of the folder's files and
// sends again whenever they change.

import { clear, fmt, html } from "./svg.js";

const $ = (id) => document.getElementById(id);
const rel = location.pathname.startsWith("/campaign/") ? location.pathname.slice("/campaign/".length).replace(/\/$/, "") : "";
const link = (prefix, path) => prefix + path.split("/").map(encodeURIComponent).join("/");

function connection(text, cls) {
  const c = $("connection");
  c.textContent = text;
  c.className = "connection " + cls;
}

const percent = (x) => (Number.isFinite(x) ? (100 * x).toFixed(1) : "–");

function rate(r) {
  if (!r || typeof r !== "object") return "–";
  const ci = Array.isArray(r.ci95) ? ` [${percent(r.ci95[0])}, ${percent(r.ci95[1])}]` : "";
  return `${percent(r.rate)} %${ci} (${r.k} of ${r.n})`;
}

function mean(m, unit = "") {
  if (!m || typeof m !== "object") return "–";
  const ci = Array.isArray(m.ci95) ? ` [${fmt(m.ci95[0], 2)}, ${fmt(m.ci95[1], 2)}]` : "";
  return `${fmt(m.mean, 2)}${unit}${ci}`;
}

function stats(s) {
  const dl = clear($("stats"));
  const add = (k, v) => {
    html("dt", {}, k, dl);
    html("dd", {}, v, dl);
  };
  if (!s) {
    add("statistics", "not written yet (the campaign is still being flown)");
    return;
  }
  if (s.runs !== undefined) add("missions", s.runs);
  add("goal rate", rate(s.goal_rate));
  add("crash rate", rate(s.crash_rate));
  add("cost reduction", mean(s.cost_reduction_percent, " %"));
  if (s.actual_cost) add("actual cost", mean(s.actual_cost));
  if (s.runs_with_alerts !== undefined) add("missions with an alert", s.runs_with_alerts);
}

function header(table, names) {
  const tr = html("tr", {}, null, html("thead", {}, null, table));
  for (const n of names) html("th", {}, n, tr);
  return html("tbody", {}, null, table);
}

function campaign(doc) {
  $("title").textContent = `campaign ${doc.scenario}`;
  $("list-title").textContent = `Missions (${doc.missions.length})`;
  const st = doc.settings || {};
  $("about").textContent = st.estimator ? `${st.estimator} estimate, ${st.mode} mode, threshold ${st.threshold}` : "";
  stats(doc.statistics);
  const table = clear($("listing"));
  $("empty").hidden = doc.missions.length > 0;
  const body = header(table, ["mission", "seed", "steps", "outcome", "alerts", "cost", "cost reduction"]);
  for (const m of doc.missions) {
    const tr = html("tr", { "data-log": m.log }, null, body);
    html("a", { href: link("/mission/", m.log) }, m.name, html("td", {}, null, tr));
    html("td", { class: "n" }, m.seed ?? "–", tr);
    html("td", { class: "n" }, m.steps ?? "–", tr);
    const out = m.outcome || (m.status ? `${m.status} (in flight)` : "–");
    html("td", { class: m.outcome ? `outcome-${m.outcome}` : "" }, m.problem ? `${out}; ${m.problem}` : out, tr);
    html("td", { class: "n" }, m.alerts ?? "–", tr);
    html("td", { class: "n" }, fmt(m.cost, 2), tr);
    html("td", { class: "n" }, m.cost_reduction_percent === undefined ? "–" : `${fmt(m.cost_reduction_percent, 2)} %`, tr);
  }
}

function sweep(doc) {
  $("title").textContent = `sweep ${doc.scenario}`;
  $("stats-title").textContent = "Swept";
  const dl = clear($("stats"));
  for (const a of doc.axes || []) {
    html("dt", {}, a.field, dl);
    html("dd", {}, (a.values || []).join(", "), dl);
  }
  if (doc.runs) {
    html("dt", {}, "missions per configuration", dl);
    html("dd", {}, doc.runs, dl);
  }
  $("list-title").textContent = `Configurations (${doc.configurations.length})`;
  $("about").textContent = "one campaign per configuration";
  const table = clear($("listing"));
  $("empty").hidden = doc.configurations.length > 0;
  const body = header(table, ["configuration", "missions", "goal rate", "crash rate", "cost reduction", "exit code"]);
  for (const c of doc.configurations) {
    const tr = html("tr", { "data-folder": c.folder }, null, body);
    const cell = html("td", {}, null, tr);
    if (c.folder) html("a", { href: link("/campaign/", c.folder) + "/" }, c.name, cell);
    else cell.textContent = c.name;
    const s = c.statistics || {};
    html("td", { class: "n" }, c.missions, tr);
    html("td", {}, rate(s.goal_rate), tr);
    html("td", {}, rate(s.crash_rate), tr);
    html("td", {}, mean(s.cost_reduction_percent, " %"), tr);
    html("td", { class: "n" }, c.exit_code ?? "–", tr);
  }
}

function show(doc) {
  $("where").textContent = doc.folder || "the served folder";
  document.title = `${doc.kind} ${doc.scenario} · twinguard`;
  if (doc.kind === "sweep") sweep(doc);
  else campaign(doc);
}

$("up").hidden = !rel;
const es = new EventSource("/events/folder/" + rel);
es.addEventListener("open", () => connection("live", "live"));
es.addEventListener("listing", (e) => show(JSON.parse(e.data)));
es.addEventListener("closed", () => {
  es.close();
  connection("server stopped", "stopped");
});
es.addEventListener("error", () => {
  if (es.readyState !== EventSource.CLOSED) connection("reconnecting…", "waiting");
});
