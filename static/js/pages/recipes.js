// Recipes: every version with its features and tolerances; a new version from a form whose
// parameters are JSON, with the API's validation errors next to their fields.
import { api } from "../api.js";
import { add, fmt, h, signed, table, when } from "../dom.js";
import { fieldErrors } from "../forms.js";
import { removeButton } from "../retire.js";

export async function render(main, { id }) {
  const [recipes, pipelines] = await Promise.all([api("/recipes"), api("/pipelines")]);
  const current = id ? recipes.find((r) => r.id === id) ?? (await api(`/recipes/${id}`)) : recipes.at(-1);
  add(main, h("h1", {}, "Recipes"),
    h("div", { class: "grid" },
      h("section", {}, h("h2", {}, "All versions"), list(recipes, current)),
      current ? h("section", { class: "card", id: "recipe" }, detail(current)) : h("p", { class: "muted" }, "No recipes yet.")),
    h("h2", { id: "editor-title" }, current ? `New version of ${current.name}` : "New recipe"),
    editor(current, pipelines));
  return null;
}

function list(recipes, current) {
  return table(["Recipe", "Version", "Pipeline", "Features", "Created"], [...recipes].reverse().map((r) => h("tr",
    { class: r.id === current?.id ? "row-pass" : "" },
    h("td", {}, h("a", { href: `#/recipes/${r.id}`, "aria-current": r.id === current?.id ? "true" : null }, r.name)),
    h("td", {}, `v${r.version}`), h("td", {}, r.pipeline), h("td", {}, r.features.length), h("td", {}, when(r.created_at)))));
}

// Back to the list, drawn again (the hash may already be #/recipes).
function showList() {
  if (location.hash === "#/recipes") window.dispatchEvent(new HashChangeEvent("hashchange"));
  else location.hash = "#/recipes";
}

function detail(r) {
  return [h("h2", {}, `${r.name} v${r.version}`), r.description ? h("p", {}, r.description) : null,
    h("p", { class: "muted" }, `pipeline ${r.pipeline} ${r.pipeline_version}`,
      " · ", h("a", { href: `#/new?recipe=${r.id}` }, "measure with it"),
      " · ", h("a", { href: `#/trends?recipe=${encodeURIComponent(r.name)}` }, "trends"), " ",
      removeButton(`/recipes/${r.id}`, `${r.name} v${r.version}`, showList)),
    table(["Feature", h("th", { class: "num" }, "Nominal"), h("th", { class: "num" }, "Lower"), h("th", { class: "num" }, "Upper"), "Unit"],
      r.features.map((f) => h("tr", {}, h("th", { scope: "row" }, f.name), h("td", { class: "num" }, fmt(f.nominal)),
        h("td", { class: "num" }, f.lower_tol === null ? "none" : signed(f.lower_tol)),
        h("td", { class: "num" }, f.upper_tol === null ? "none" : signed(f.upper_tol)), h("td", {}, f.unit))),
      { id: "recipe-features" }),
    h("h3", {}, "Parameters"), h("pre", { class: "mono card params" }, compactJson(r.params))];
}

function editor(base, pipelines) {
  const features = h("tbody", {});
  const addFeature = (f = { name: "", nominal: 0, lower_tol: 0, upper_tol: 0 }) => {
    const i = features.children.length;
    const cell = (key, type = "number") => h("td", {}, h("input", {
      name: key, type, step: "any", value: f[key] ?? "", placeholder: type === "number" ? "none" : "", "aria-label": `feature ${i + 1} ${key}`, dataset: { field: `features.${i}.${key}` },
    }));
    features.append(h("tr", {}, cell("name", "text"), cell("nominal"), cell("lower_tol"), cell("upper_tol"),
      h("td", {}, h("button", { type: "button", class: "secondary", onclick: (e) => e.target.closest("tr").remove() }, "Remove"))));
  };
  (base?.features ?? []).forEach(addFeature);
  const params = h("textarea", { name: "params", id: "params", spellcheck: false, dataset: { field: "params" },
    "aria-label": "Pipeline parameters (JSON)" }, compactJson(base?.params ?? {}));
  const picker = ringPicker(params, (err) => errors.show(err));
  picker.hidden = (base?.pipeline ?? pipelines[0]?.name) !== "flange_pose";
  const form = h("form", { class: "card", id: "recipe-editor", onsubmit: async (e) => {
    e.preventDefault();
    errors.clear();
    let parsed;
    try {
      parsed = JSON.parse(params.value);
    } catch (err) {
      errors.show({ message: "The parameters are not valid JSON", fields: [{ field: "params", message: err.message }] });
      return;
    }
    const d = new FormData(form);
    const body = {
      name: d.get("name"), pipeline: d.get("pipeline"), description: d.get("description"), params: parsed,
      features: [...features.children].map((tr) => {
        const v = (k) => tr.querySelector(`[name=${k}]`).value;
        const limit = (k) => (v(k).trim() === "" ? null : Number(v(k)));  // empty: no limit on that side
        return { name: v("name"), nominal: Number(v("nominal")), lower_tol: limit("lower_tol"), upper_tol: limit("upper_tol") };
      }),
    };
    try {
      const created = await api("/recipes", { method: "POST", json: body });
      location.hash = `#/recipes/${created.id}`;
    } catch (err) {
      // Parameter errors name fields inside params ("regions.0.size_mm"): prefix them.
      const fields = (err.fields ?? []).map((f) => (err.code === "invalid_params" && !f.field.startsWith("features.")
        ? { ...f, field: `params.${f.field}` } : f));
      errors.show({ message: err.message, fields });
    }
  } },
  h("div", { class: "filters" },
    h("label", {}, "Name", h("input", { name: "name", required: true, value: base?.name ?? "", dataset: { field: "name" } })),
    h("label", {}, "Pipeline", h("select", { name: "pipeline", dataset: { field: "pipeline" },
      onchange: (e) => { picker.hidden = e.target.value !== "flange_pose"; } },
      pipelines.map((p) => h("option", { value: p.name, selected: p.name === base?.pipeline }, `${p.name} ${p.version}`)))),
    h("label", { style: "flex: 1" }, "Description", h("input", { name: "description", value: base?.description ?? "" }))),
  h("h3", {}, "Features and tolerances (deviation limits, same unit)"),
  h("table", { id: "feature-editor" }, h("thead", {}, h("tr", {},
    ["Name", "Nominal", "Lower tol", "Upper tol", ""].map((t) => h("th", { scope: "col" }, t)))), features),
  h("p", {}, h("button", { type: "button", class: "secondary", onclick: () => addFeature() }, "Add feature")),
  h("h3", {}, "Parameters (JSON)"), params, picker,
  h("div", { class: "actions" }, h("button", { type: "submit", id: "save-recipe" }, "Save as new version")));
  const errors = fieldErrors(form, params);
  return form;
}

