// API validation errors ({detail, code, fields: [{field, message}]}) shown next to their inputs.
import { h } from "./dom.js";

// Inputs name their API field in data-field ("target.cols", "features.0.nominal"); an error
// whose field has no input of its own goes next to ``fallback`` (say, the params JSON), with
// its path.
export function fieldErrors(form, fallback = null) {
  const summary = h("div", { class: "field-error", role: "alert" });
  form.append(summary);
  const clear = () => {
    summary.textContent = "";
    for (const el of form.querySelectorAll(".invalid")) el.classList.remove("invalid");
    for (const el of form.querySelectorAll(".field-message")) el.remove();
  };
  const show = (err) => {
    clear();
    summary.textContent = err.message;
    for (const f of err.fields ?? []) {
      const input = form.querySelector(`[data-field="${CSS.escape(f.field)}"]`) ?? fallback;
      if (!input) continue;
      input.classList.add("invalid");
      input.setAttribute("aria-invalid", "true");
      const text = input === fallback ? `${f.field}: ${f.message}` : f.message;
      let anchor = input; // after the messages already there, in the API's order
      while (anchor.nextElementSibling?.classList.contains("field-message")) anchor = anchor.nextElementSibling;
      anchor.after(h("span", { class: "field-error field-message", dataset: { for: f.field } }, text));
    }
  };
  return { clear, show };
}
