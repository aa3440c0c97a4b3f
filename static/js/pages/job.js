// Job detail: verdict, features, overlays, the 3D view, timings, inputs, versions, re-run.
import { api } from "../api.js";
import { badge, fill, FINAL, fmt, h, progressBar, signed, table, when } from "../dom.js";
import { watchJobs } from "../live.js";
import { showError } from "../notify.js";

export async function render(main, { id }) {
  const job = await api(`/jobs/${id}`);
  draw(main, job);
  if (FINAL.has(job.status)) return null;
  return watchJobs({
    jobId: id,
    onJob: (summary) => {
      const status = main.querySelector("#job-status");
      status?.replaceChildren(badge(summary.status), " ", progressBar(summary));
    },
    onEnd: async () => {
      try {
        draw(main, await api(`/jobs/${id}`));
      } catch (err) {
        showError(err, `Job ${id} could not be reloaded`);
      }
    },
  });
}

function draw(main, job) {
  const scene = job.artifacts.find((a) => a.kind === "scene");
  const snapshot = job.artifacts.find((a) => a.kind === "scene_snapshot");
  const overlays = job.artifacts.filter((a) => a.kind === "overlay");
  fill(main, 
    h("h1", {}, `Job #${job.id}`, h("span", { id: "job-status" }, badge(job.status), " ",
      FINAL.has(job.status) ? null : progressBar(job)),
    h("span", { class: "actions" },
      job.kind === "measurement" ? h("button", { type: "button", id: "rerun", onclick: () => rerun(job) }, "Re-run") : null,
      FINAL.has(job.status) ? null : h("button", { type: "button", class: "danger", onclick: () => cancel(job) }, "Cancel"))),
    outcome(job),
    h("div", { class: "grid" },
      h("section", { class: "card" }, h("h2", {}, "What was measured"), provenance(job)),
      h("section", { class: "card" }, h("h2", {}, "Stage timings"), timings(job))),
    stations(job),
    h("h2", {}, "Features"), features(job),
    overlays.length ? [h("h2", {}, "Annotated images"), h("div", { class: "grid wide" }, overlays.map((a) =>
      h("figure", {}, h("a", { href: a.url, target: "_blank" }, h("img", { src: a.url, alt: `overlay ${a.name}`, loading: "lazy" })),
        h("figcaption", {}, a.name))))] : null,
    scene ? [h("h2", {}, "3D view"),
      h("p", { class: "actions" },
        h("a", { class: "button secondary", href: `/viewer/${job.id}/`, target: "_blank" }, "Open the 3D view in a new tab"),
        snapshot ? h("a", { class: "button secondary", href: snapshot.url, download: `job-${job.id}-scene.html` }, "Download the 3D snapshot (HTML)") : null,
        h("span", { class: "muted" }, "Colours: green pass, red fail, blue no tolerance. Drag to turn, scroll to zoom.")),
      h("iframe", { class: "viewer", src: `/viewer/${job.id}/`, title: `3D view of job ${job.id}`, loading: "lazy" })] : null,
    h("h2", {}, "Inputs"), inputs(job),
  );
}

function outcome(job) {
  if (job.status === "failed") {
    return h("div", { class: "banner fail", role: "alert", id: "outcome" }, h("span", { class: "big" }, "FAILED"),
      "The job could not be measured.", h("p", {}, job.error ?? "no reason given"), h("p", { class: "mono" }, job.error_code ?? ""));
  }
  if (job.status === "cancelled") return h("div", { class: "banner warn", id: "outcome" }, "Cancelled: ", job.error ?? "");
  if (!FINAL.has(job.status)) return h("div", { class: "banner info", id: "outcome" }, `${job.status}…`, h("p", {}, job.stage || "waiting for a worker"));
  if (!job.verdict) return h("div", { class: "banner info", id: "outcome" }, "Measured (no toleranced features)");
  const failed = job.results.filter((r) => r.passed === false).map((r) => r.name);
  return h("div", { class: `banner ${job.verdict}`, id: "outcome" }, h("span", { class: "big" }, job.verdict.toUpperCase()),
    failed.length ? `Out of tolerance: ${failed.join(", ")}` : "Every feature is within its tolerance.");
}

function features(job) {
  if (!job.results.length) return h("p", { class: "muted" }, job.status === "succeeded" ? "No features." : "No results (yet).");
  const rows = job.results.map((r) => {
    const tol = r.lower_tol === null ? "–" : `${signed(r.lower_tol)} / ${signed(r.upper_tol)}`;
    const verdict = r.passed === null ? badge("–", "") : badge(r.passed ? "PASS" : "FAIL", r.passed ? "pass" : "fail");
    const note = r.details?.not_measured ?? r.details?.warning ?? r.details?.error;
    const digits = r.unit === "count" ? 0 : 4;
    return h("tr", { class: r.passed === false ? "row-fail" : r.passed ? "row-pass" : "", dataset: { feature: r.name } },
      h("th", { scope: "row" }, r.name, note ? h("div", { class: "field-error" }, note) : null),
      h("td", { class: "num" }, fmt(r.nominal)),
      h("td", { class: "num" }, r.measured === null ? "not measured" : fmt(r.measured, digits)),
      h("td", { class: "num" }, signed(r.deviation)),
      h("td", { class: "num" }, tol),
      h("td", { class: "num" }, r.uncertainty === null ? "–" : `±${fmt(r.uncertainty)}`),
      h("td", {}, r.unit),
      h("td", {}, verdict, r.decision ? h("span", { class: "muted" }, ` ${r.decision.replaceAll("_", " ")}`) : null));
  });
  return table(["Feature", h("th", { class: "num" }, "Nominal"), h("th", { class: "num" }, "Measured"),
    h("th", { class: "num" }, "Deviation"), h("th", { class: "num" }, "Tolerance"), h("th", { class: "num" }, "Uncertainty (k=1)"),
    "Unit", "Result"], rows, { id: "features" });
}

