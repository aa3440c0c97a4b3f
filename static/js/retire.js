// Remove a recipe version, rig or calibration: deleted when no job refers to it, else (after
// asking) retired: hidden from the lists, refused for new work, kept for its jobs' history.
import { api } from "./api.js";
import { h } from "./dom.js";
import { showError } from "./notify.js";

export function removeButton(path, label, onDone) {
  return h("button", { type: "button", class: "secondary", id: "remove", onclick: async () => {
    try {
      await api(path, { method: "DELETE" });
      onDone("deleted");
    } catch (err) {
      if (err.code !== "in_use") return showError(err, `${label} could not be deleted`);
      if (!confirm(`${err.message}\n\nRetire ${label} now?`)) return;
      try {
        await api(`${path}/retire`, { method: "POST" });
        onDone("retired");
      } catch (again) {
        showError(again, `${label} could not be retired`);
      }
    }
  } }, "Remove…");
}
