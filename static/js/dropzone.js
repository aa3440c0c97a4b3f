// A drop zone for one camera role: drag-and-drop or a file picker, thumbnails, a remove button.
import { h } from "./dom.js";

const IMAGE = /\.(png|jpe?g|tiff?|bmp|pgm|ppm)$/i;
const PREVIEWABLE = /\.(png|jpe?g|bmp)$/i;

// onChange(files) after every change; returns { el, files(), setError(text), clear() }.
export function dropZone(role, { multiple = true, onChange = () => {}, hint = "" } = {}) {
  let files = [];
  const input = h("input", { type: "file", multiple, accept: "image/png,image/jpeg,image/tiff,image/bmp,.tif,.tiff,.pgm,.ppm",
    class: "visually-hidden", id: `files-${role}`, "aria-label": `Images of camera ${role}` });
  const thumbs = h("div", { class: "thumbs" });
  const error = h("div", { class: "field-error", role: "alert" });
  const zone = h("div", {
    class: "dropzone", tabindex: 0, role: "button", dataset: { role },
    "aria-label": `Camera ${role}: drop images here, or press Enter to choose files`,
    onclick: (e) => e.target.closest("button") || input.click(),
    onkeydown: (e) => (e.key === "Enter" || e.key === " ") && (e.preventDefault(), input.click()),
    ondragover: (e) => { e.preventDefault(); zone.classList.add("over"); },
    ondragleave: () => zone.classList.remove("over"),
    ondrop: (e) => { e.preventDefault(); zone.classList.remove("over"); add([...e.dataTransfer.files]); },
  },
  h("strong", {}, `Camera ${role}`), " — drop images here or ", h("u", {}, "choose files"),
  hint ? h("div", { class: "muted" }, hint) : null, thumbs);
  input.addEventListener("change", () => { add([...input.files]); input.value = ""; });

  function add(list) {
    const rejected = list.filter((f) => !IMAGE.test(f.name));
    files = multiple ? [...files, ...list.filter((f) => IMAGE.test(f.name))] : list.filter((f) => IMAGE.test(f.name)).slice(0, 1);
    setError(rejected.length ? `Not an image file: ${rejected.map((f) => f.name).join(", ")} (PNG, JPEG, TIFF, BMP or PGM/PPM)` : "");
    draw();
  }

  function draw() {
    thumbs.replaceChildren(...files.map((f, i) => h("div", { class: "thumb" },
      PREVIEWABLE.test(f.name) ? h("img", { src: URL.createObjectURL(f), alt: f.name }) : h("div", { class: "noimg" }, f.name.split(".").pop().toUpperCase()),
      f.name,
      h("div", {}, h("button", { type: "button", class: "secondary", "aria-label": `Remove ${f.name}`,
        onclick: () => { files.splice(i, 1); draw(); } }, "Remove")))));
    onChange(files);
  }

  function setError(text) {
    error.textContent = text;
    zone.classList.toggle("bad", Boolean(text));
  }

  const clear = () => { files = []; draw(); };
  return { el: h("div", {}, input, zone, error), files: () => files, setError, clear };
}
