// A calibration session: upload views per camera, run it, watch it, read its quality report,
// activate it for the rig.
import { api, upload } from "../api.js";
import { coverageMap, differenceMap, heatMap, residualVectors, viewRmsBars } from "../charts.js";
import { badge, fill, FINAL, fmt, h, progressBar, table, when } from "../dom.js";
import { dropZone } from "../dropzone.js";
import { watchJobs } from "../live.js";
import { showError, showInfo } from "../notify.js";
import { removeButton } from "../retire.js";

export async function render(main, { id }) {
  let stop = null;
  async function refresh() {
    const cal = await api(`/calibrations/${id}`);
    const rig = await api(`/rigs/${cal.rig_id}`);
    draw(main, cal, rig, refresh);
    const job = cal.last_job;
    if (job && !FINAL.has(job.status)) {
      stop = watchJobs({
        jobId: job.id,
        onJob: (j) => main.querySelector("#run-status")?.replaceChildren(badge(j.status), " ", progressBar(j)),
        onEnd: () => refresh().catch((err) => showError(err, "The calibration could not be reloaded")),
      });
    }
  }
  await refresh();
  return () => stop?.();
}

function draw(main, cal, rig, refresh) {
  const job = cal.last_job;
  fill(main, 
    h("h1", {}, `Calibration #${cal.id}: ${cal.name}`, badge(cal.status), cal.verdict ? badge(cal.verdict) : null,
      cal.is_active ? badge("active") : null,
      cal.status === "succeeded" && !cal.is_active
        ? h("button", { type: "button", id: "activate", onclick: () => activate(cal, refresh) }, `Activate for ${rig.name}`) : null,
      cal.result ? h("a", { class: "button secondary", href: `/api/v1/calibrations/${cal.id}/export?format=yaml` }, "Export YAML") : null,
      removeButton(`/calibrations/${cal.id}`, `calibration ${cal.id}`, () => { location.hash = "#/calibrations"; })),
    h("dl", { class: "kv card" },
      [["Rig", rig.name], ["Mode", cal.mode], ["Camera model", cal.camera_model], ["Source", cal.source],
        ["Target", targetText(cal.target)], ["Held", heldText(cal.options)], ["Created", when(cal.created_at)], ["Views", cal.views.length],
        ...(cal.activated_at ? [["Activated", when(cal.activated_at)]] : []),
        ...(cal.activation_note ? [["Activation note", cal.activation_note]] : [])]
        .map(([k, v]) => [h("dt", {}, k), h("dd", {}, v)])),
    job && !FINAL.has(job.status) ? h("p", { id: "run-status" }, "Calibrating: ", badge(job.status), " ", progressBar(job)) : null,
    job?.status === "failed" ? h("div", { class: "banner fail", role: "alert" }, "The calibration failed",
      h("p", {}, job.error ?? "")) : null,
    ["draft", "failed"].includes(cal.status) ? views(cal, rig, refresh) : null,
    cal.quality ? report(cal, rig) : null,
    cal.result ? comparison(cal, rig) : null,
    cal.result ? driftChecks(cal, rig) : null,
  );
}

// Has it drifted? A few views taken now, checked against this calibration; every check is
// kept in the rig's calibration history.
function driftChecks(cal, rig) {
  const list = h("div", { id: "checks" });
  const error = h("div", { class: "field-error", role: "alert", id: "check-error" });
  const zones = rig.cameras.map((c) => ({ role: c.role, zone: dropZone(c.role, { hint: "3 or more views; a pair's images named alike" }) }));
  async function load() {
    const checks = await api(`/calibrations/${cal.id}/checks`);
    list.replaceChildren(checks.length ? table(["Checked", "Verdict", "Drift px", "Alarm px", "Why"],
      [...checks].reverse().map((c) => h("tr", {}, h("td", {}, when(c.created_at)), h("td", {}, badge(c.verdict, driftKind(c.verdict))),
        h("td", {}, fmt(c.drift_px, 3)), h("td", {}, fmt(c.alarm_px, 3)), h("td", {}, c.rule))), { id: "checks-table" })
      : h("p", { class: "muted" }, "Not checked yet."));
  }
  const go = h("button", { type: "button", id: "check-drift", onclick: async () => {
    const data = new FormData();
    for (const z of zones) for (const f of z.zone.files()) { data.append("images", f, f.name); data.append("roles", z.role); }
    if (!data.has("images")) { error.textContent = "Add a few views of the target first."; return; }
    go.disabled = true;
    error.textContent = "";
    try {
      const c = await api(`/calibrations/${cal.id}/checks`, { method: "POST", form: data });
      showInfo(`Drift check: ${c.verdict} (${fmt(c.drift_px, 3)} px against ${fmt(c.alarm_px, 3)} px).`);
      for (const z of zones) z.zone.clear();
      await load();
    } catch (err) {
      error.textContent = `Check refused: ${err.message}`;
    } finally {
      go.disabled = false;
    }
  } }, "Check for drift");
  load().catch((err) => showError(err, "The drift checks could not be loaded"));
  return h("section", { class: "card", id: "drift" }, h("h2", {}, "Drift checks"),
    h("p", { class: "muted" }, "A few views of the target taken now, against this calibration: each camera's views "
      + "refitted (how far the pixels moved), each pair's epipolar error. Minutes, not a recalibration."),
    h("div", { class: "grid" }, zones.map((z) => z.zone.el)), h("div", { class: "actions" }, go, error), list);
}

