// Small DOM helpers: h() builds elements, formatters give one look to numbers and dates.

export function h(tag, props = {}, ...children) {
  const el = tag === "svg" || props.svg ? document.createElementNS("http://www.w3.org/2000/svg", tag) : document.createElement(tag);
  for (const [k, v] of Object.entries(props)) {
    if (v === undefined || v === null || v === false || k === "svg") continue;
    if (k.startsWith("on")) el.addEventListener(k.slice(2), v);
    else if (k === "class") el.setAttribute("class", v);
    else if (k === "dataset") Object.assign(el.dataset, v);
    else if (k in el && !(el instanceof SVGElement)) el[k] = v;
    else el.setAttribute(k, v === true ? "" : v);
  }
  append(el, children);
  return el;
}

// Replace an element's content (arrays and nulls allowed, as in h()).
export function fill(el, ...children) {
  el.replaceChildren();
  append(el, children);
  return el;
}

// Append to an element (arrays and nulls allowed, as in h()).
export function add(el, ...children) {
  append(el, children);
  return el;
}

function append(el, children) {
  for (const c of children.flat(Infinity)) {
    if (c === null || c === undefined || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
}

export const svg = (tag, props = {}, ...children) => h(tag, { ...props, svg: true }, ...children);

export function fmt(value, digits = 4) {
  if (value === null || value === undefined) return "–";
  return Number(value).toFixed(digits);
}

export function signed(value, digits = 4) {
  if (value === null || value === undefined) return "–";
  return (value > 0 ? "+" : value < 0 ? "−" : "") + Math.abs(value).toFixed(digits);
}

export function when(iso) {
  if (!iso) return "–";
  const d = new Date(iso);
  return d.toLocaleString(undefined, { dateStyle: "short", timeStyle: "medium" });
}

export function badge(text, kind = text) {
  return h("span", { class: `badge ${kind ?? ""}` }, text ?? "–");
}

// A job's conformance decision (its features' decisions, uncertainty included) as a badge.
const DECISION_KIND = { conforms: "pass", does_not_conform: "fail", incomplete: "warn", not_proven: "warn" };

export function verdictBadge(job) {
  if (job.status === "failed") return badge("error", "fail");
  if (!job.decision) return badge(job.status === "succeeded" ? "no tolerance" : "–", "");
  return badge(job.decision.replaceAll("_", " "), DECISION_KIND[job.decision]);
}

export const decisionKind = (job) => DECISION_KIND[job.decision] ?? (job.status === "failed" ? "fail" : "");

export function progressBar(job) {
  const pct = Math.round((job.progress ?? 0) * 100);
  return h("span", {},
    h("progress", { max: 100, value: pct, "aria-label": `job ${job.id} progress` }),
    ` ${pct}%`, job.stage && job.status === "running" ? h("span", { class: "muted" }, ` ${job.stage}`) : null);
}

export function table(headers, rows, props = {}) {
  return h("table", props,
    h("thead", {}, h("tr", {}, headers.map((t) => (typeof t === "string" ? h("th", { scope: "col" }, t) : t)))),
    h("tbody", {}, rows));
}

export const FINAL = new Set(["succeeded", "failed", "cancelled"]);
