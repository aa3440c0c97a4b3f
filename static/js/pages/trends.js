// Trends: a run chart of one feature of one recipe, with its tolerance band and capability.
import { api, qs } from "../api.js";
import { runChart } from "../charts.js";
import { add, fmt, h, table, when } from "../dom.js";

const WINDOWS = [10, 25, 50, 100, 250, 1000];

export async function render(main, { query }) {
  const recipes = await api("/recipes");
  const names = [...new Set(recipes.map((r) => r.name))];
  // default: the newest recipe with toleranced features
  const newest = [...recipes].sort((a, b) => b.created_at.localeCompare(a.created_at)).find((r) => r.features.length);
  const recipe = query.get("recipe") || newest?.name || names[0];
  const features = [...new Set(recipes.filter((r) => r.name === recipe).flatMap((r) => r.features.map((f) => f.name)))];
  const feature = query.get("feature") && features.includes(query.get("feature")) ? query.get("feature") : features[0];
  const limit = Number(query.get("limit")) || 50;
  const from = query.get("from") ?? "", to = query.get("to") ?? "";
  const form = h("form", { class: "filters", onsubmit: (e) => {
    e.preventDefault();
    location.hash = `#/trends${qs(Object.fromEntries(new FormData(form)))}`;
  } },
  h("label", {}, "Recipe", h("select", { name: "recipe", onchange: () => form.requestSubmit() },
    names.map((n) => h("option", { value: n, selected: n === recipe }, n)))),
  h("label", {}, "Feature", h("select", { name: "feature" }, features.map((f) => h("option", { value: f, selected: f === feature }, f)))),
  h("label", {}, "Last jobs", h("select", { name: "limit" }, WINDOWS.map((n) => h("option", { value: n, selected: n === limit }, n)))),
  h("label", {}, "From", h("input", { type: "date", name: "from", value: from })),
  h("label", {}, "To", h("input", { type: "date", name: "to", value: to })),
  h("button", { type: "submit" }, "Show"));
  add(main, h("h1", {}, "Trends"), form);
  if (!recipe || !feature) {
    add(main, h("p", { class: "muted" }, "No recipe with toleranced features yet."));
    return null;
  }
  const t = await api(`/trends${qs({
    recipe, feature, limit,
    created_after: from ? new Date(`${from}T00:00:00`).toISOString() : "",
    created_before: to ? new Date(`${to}T23:59:59.999`).toISOString() : "",
  })}`);
  const c = t.capability;
  const unit = t.unit ?? "";
  const stat = (label, value) => h("div", {}, h("span", { class: "muted" }, label), h("b", {}, value));
  add(main, h("h2", {}, `${recipe} · ${feature}`),
    t.points.length < 2 ? h("p", { class: "banner info" }, `Only ${t.points.length} finished job(s) in this window: a run chart needs two.`) : [
      h("div", { class: "stats", id: "capability" },
        stat("n", c.n), stat("mean", `${fmt(c.mean)} ${unit}`), stat("σ", `${fmt(c.sigma)} ${unit}`),
        stat("Cp", fmt(c.cp, 2)), stat("Cpk", fmt(c.cpk, 2)), stat("LSL", c.lsl === null ? "none" : `${fmt(c.lsl)} ${unit}`), stat("USL", c.usl === null ? "none" : `${fmt(c.usl)} ${unit}`),
        c.not_measured ? stat("not measured", c.not_measured) : null),
      h("figure", {}, runChart(t.points, c, unit),
        h("figcaption", {}, "Green band: tolerance of the newest recipe version; dashed: mean ± 3σ; red points out of tolerance.")),
      h("h3", {}, "Out of tolerance"),
      outOfTolerance(t.points, unit)]);
  return null;
}

function outOfTolerance(points, unit) {
  const bad = points.filter((p) => p.passed === false);
  if (!bad.length) return h("p", { class: "muted" }, "None in this window.");
  return table(["Job", "Part serial", "Created", "Measured"], bad.map((p) => h("tr", { class: "row-fail" },
    h("td", {}, h("a", { href: `#/jobs/${p.job_id}` }, `#${p.job_id}`)), h("td", {}, p.part_serial ?? "–"),
    h("td", {}, when(p.created_at)), h("td", { class: "num" }, p.measured === null ? "not measured" : `${fmt(p.measured)} ${unit}`))));
}