export const driftKind = (verdict) => ({ stable: "pass", inconclusive: "warn", watch: "warn", drifting: "fail" }[verdict] ?? verdict);

// Did a recalibration change anything that matters? The other sessions of the rig, compared
// pixel by pixel (the projection difference, after the best-fitting rotation).
function comparison(cal, rig) {
  const out = h("div", { id: "difference" });
  const pick = h("select", { id: "compare-with", onchange: () => show(pick.value) },
    h("option", { value: "" }, "choose a calibration of this rig"));
  api(`/calibrations?rig_id=${rig.id}`).then((all) => {
    for (const other of all) {
      if (other.id !== cal.id && other.status === "succeeded") {
        pick.append(h("option", { value: other.id }, `#${other.id} ${other.name}${other.is_active ? " (active)" : ""}`));
      }
    }
  }).catch((err) => showError(err, "The rig's calibrations could not be listed"));
  async function show(other) {
    if (!other) return out.replaceChildren();
    try {
      const d = await api(`/calibrations/${cal.id}/compare?other=${other}`);
      out.replaceChildren(...d.cameras.map((c) => h("div", { class: "card", dataset: { camera: c.role } },
        h("h3", {}, `Camera ${c.role}`),
        h("div", { class: "stats" }, stat("RMS", `${fmt(c.rms_px, 3)} px`), stat("Max", `${fmt(c.max_px, 3)} px`),
          stat("Rotation taken out", `${fmt(c.rotation_deg, 4)}°`)),
        figure(`Where #${other} puts each pixel against #${cal.id}`, differenceMap(c.width, c.height, c.x, c.y, c.dx, c.dy)))));
    } catch (err) {
      out.replaceChildren(h("p", { class: "field-error", role: "alert" }, `Cannot compare: ${err.message}`));
    }
  }
  return h("section", { class: "card", id: "compare" }, h("h2", {}, "Compare with another calibration"),
    h("p", { class: "muted" }, "How far the other calibration moves each pixel's ray, once the turn of the camera "
      + "frame that changes nothing measured is taken out (mrcal's projection difference)."),
    h("label", {}, "Compare with ", pick), out);
}

function heldText(o) {
  const held = [o?.fix_principal_point ? "principal point at the centre" : null, o?.fix_aspect_ratio ? "square pixels" : null,
    ...(o?.zero ?? []).map((t) => `${t} = 0`), ...Object.entries(o?.camera_models ?? {}).map(([r, m]) => `${r}: ${m}`)].filter(Boolean);
  return held.length ? held.join(", ") : "nothing (all estimated)";
}

function targetText(t) {
  if (!t || !t.kind || t.kind === "unknown") return "–";
  return `${t.kind} ${t.cols} × ${t.rows}, pitch ${t.pitch_mm} mm${t.thickness_mm ? `, ${t.thickness_mm} mm thick` : ""}`;
}

