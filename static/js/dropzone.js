// A drop zone for one camera role: drag-and-drop or a file picker, thumbnails, a remove button.
import { h } from "./dom.js";

const IMAGE = /\.(png|jpe?g|tiff?|bmp|pgm|ppm)$/i;
const PREVIEWABLE = /\.(png|jpe?g|bmp)$/i;

// Why a file cannot be offered for upload (its name, type or content), or "" when it can: the
// browser decodes what it can show (PNG, JPEG, BMP), and TIFF, PGM and PPM must start with
// their signature. The server checks every image again.
const SIGNATURES = { tif: ["II*\0", "MM\0*"], tiff: ["II*\0", "MM\0*"], pgm: ["P5", "P2"], ppm: ["P6", "P3"] };

async function unreadable(file) {
  if (!IMAGE.test(file.name)) return `${file.name} is not an image file (PNG, JPEG, TIFF, BMP or PGM/PPM)`;
  const ext = file.name.split(".").pop().toLowerCase();
  if (PREVIEWABLE.test(file.name)) {
    try {
      (await createImageBitmap(file)).close();
      return "";
    } catch {
      return `${file.name} does not decode as an image (damaged, or another file renamed .${ext})`;
    }
  }
  const head = new TextDecoder("latin1").decode(await file.slice(0, 4).arrayBuffer());
  return SIGNATURES[ext].some((sig) => head.startsWith(sig)) ? "" : `${file.name} is not a ${ext.toUpperCase()} file (its first bytes say otherwise)`;
}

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

  async function add(list) {
    const problems = await Promise.all(list.map(unreadable));
    const good = list.filter((f, i) => !problems[i]);
    files = multiple ? [...files, ...good] : good.slice(0, 1);
    setError(problems.filter(Boolean).join("; "));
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
