// Building the page: every element is created here and every text set with textContent, so nothing
// the log holds is ever parsed as markup.

const SVG_NS = "http://www.w3.org/2000/svg";

export function svg(name, attrs = {}, parent = null) {
  const node = document.createElementNS(SVG_NS, name);
  for (const [k, v] of Object.entries(attrs)) {
    if (v !== null && v !== undefined) node.setAttribute(k, String(v));
  }
  if (parent) parent.appendChild(node);
  return node;
}

export function svgText(parent, x, y, text, attrs = {}) {
  const node = svg("text", { x, y, ...attrs }, parent);
  node.textContent = String(text);
  return node;
}

export function html(tag, attrs = {}, text = null, parent = null) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === null || v === undefined || v === false) continue;
    if (k === "class") node.className = String(v);
    else node.setAttribute(k, String(v));
  }
  if (text !== null && text !== undefined) node.textContent = String(text);
  if (parent) parent.appendChild(node);
  return node;
}

export function clear(node) {
  while (node.firstChild) node.removeChild(node.firstChild);
  return node;
}

// A number of the log: JSON numbers, or "inf" / "-inf" / "nan" as strict JSON writes them.
export function num(v) {
  if (typeof v === "number") return v;
  if (v === "inf") return Infinity;
  if (v === "-inf") return -Infinity;
  return NaN;
}

export function fmt(v, digits = 4) {
  const x = num(v);
  if (Number.isNaN(x)) return "–";
  if (!Number.isFinite(x)) return x > 0 ? "∞" : "−∞";
  if (x !== 0 && (Math.abs(x) < 1e-3 || Math.abs(x) >= 1e6)) return x.toExponential(2);
  return Number(x.toFixed(digits)).toString();
}

export function bounds(b) {
  if (!b || typeof b !== "object") return [NaN, NaN, NaN];
  return [num(b.value), num(b.lower), num(b.upper)];
}

// One colour per manoeuvre: those sharing a damage parameter share a hue (gentle blues, aggressive
// reds in the bundled scenarios), as in the static report.
const HUES = [
  ["#2b7bba", "#6aaed6", "#08519c"],
  ["#d6403a", "#f4866a", "#99000d"],
  ["#2e9148", "#74c476", "#00441b"],
  ["#7a51a8", "#9e9ac8", "#3f007d"],
];

export function manoeuvreColours(manoeuvres) {
  const groups = new Map();
  for (const m of manoeuvres || []) {
    const key = String(m.parameter);
    if (!groups.has(key)) groups.set(key, []);
    groups.get(key).push(String(m.name));
  }
  const out = new Map();
  let g = 0;
  for (const names of groups.values()) {
    const hue = HUES[Math.min(g, HUES.length - 1)];
    names.forEach((n, i) => out.set(n, hue[i % hue.length]));
    g += 1;
  }
  return out;
}