// One capture checked before it goes into the session: is the target found, and where.
function captureCheck(cal) {
  const out = h("div", { id: "capture-result" });
  const input = h("input", { type: "file", id: "check-file", accept: "image/png,image/jpeg,image/tiff,image/bmp,.tif,.tiff,.pgm,.ppm",
    onchange: async () => {
      const file = input.files[0];
      if (!file) return;
      const data = new FormData();
      data.append("image", file, file.name);
      data.append("target", JSON.stringify(cal.target));
      out.replaceChildren(h("p", { class: "muted" }, `Checking ${file.name}…`));
      try {
        const r = await api("/calibrations/detect", { method: "POST", form: data });
        out.replaceChildren(
          h("p", { class: r.found ? "" : "field-error", role: "status" }, r.found
            ? `${file.name}: the target was found, ${r.points_px.length} points (the first ringed in red, the order in blue)`
            : `${file.name}: ${r.detail}`),
          h("img", { src: r.overlay, alt: `${file.name} with the target's points drawn`, class: "capture" }));
      } catch (err) {
        out.replaceChildren(h("p", { class: "field-error", role: "alert" }, `Cannot check ${file.name}: ${err.message}`));
      }
      input.value = "";
    } });
  return h("div", { id: "capture-check" }, h("h3", {}, "Check a capture first"),
    h("p", { class: "muted" }, "The same detection and checks as the calibration, on one image; nothing is stored."),
    h("label", {}, "Image ", input), out);
}

// Guided capture: per camera, the coverage and tilts of the views so far and where the next
// one should go (the server finds the target in each view once; pending ones follow).
function guide(cal) {
  const out = h("div", { id: "guide", class: "grid wide" }, h("p", { class: "muted" }, "Looking at the views…"));
  async function load() {
    try {
      const cams = await api(`/calibrations/${cal.id}/guide`);
      out.replaceChildren(...cams.filter((c) => c.views || c.pending || Object.keys(c.not_found).length).map((c) =>
        h("div", { class: "card", dataset: { camera: c.role } }, h("h3", {}, `Capture guide: camera ${c.role}`, " ",
          c.done ? badge("enough", "pass") : badge("more views", "warn")),
        h("p", { class: "guide-advice" }, c.advice),
        h("div", { class: "stats" }, stat("Views", c.views), stat("Coverage", `${Math.floor(c.coverage * 1000 + 1e-6) / 10} %`),
          stat("Tilted > 15°", c.leans.filter(Boolean).length),
          ...["left", "right", "up", "down"].map((d) => stat(`Facing ${d}`, c.leans.filter((l) => l === d).length))),
        figure("Target points per image cell so far; the dashed box: where the next view should go",
          coverageMap(c.coverage_grid, c.done ? null : c.next_box)),
        c.tilts_deg.length ? h("p", { class: "muted" }, `Tilts: ${c.tilts_deg.map((t) => `${Math.round(t)}°`).join(", ")}`) : null,
        Object.keys(c.not_found).length ? h("p", { class: "field-error" }, "Target not found in: ",
          Object.entries(c.not_found).map(([v, why]) => `${v} (${why})`).join("; ")) : null)));
      if (out.isConnected && cams.some((c) => c.pending)) setTimeout(load, 500);
    } catch (err) {
      if (err.status === 429 && out.isConnected) return void setTimeout(load, 1500); // detections busy
      out.replaceChildren(h("p", { class: "field-error", role: "alert" }, `No capture guide: ${err.message}`));
    }
  }
  load();
  return out;
}

function views(cal, rig, refresh) {
  const zones = rig.cameras.map((c) => ({ role: c.role, zone: dropZone(c.role, {
    hint: `${c.width} × ${c.height} px${cal.mode === "reference_plane" ? "; name the board-on-plane views ref*.png" : ""}`,
  }) }));
  const error = h("div", { class: "field-error", role: "alert", id: "views-error" });
  const add = h("button", { type: "button", id: "upload-views", onclick: async () => {
    const data = new FormData();
    for (const z of zones) for (const f of z.zone.files()) { data.append("images", f, f.name); data.append("roles", z.role); }
    if (!data.has("images")) { error.textContent = "Add target images first."; return; }
    add.disabled = true;
    error.textContent = "";
    try {
      const got = await upload(`/calibrations/${cal.id}/views`, data);
      await refresh();
      for (const r of got?.refused ?? []) showError(new Error(r.detail), `${r.filename} was not added`);
    } catch (err) {
      error.textContent = `Upload refused: ${err.message}`;
      add.disabled = false;
    }
  } }, "Upload views");
  const run = h("button", { type: "button", id: "run", disabled: !cal.views.length, onclick: async () => {
    run.disabled = true;
    try {
      await api(`/calibrations/${cal.id}/run`, { method: "POST" });
      await refresh();
    } catch (err) {
      error.textContent = `Cannot run: ${err.message}`;
      run.disabled = false;
    }
  } }, "Run calibration");
  return h("section", { class: "card" }, h("h2", {}, "Views"), captureCheck(cal), cal.views.length ? guide(cal) : null,
    cal.views.length ? table(["#", "Camera", "File", "SHA-256"], cal.views.map((v) => h("tr", {},
      h("td", {}, v.index), h("td", {}, v.camera_role), h("td", {}, v.filename), h("td", { class: "mono" }, v.blob_sha256.slice(0, 16))))) : null,
    h("div", { class: "grid" }, zones.map((z) => z.zone.el)),
    h("div", { class: "actions" }, add, run, error));
}