// A flange_pose recipe's ring colour: a click on the ring in one image gives HSV thresholds
// (POST /pipelines/flange_pose/propose-thresholds), which a button writes into the parameters.
function ringPicker(params, showError) {
  let file = null;
  const image = h("img", { id: "ring-image", class: "capture", style: "cursor: crosshair",
    alt: "The chosen image: click on the ring", onclick: (e) => propose(e) });
  const shown = h("div", {});  // the image, once one is chosen
  const out = h("div", { id: "ring-result" });
  const input = h("input", { type: "file", id: "ring-file", accept: "image/png,image/jpeg,image/bmp", onchange: () => {
    file = input.files[0];
    if (!file) return;
    URL.revokeObjectURL(image.src);
    image.src = URL.createObjectURL(file);
    shown.replaceChildren(image);
    out.replaceChildren(h("p", { class: "muted" }, "Click on the ring in the image."));
  } });

  async function propose(e) {
    if (!image.naturalWidth) return;  // not decoded yet
    // the click in the image's own pixels (it is shown reduced to fit)
    const x = Math.min(image.naturalWidth - 1, Math.floor((e.offsetX / image.clientWidth) * image.naturalWidth));
    const y = Math.min(image.naturalHeight - 1, Math.floor((e.offsetY / image.clientHeight) * image.naturalHeight));
    const data = new FormData();
    data.append("image", file, file.name);
    data.append("x", x);
    data.append("y", y);
    out.replaceChildren(h("p", { class: "muted" }, `Proposing thresholds from (${x}, ${y}) px…`));
    try {
      const r = await api("/pipelines/flange_pose/propose-thresholds", { method: "POST", form: data });
      const written = h("span", { class: "muted", role: "status" });
      out.replaceChildren(
        h("p", { class: r.ring_found ? "" : "field-error", role: "status", id: "ring-verdict" }, r.ring_found
          ? "The ring is found with these thresholds: its two ellipses are drawn in green."
          : `No ring is found with these thresholds: ${r.ring_problem}`),
        h("p", { class: "mono", id: "ring-thresholds" }, `hsv_lower [${r.hsv_lower.join(", ")}], hsv_upper [${r.hsv_upper.join(", ")}]`),
        h("p", { class: "muted" }, `They select ${r.mask_area_px} px (tinted blue), ${r.marked_area_px} px of them in the patch clicked.`),
        h("p", { class: "actions" }, h("button", { type: "button", id: "use-thresholds", onclick: () => use(r, written) }, "Use these thresholds"), written),
        h("img", { src: r.preview, id: "ring-preview", class: "capture", alt: "What the thresholds select, and the ring found" }));
    } catch (err) {
      out.replaceChildren(h("p", { class: "field-error", role: "alert" }, `No thresholds from (${x}, ${y}) px: ${err.message}`));
    }
  }

  function use(r, written) {
    let current;
    try {
      current = JSON.parse(params.value || "{}");
    } catch (err) {
      showError({ message: "The parameters are not valid JSON: correct them, then use the thresholds", fields: [{ field: "params", message: err.message }] });
      return;
    }
    params.value = compactJson({ ...current, hsv_lower: r.hsv_lower, hsv_upper: r.hsv_upper });
    written.textContent = "Written into the parameters; save to keep them.";
  }

  return h("section", { class: "card", id: "ring-picker" }, h("h3", {}, "Pick the ring's colour"),
    h("p", { class: "muted" }, "Choose a colour capture of the flange (PNG, JPEG or BMP) and click on its coloured ring: the thresholds proposed, and what they select, are shown here. Nothing is stored."),
    h("label", {}, "Image ", input), h("div", { class: "grid" }, shown, out));
}

// Indented JSON with arrays of plain values on one line ([48.34, 65.37]).
function compactJson(value) {
  return JSON.stringify(value, null, 2).replace(/\[[^[\]{}]*\]/g, (a) => a.replace(/\s+/g, " ").replace("[ ", "[").replace(" ]", "]"));
}
