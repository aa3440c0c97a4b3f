// New job: recipe, rig and calibration; images per camera role, checked before upload; the
// files the recipe's pipeline takes besides them (a robot's log), one input per kind.
import { api, upload } from "../api.js";
import { add, h } from "../dom.js";
import { dropZone } from "../dropzone.js";

export async function render(main, { query }) {
  const [recipes, rigs, pipelines, calibrations] = await Promise.all([
    api("/recipes"), api("/rigs"), api("/pipelines"), api("/calibrations"),
  ]);
  const latest = [...recipes].reverse().filter((r, i, all) => all.findIndex((o) => o.name === r.name) === i);
  const byPipeline = Object.fromEntries(pipelines.map((p) => [p.name, p]));
  const recipeSel = h("select", { name: "recipe_id", id: "recipe", required: true },
    latest.map((r) => h("option", { value: r.id, selected: String(r.id) === query.get("recipe") }, `${r.name} v${r.version} (${r.pipeline})`)));
  const rigSel = h("select", { name: "rig_id", id: "rig", required: true },
    rigs.map((r) => h("option", { value: r.id, selected: String(r.id) === query.get("rig") }, `${r.name} (${r.cameras.length} camera${r.cameras.length > 1 ? "s" : ""})`)));
  const calSel = h("select", { name: "calibration_id", id: "calibration" });
  const serial = h("input", { name: "part_serial", id: "part-serial", placeholder: "e.g. SN-1042" });
  const lot = h("input", { name: "lot", placeholder: "optional" });
  const zones = h("div", { class: "grid", id: "zones" });
  const fileSlots = h("div", { id: "file-slots" });
  const summary = h("div", { class: "field-error", role: "alert", id: "form-error" });
  const submit = h("button", { type: "submit", id: "submit" }, "Upload and measure");
  const stationNote = h("p", { class: "muted", id: "station-note", hidden: true });
  const sent = h("progress", { max: 100, value: 0, hidden: true, "aria-label": "upload progress" });
  let roles = [];
  let fileInputs = [];

  const recipe = () => recipes.find((r) => String(r.id) === recipeSel.value);
  const rig = () => rigs.find((r) => String(r.id) === rigSel.value);

  function drawRig() {
    const r = rig();
    calSel.replaceChildren(h("option", { value: "" }, "the rig's active calibration"),
      ...calibrations.filter((c) => c.rig_id === r?.id && c.status === "succeeded")
        .map((c) => h("option", { value: c.id }, `#${c.id} ${c.name}${c.is_active ? " (active)" : ""}${c.verdict ? ` — ${c.verdict}` : ""}`)));
    roles = (r?.cameras ?? []).map((c) => ({ role: c.role, zone: dropZone(c.role, { onChange: check, hint: `${c.width} × ${c.height} px` }) }));
    zones.replaceChildren(...roles.map((z) => h("div", {}, z.zone.el)));
    check();
  }

  // One file input per kind the pipeline takes (GET /pipelines: needs.files), each optional.
  function drawFiles() {
    const slots = byPipeline[recipe()?.pipeline]?.needs.files ?? [];
    fileInputs = slots.map((s) => ({ slot: s, input: h("input", { type: "file", id: `file-${s.kind}`, onchange: check }) }));
    fileSlots.replaceChildren(...(slots.length ? [h("h2", {}, "Files"), h("div", { class: "filters" },
      fileInputs.map((f) => h("label", { for: `file-${f.slot.kind}` }, f.slot.description, f.input)))] : []));
  }

  // What the pipeline declares it needs (GET /pipelines: needs): its image count, its
  // number of cameras, and for a multi-station or sequence pipeline as many images (stations,
  // frames) for every camera. The server checks the same at submission.
  function check() {
    const p = byPipeline[recipe()?.pipeline];
    const needs = p?.needs;
    const counts = roles.map((z) => z.zone.files().length);
    const grouped = needs?.grouping === "stations" || needs?.grouping === "sequence";
    const word = needs?.grouping === "stations" ? "station" : "frame";
    stationNote.hidden = !grouped;
    stationNote.textContent = grouped
      ? `${p.name} measures ${word === "station" ? "the part at several stations" : "a sequence of frames"}: the first image of each camera is ${word} 0, the second ${word} 1, and so on (in the order shown).`
      : "";
    const total = counts.reduce((a, b) => a + b, 0);
    const used = roles.filter((z, i) => counts[i] > 0);
    const usedCounts = counts.filter((c) => c > 0);
    const rigTooSmall = Boolean(p) && roles.length < needs.cameras;
    let problem = "";
    if (!p) problem = "Choose a recipe.";
    else if (rigTooSmall) {
      problem = `${p.name} measures with ${needs.cameras} cameras; this rig has ${roles.length}.`;
    } else if (total === 0) problem = "Add the part's images.";
    else if (total < needs.min_images || total > needs.max_images) {
      problem = `${p.name} takes ${needs.min_images === needs.max_images ? needs.min_images : `${needs.min_images} to ${needs.max_images}`} image(s); ${total} added.`;
    } else if (used.length < needs.cameras && roles.length === needs.cameras) {
      const missing = roles.filter((z, i) => counts[i] === 0).map((z) => z.role);
      problem = `Every camera needs its image: none for ${missing.join(", ")}.`;
    } else if (used.length !== needs.cameras) {
      problem = `${p.name} measures with ${needs.cameras} camera(s); images of ${used.length} added (${used.map((z) => z.role).join(", ")}).`;
    } else if (grouped && new Set(usedCounts).size > 1) {
      problem = `One image per ${word} for every camera: ${used.map((z, i) => `${z.role} has ${usedCounts[i]}`).join(", ")}.`;
    } else {
      const big = fileInputs.find((f) => f.input.files[0]?.size > f.slot.max_bytes);
      if (big) problem = `${big.input.files[0].name} is larger than the ${big.slot.max_bytes} bytes a ${big.slot.kind} file may have.`;
    }
    summary.textContent = total === 0 && !rigTooSmall ? "" : problem;
    submit.disabled = Boolean(problem);
    return !problem;
  }

  const form = h("form", { class: "card", id: "new-job", onsubmit: async (e) => {
    e.preventDefault();
    if (!check()) return;
    const data = new FormData();
    data.set("recipe_id", recipeSel.value);
    data.set("rig_id", rigSel.value);
    if (calSel.value) data.set("calibration_id", calSel.value);
    if (serial.value) data.set("part_serial", serial.value);
    if (lot.value) data.set("lot", lot.value);
    data.set("requester", "dashboard");
    const grouping = byPipeline[recipe()?.pipeline]?.needs.grouping;
    for (const z of roles) {
      z.zone.files().forEach((f, group) => {
        data.append("images", f, f.name);
        data.append("roles", z.role);
        if (grouping !== "frames") data.append("groups", String(group));
      });
    }
    for (const f of fileInputs) {
      const file = f.input.files[0];
      if (!file) continue;
      data.append("files", file, file.name);
      data.append("file_kinds", f.slot.kind);
    }
    submit.disabled = true;
    sent.hidden = false;
    summary.textContent = "";
    try {
      const job = await upload("/jobs/upload", data, (f) => { sent.value = Math.round(f * 100); });
      location.hash = `#/jobs/${job.id}`;
    } catch (err) {
      summary.textContent = `Upload refused: ${err.message}`;
      const bad = roles.find((z) => z.zone.files().some((f) => err.message.includes(f.name)));
      bad?.zone.setError(err.message);
      submit.disabled = false;
      sent.hidden = true;
    }
  } },
  h("div", { class: "filters" },
    h("label", { for: "recipe" }, "Recipe", recipeSel), h("label", {}, "Rig", rigSel),
    h("label", {}, "Calibration", calSel), h("label", {}, "Part serial", serial), h("label", {}, "Lot", lot)),
  h("h2", {}, "Images per camera"), stationNote, zones, fileSlots,
  h("div", { class: "actions" }, submit, sent, summary));
  // The rig this recipe ran on last is the likely one.
  async function rigOfRecipe() {
    const [asked, rigBefore] = [recipeSel.value, rigSel.value];
    const page = await api(`/jobs?recipe_id=${asked}&limit=1`).catch(() => null);
    if (recipeSel.value !== asked || rigSel.value !== rigBefore) return; // the user chose meanwhile
    const used = page?.items[0]?.rig_id;
    if (used && String(used) !== rigSel.value && rigs.some((r) => r.id === used)) {
      rigSel.value = String(used);
      drawRig();
    }
    check();
  }
  recipeSel.addEventListener("change", drawFiles);
  recipeSel.addEventListener("change", rigOfRecipe);
  rigSel.addEventListener("change", drawRig);
  add(main, h("h1", {}, "New job"), recipes.length && rigs.length ? form
    : h("p", { class: "banner warn" }, "A job needs a recipe and a rig: create them first (Recipes, or the API docs)."));
  drawFiles();
  drawRig();
  if (!query.get("rig")) await rigOfRecipe();
  return null;
}