// Why a camera's views used differ from its views: rejected ones, and in reference_plane mode
// the views of the board on the plane (ref*), which give the plane, not the lens.
function viewsUsed(cal, role, c) {
  const views = cal.views.filter((v) => v.camera_role === role);
  const plane = cal.mode === "reference_plane" ? views.filter((v) => v.filename.toLowerCase().startsWith("ref")).length : 0;
  const parts = [`${Object.keys(c.view_rms_px).length} used for the lens`, `${c.rejected.length} rejected`];
  if (plane) parts.push(`${plane} of the board on the measuring plane (they give the plane)`);
  return `Of ${views.length} views: ${parts.join(", ")}.`;
}

function report(cal, rig) {
  const q = cal.quality;
  const size = Object.fromEntries(rig.cameras.map((c) => [c.role, [c.width, c.height]]));
  return h("section", { id: "quality" }, h("h2", {}, "Quality report"),
    h("div", { class: `banner ${q.verdict === "good" ? "pass" : q.verdict === "poor" ? "fail" : "warn"}`, id: "verdict" },
      h("span", { class: "big" }, q.verdict.toUpperCase()), h("span", {}, q.rule),
      q.advice.length ? h("ul", { class: "advice" }, q.advice.map((a) => h("li", {}, a))) : null),
    Object.entries(q.cameras).map(([role, c]) => h("div", { class: "card", dataset: { camera: role } },
      h("h3", {}, `Camera ${role}`, " ", badge(c.verdict)),
      h("div", { class: "stats" },
        stat("RMS", `${fmt(c.rms_px, 3)} px`), stat("Coverage", `${Math.floor(c.coverage * 1000 + 1e-6) / 10} %`),
        stat("Views used", `${Object.keys(c.view_rms_px).length} of ${cal.views.filter((v) => v.camera_role === role).length}`),
        stat("Rejected", c.rejected.length),
        q.reference_plane_rms_px?.[role] !== undefined ? stat("Plane view RMS", `${fmt(q.reference_plane_rms_px[role], 3)} px`) : null,
        ...Object.entries(c.std).slice(0, 4).map(([k, v]) => stat(`σ ${k}`, `${fmt(v, 3)} px`))),
      h("p", { class: "muted views-used" }, viewsUsed(cal, role, c)),
      h("div", { class: "grid wide" },
        figure("Residual vectors over the image", residualVectors(...size[role], c.points_px ?? {}, c.residuals_px)),
        figure("RMS per view (rejected views in red)", viewRmsBars(c.view_rms_px, c.rejected)),
        figure("Coverage: target points per image cell", coverageMap(c.coverage_grid)),
        c.projection_sigma ? figure("How far a pixel's ray is uncertain (1 σ, from the intrinsics)",
          heatMap(...size[role], c.projection_sigma.x, c.projection_sigma.y, c.projection_sigma.sigma_px,
            "Projection uncertainty over the image", 0.5)) : null),
      c.rejected.length ? table(["Rejected view", "Reason", "Detail"], c.rejected.map((r) => h("tr", {},
        h("td", {}, r.view), h("td", {}, r.reason), h("td", {}, r.detail ?? "")))) : null)),
    Object.keys(q.stereo ?? {}).length ? table(["Pair", "RMS px", "Baseline mm (± σ)", "Row error px"],
      Object.entries(q.stereo).map(([pair, s]) => h("tr", {}, h("td", {}, pair), h("td", {}, fmt(s.rms_px, 3)),
        h("td", {}, s.baseline_std_mm == null ? fmt(s.baseline_mm, 2) : `${fmt(s.baseline_mm, 4)} ± ${fmt(s.baseline_std_mm, 4)}`),
        h("td", {}, fmt(s.row_error_rms_px, 3))))) : null,
    q.bundle ? bundleReport(q.bundle, q.loop_closure) : null,
    planeFrames(cal));
}