// Multi-station jobs (hole_array): what each station gave and how it was stitched.
const STATION = /^station_(\d+)\.holes$/;

function stations(job) {
  const rows = job.results.filter((r) => STATION.test(r.name));
  if (!rows.length) return null;
  const status = { ok: "pass", incomplete: "warn", failed: "fail" };
  return [h("h2", {}, "Stations"), table(["Station", h("th", { class: "num" }, "Holes"), "Status",
    h("th", { class: "num" }, "Stitch RMS mm"), "Shared holes", h("th", { class: "num" }, "Reprojection RMS px"), "Problem"],
  rows.map((r) => {
    const d = r.details ?? {};
    return h("tr", { dataset: { station: r.name.match(STATION)[1] } },
      h("th", { scope: "row" }, r.name.match(STATION)[1]),
      h("td", { class: "num" }, fmt(r.measured, 0)),
      h("td", {}, badge(d.status ?? "–", status[d.status] ?? "")),
      h("td", { class: "num", title: d.stitch ?? "" }, d.stitch ? "base" : d.stitch_rms_mm === undefined ? "–" : fmt(d.stitch_rms_mm)),
      h("td", {}, d.shared_holes || "–"),
      h("td", { class: "num" }, d.reprojection_rms_px === undefined ? "–" : fmt(d.reprojection_rms_px, 3)),
      h("td", { class: d.error ? "field-error" : "muted" }, d.error ?? ""));
  }), { id: "stations" })];
}

function provenance(job) {
  const recipe = job.recipe_id ? h("a", { href: `#/recipes/${job.recipe_id}` }, `${job.recipe_name} v${job.recipe_version}`) : "–";
  const cal = job.calibration_id ? h("a", { href: `#/calibrations/${job.calibration_id}` }, `#${job.calibration_id}`) : "none";
  const items = [["Recipe", recipe], ["Pipeline", job.pipeline ? `${job.pipeline} ${job.pipeline_version ?? ""}` : "–"],
    ["Calibration", cal], ["Rig", `#${job.rig_id}`], ["Part serial", job.part_serial ?? "–"], ["Lot", job.lot ?? "–"],
    ["Requester", job.requester || "–"], ["Created", when(job.created_at)], ["Finished", when(job.finished_at)],
    ["Attempts", job.attempts]];
  return h("dl", { class: "kv" }, items.map(([k, v]) => [h("dt", {}, k), h("dd", {}, v)]));
}

function timings(job) {
  const stages = Object.entries(job.stage_ms ?? {});
  if (!stages.length) return h("p", { class: "muted" }, "No timings.");
  const total = stages.reduce((s, [, ms]) => s + ms, 0);
  return table(["Stage", h("th", { class: "num" }, "ms"), "Share"], stages.map(([name, ms]) => h("tr", {},
    h("td", {}, name), h("td", { class: "num" }, fmt(ms, 1)),
    h("td", {}, h("progress", { max: total, value: ms, "aria-label": `${name} share of the time` })))));
}

function inputs(job) {
  const staged = job.inputs.some((i) => i.station !== null);
  return table(["#", "Camera role", ...(staged ? ["Station"] : []), "File", "SHA-256", "Image"], job.inputs.map((i) => h("tr", {},
    h("td", {}, i.index), h("td", {}, i.camera_role), staged ? h("td", {}, i.station ?? "–") : null, h("td", {}, i.filename),
    h("td", { class: "mono", title: i.blob_sha256 }, i.blob_sha256),
    h("td", {}, h("a", { href: `/api/v1/blobs/${i.blob_sha256}`, target: "_blank" }, "open")))));
}

async function rerun(job) {
  const body = {
    recipe_id: job.recipe_id, rig_id: job.rig_id, calibration_id: job.calibration_id,
    part_serial: job.part_serial, lot: job.lot, station: job.station, requester: "dashboard re-run",
    inputs: job.inputs.map((i) => ({ sha256: i.blob_sha256, role: i.camera_role, filename: i.filename, station: i.station })),
  };
  try {
    const created = await api("/jobs", { method: "POST", json: body });
    location.hash = `#/jobs/${created.id}`;
  } catch (err) {
    showError(err, "Re-run refused");
  }
}

async function cancel(job) {
  try {
    await api(`/jobs/${job.id}/cancel`, { method: "POST" });
  } catch (err) {
    showError(err, "Cancel refused");
  }
}

