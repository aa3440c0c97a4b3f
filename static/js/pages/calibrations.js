// Calibrations: the sessions of every rig, and a form for a new one.
import { api } from "../api.js";
import { driftChart } from "../charts.js";
import { add, badge, fmt, h, table, when } from "../dom.js";
import { fieldErrors } from "../forms.js";
import { showError } from "../notify.js";
import { driftKind } from "./calibration.js";

const MODES = ["mono", "stereo", "multi", "reference_plane"];
const MODELS = ["pinhole", "pinhole_k3", "rational", "fisheye"];
const TARGETS = ["chessboard", "circles", "asymmetric_circles", "charuco"];

export async function render(main) {
  const [cals, rigs] = await Promise.all([api("/calibrations"), api("/rigs")]);
  const rigName = Object.fromEntries(rigs.map((r) => [r.id, r.name]));
  const rows = [...cals].reverse().map((c) => h("tr", {},
    h("td", {}, h("a", { href: `#/calibrations/${c.id}` }, `#${c.id}`)),
    h("td", {}, c.name, c.is_active ? [" ", badge("active")] : null),
    h("td", {}, rigName[c.rig_id] ?? c.rig_id), h("td", {}, c.mode), h("td", {}, c.camera_model),
    h("td", {}, c.source), h("td", {}, badge(c.status)), h("td", {}, c.verdict ? badge(c.verdict) : "–"),
    h("td", {}, when(c.created_at))));
  add(main, h("h1", {}, "Calibrations"),
    cals.length ? table(["#", "Name", "Rig", "Mode", "Model", "Source", "Status", "Verdict", "Created"], rows, { id: "calibrations" })
      : h("p", { class: "muted" }, "No calibrations yet."),
    rigs.length ? history(rigs) : null,
    h("h2", {}, "New calibration session"), newSession(rigs));
  return null;
}

// A rig's calibrations over time: age, verdict, and the drift its checks found.
function history(rigs) {
  const out = h("div", { id: "history-body" });
  const pick = h("select", { id: "history-rig", onchange: () => show(pick.value) },
    rigs.map((r) => h("option", { value: r.id }, r.name)));
  async function show(rigId) {
    try {
      const d = await api(`/rigs/${rigId}/calibration-history`);
      const checks = d.calibrations.flatMap((c) => c.checks);
      const state = d.health.state;
      out.replaceChildren(
        h("p", { class: `banner ${state === "ok" ? "pass" : state === "drifting" ? "fail" : "warn"}`, id: "history-state" },
          badge(state, state === "ok" ? "pass" : state === "drifting" ? "fail" : "warn"), " ", d.health.message),
        h("p", { class: "muted" }, `Alarm limit ${d.alarm_px} px; stale after ${d.max_age_days} days without a stable check.`),
        d.calibrations.length ? table(["#", "Name", "Created", "Age (days)", "Verdict", "Checks", "Last check"],
          [...d.calibrations].reverse().map((c) => {
            const last = c.checks.at(-1);
            return h("tr", {}, h("td", {}, h("a", { href: `#/calibrations/${c.id}` }, `#${c.id}`)),
              h("td", {}, c.name, c.is_active ? [" ", badge("active")] : null), h("td", {}, when(c.created_at)),
              h("td", {}, c.age_days.toFixed(1)), h("td", {}, c.verdict ? badge(c.verdict) : "–"), h("td", {}, c.checks.length),
              h("td", {}, last ? [badge(last.verdict, driftKind(last.verdict)), ` ${fmt(last.drift_px, 3)} px, ${when(last.created_at)}`] : "–"));
          }), { id: "history-table" }) : h("p", { class: "muted" }, "No calibrations of this rig yet."),
        checks.length ? h("figure", {}, driftChart(checks, d.alarm_px, d.calibrations),
          h("figcaption", {}, "Drift found by each check, against the alarm limit")) : null);
    } catch (err) {
      showError(err, "The rig's calibration history could not be loaded");
    }
  }
  show(rigs[0].id);
  return h("section", { class: "card", id: "history" }, h("h2", {}, "Calibration history"),
    h("label", {}, "Rig ", pick), out);
}

function newSession(rigs) {
  const num = (name, value, extra = {}) => h("input", { name, type: "number", value, step: "any", ...extra });
  const form = h("form", { class: "card", id: "new-calibration", onsubmit: async (e) => {
    e.preventDefault();
    const d = Object.fromEntries(new FormData(form));
    const target = { kind: d.kind, cols: Number(d.cols), rows: Number(d.rows), pitch_mm: Number(d.pitch_mm),
      thickness_mm: Number(d.thickness_mm || 0) };
    if (d.dot_radius_mm) target.dot_radius_mm = Number(d.dot_radius_mm);
    const options = { fix_principal_point: Boolean(d.fix_principal_point), fix_aspect_ratio: Boolean(d.fix_aspect_ratio),
      zero: ["k3", "tangential"].filter((t) => d[`zero_${t}`]) };
    errors.clear();
    try {
      const cal = await api("/calibrations", { method: "POST", json: {
        rig_id: Number(d.rig_id), name: d.name, mode: d.mode, camera_model: d.camera_model, target, options } });
      location.hash = `#/calibrations/${cal.id}`;
    } catch (err) {
      errors.show(err);
    }
  } },
  h("div", { class: "filters" },
    h("label", {}, "Rig", h("select", { name: "rig_id" }, rigs.map((r) => h("option", { value: r.id }, r.name)))),
    h("label", {}, "Name", h("input", { name: "name", required: true, placeholder: "weekly check", dataset: { field: "name" } })),
    h("label", {}, "Mode", h("select", { name: "mode" }, MODES.map((m) => h("option", { value: m }, m)))),
    h("label", {}, "Camera model", h("select", { name: "camera_model" }, MODELS.map((m) => h("option", { value: m, selected: m === "pinhole_k3" }, m))))),
  h("h3", {}, "Target"),
  h("div", { class: "filters" },
    h("label", {}, "Kind", h("select", { name: "kind" }, TARGETS.map((t) => h("option", { value: t }, t)))),
    h("label", {}, "Columns (inner corners / dots)", num("cols", 9, { dataset: { field: "target.cols" } })),
    h("label", {}, "Rows", num("rows", 6, { dataset: { field: "target.rows" } })),
    h("label", {}, "Pitch mm", num("pitch_mm", 25, { dataset: { field: "target.pitch_mm" } })),
    h("label", {}, "Thickness mm", num("thickness_mm", 0, { dataset: { field: "target.thickness_mm" } })),
    h("label", {}, "Dot radius mm (circle grids)", num("dot_radius_mm", "", { dataset: { field: "target.dot_radius_mm" } }))),
  h("h3", {}, "Held instead of estimated"),
  h("div", { class: "filters", dataset: { field: "options" } },
    ...[["fix_principal_point", "Principal point at the image centre"], ["fix_aspect_ratio", "Square pixels (fy = fx)"],
      ["zero_k3", "k3 = 0"], ["zero_tangential", "No tangential distortion (p1 = p2 = 0)"]]
      .map(([name, text]) => h("label", { class: "inline" }, h("input", { type: "checkbox", name }), ` ${text}`))),
  h("div", { class: "actions" }, h("button", { type: "submit" }, "Create session")));
  const errors = fieldErrors(form);
  return form;
}