// Where the reference-plane frame lies (planar_gauge recipes are written in it): the camera's
// centre in it, x_plane = R^T (x_cam - t).
function planeFrames(cal) {
  const planes = Object.entries(cal.result?.reference_planes ?? {});
  if (!planes.length) return null;
  return h("section", { class: "card", id: "plane-frame" }, h("h3", {}, "Reference-plane frame"),
    h("p", {}, "planar_gauge recipes place their regions in this frame (mm). Z = 0 is the surface the target lay on in the ref* views, its thickness taken off; ",
      "the origin and the X, Y axes are the target's own: its first inner corner, X along its first row of corners, Y along its first column ",
      "(a ChArUco board fixes which corner is first; a plain chessboard may be found turned by 180°). ",
      "Z = X × Y points away from the camera; a recipe's part_height_mm is the height of the measured edges above Z = 0, towards the camera."),
    table(["Camera", "Camera centre in the frame (mm)", "Distance to the plane (mm)"], planes.map(([role, p]) => {
      const R = p.R_cam_plane, t = p.t_cam_plane;
      const c = [0, 1, 2].map((j) => -(R[0][j] * t[0] + R[1][j] * t[1] + R[2][j] * t[2]));
      return h("tr", {}, h("td", {}, role), h("td", { class: "mono" }, `X ${fmt(c[0], 1)}, Y ${fmt(c[1], 1)}, Z ${fmt(c[2], 1)}`),
        h("td", { class: "num" }, fmt(Math.abs(c[2]), 1)));
    })));
}

// The rig as one joint fit; the pairwise poses and their loop closure are its check.
function bundleReport(b, loop) {
  return h("section", { class: "card", id: "bundle" }, h("h3", {}, "Bundle adjustment (all cameras jointly)"),
    h("p", { class: "muted" }, `${b.shots} shots, RMS ${fmt(b.rms_px, 3)} px. The stored calibration is this joint solution; `
      + (loop ? `the pairwise calibrations close their loop to ${fmt(loop.rotation_deg, 4)}° and ${fmt(loop.translation_mm, 3)} mm.` : "")),
    table(["Camera", "RMS px", "σ fx px", "σ cx px", "σ cy px", "Pose vs pairwise"],
      Object.entries(b.camera_rms_px).map(([role, rms]) => {
        const sd = b.std[role] ?? {}, off = b.against_pairwise[role];
        return h("tr", {}, h("td", {}, role), h("td", {}, fmt(rms, 3)), h("td", {}, fmt(sd.fx, 3)),
          h("td", {}, fmt(sd.cx, 3)), h("td", {}, fmt(sd.cy, 3)),
          h("td", {}, off ? `${fmt(off.rotation_deg, 4)}°, ${fmt(off.translation_mm, 3)} mm` : "reference"));
      })),
    b.rejected.length ? table(["Left out", "Reason", "Detail"], b.rejected.map((r) => h("tr", {},
      h("td", {}, r.view), h("td", {}, r.reason), h("td", {}, r.detail)))) : null);
}

const stat = (label, value) => h("div", {}, h("span", { class: "muted" }, label), h("b", {}, value));
const figure = (caption, chart) => h("figure", {}, chart, h("figcaption", {}, caption));

// A calibration rated poor is activated only with a reason, which the server records.
async function activate(cal, refresh) {
  let json;
  if (cal.verdict === "poor") {
    const reason = window.prompt(`Calibration #${cal.id} is rated poor (${cal.quality?.rule ?? ""}). `
      + "Measurements would rest on it. Why activate it all the same? (recorded)");
    if (!reason?.trim()) return;
    json = { accept_poor: reason.trim() };
  }
  try {
    await api(`/calibrations/${cal.id}/activate`, { method: "POST", json });
    showInfo(`Calibration #${cal.id} is now the rig's active calibration.`);
    await refresh();
  } catch (err) {
    showError(err, "Activation refused");
  }
}
