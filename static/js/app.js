// The dashboard: a hash router over small page modules; each page may return a cleanup.
import { api } from "./api.js";
import { h } from "./dom.js";
import { clearMessages, setConnection, showError } from "./notify.js";
import * as calibration from "./pages/calibration.js";
import * as calibrations from "./pages/calibrations.js";
import * as job from "./pages/job.js";
import * as jobs from "./pages/jobs.js";
import * as newJob from "./pages/newjob.js";
import * as recipes from "./pages/recipes.js";
import * as trends from "./pages/trends.js";

const ROUTES = [
  [/^\/jobs\/(\d+)$/, job, "jobs"],
  [/^\/jobs$/, jobs, "jobs"],
  [/^\/new$/, newJob, "new"],
  [/^\/calibrations\/(\d+)$/, calibration, "calibrations"],
  [/^\/calibrations$/, calibrations, "calibrations"],
  [/^\/recipes(?:\/(\d+))?$/, recipes, "recipes"],
  [/^\/trends$/, trends, "trends"],
];

let cleanup = null;

function parse() {
  const raw = location.hash.replace(/^#/, "") || "/jobs";
  const [path, query = ""] = raw.split("?");
  return { path, query: new URLSearchParams(query) };
}

// navigated: after a hash change, focus moves to the new page's content (keyboard, readers).
async function route(navigated = false) {
  const { path, query } = parse();
  const match = ROUTES.map(([re, page, nav]) => [path.match(re), page, nav]).find(([m]) => m);
  if (typeof cleanup === "function") cleanup();
  cleanup = null;
  clearMessages();
  setConnection("idle");
  const main = document.getElementById("main");
  main.replaceChildren();
  for (const a of document.querySelectorAll(".top nav a")) {
    a.toggleAttribute("aria-current", match && a.getAttribute("href") === `#/${match[2]}`);
    if (a.hasAttribute("aria-current")) a.setAttribute("aria-current", "page");
  }
  if (!match) {
    main.append(Object.assign(document.createElement("p"), { textContent: `No page at ${path}.` }));
    return;
  }
  const [m, page] = match;
  document.title = `CellGauge`;
  try {
    cleanup = await page.render(main, { id: m[1] ? Number(m[1]) : null, query });
  } catch (err) {
    showError(err, "This page could not be loaded");
    const retry = Object.assign(document.createElement("button"), { type: "button", textContent: "Try again" });
    retry.addEventListener("click", () => route(true));
    main.replaceChildren(retry);
  }
  if (navigated === true && !main.contains(document.activeElement)) main.focus({ preventScroll: true });
}

// Rigs whose calibration is stale or drifting: a warning on every page, until fixed.
async function rigHealth() {
  const el = document.getElementById("rig-health");
  try {
    const bad = (await api("/rigs/calibration-health")).filter((r) => ["stale", "drifting", "watch"].includes(r.state));
    el.replaceChildren(...bad.map((r) => h("div", { class: `banner ${r.state === "drifting" ? "fail" : "warn"}`, dataset: { rig: r.rig_id } },
      h("span", {}, r.message), r.active_id ? h("a", { href: `#/calibrations/${r.active_id}` }, "Check or recalibrate") : null)));
  } catch {
    el.replaceChildren(); // the page's own requests report a lost connection
  }
}

// While `cellgauge serve --demo` still renders its cells: say so, and show the pages again
// when it is done.
async function demoStatus() {
  const el = document.getElementById("demo-status");
  const status = await api("/demo").catch(() => null);
  if (status?.state === "preparing") {
    el.replaceChildren(h("div", { class: "banner info" }, "The demo is still being prepared (",
      status.message, "): its jobs appear as they are made."));
    setTimeout(demoStatus, 3000);
  } else {
    const wasPreparing = el.childElementCount > 0;
    el.replaceChildren(...(status?.state === "failed" ? [h("div", { class: "banner fail" }, status.message)] : []));
    // the lists fill in; a page being written on (a new job, a recipe) is left alone
    if (wasPreparing && ["/jobs", "/calibrations", "/recipes", "/trends"].includes(parse().path)) route();
  }
}

window.addEventListener("hashchange", () => { route(true); rigHealth(); });
window.addEventListener("unhandledrejection", (e) => showError(e.reason, "Unexpected error"));
route();
rigHealth();
demoStatus();
