// Jobs: a live list with filters and paging; each row links to its detail.
import { api, qs } from "../api.js";
import { add, badge, decisionKind, h, progressBar, table, verdictBadge, when } from "../dom.js";
import { watchJobs } from "../live.js";

const LIMIT = 25;
const STATUSES = ["", "queued", "running", "succeeded", "failed", "cancelled"];

export async function render(main, { query }) {
  const f = Object.fromEntries(["status", "recipe", "part_serial", "from", "to", "offset"].map((k) => [k, query.get(k) ?? ""]));
  const offset = Number(f.offset) || 0;
  const recipes = await api("/recipes");
  const names = [...new Set(recipes.map((r) => r.name))];
  const params = {
    status: f.status, recipe: f.recipe, part_serial: f.part_serial, limit: LIMIT, offset,
    created_after: f.from ? new Date(`${f.from}T00:00:00`).toISOString() : "",
    created_before: f.to ? new Date(`${f.to}T23:59:59.999`).toISOString() : "",
  };
  const page = await api(`/jobs${qs(params)}`);

  const form = h("form", { class: "filters", onsubmit: (e) => {
    e.preventDefault();
    const data = Object.fromEntries(new FormData(form));
    location.hash = `#/jobs${qs(data)}`;
  } },
  h("label", {}, "Status", h("select", { name: "status" }, STATUSES.map((s) => h("option", { value: s, selected: s === f.status }, s || "any")))),
  h("label", {}, "Recipe", h("select", { name: "recipe" }, h("option", { value: "" }, "any"),
    names.map((n) => h("option", { value: n, selected: n === f.recipe }, n)))),
  h("label", {}, "Part serial", h("input", { name: "part_serial", value: f.part_serial, placeholder: "exact serial" })),
  h("label", {}, "From", h("input", { type: "date", name: "from", value: f.from })),
  h("label", {}, "To", h("input", { type: "date", name: "to", value: f.to })),
  h("div", { class: "actions" }, h("button", { type: "submit" }, "Filter"),
    h("a", { class: "button secondary", href: "#/jobs" }, "Clear")));

  const rows = new Map();
  const tbody = page.items.map((job) => {
    const tr = row(job);
    rows.set(job.id, tr);
    return tr;
  });
  const list = page.items.length
    ? table(["Job", "Created", "Recipe", "Part serial", "Status", "Progress", "Decision"], tbody, { id: "jobs-table" })
    : h("p", { class: "card muted" }, "No jobs match these filters.");
  const first = offset + 1, last = offset + page.items.length;
  const go = (o) => `#/jobs${qs({ ...f, offset: o || "" })}`;
  const pager = h("nav", { class: "pager", "aria-label": "Pages of jobs" },
    h("a", { class: "button secondary", href: go(Math.max(0, offset - LIMIT)), "aria-disabled": offset === 0 ? "true" : null,
      onclick: (e) => offset === 0 && e.preventDefault() }, "← Newer"),
    h("span", {}, page.total ? `${first}–${last} of ${page.total}` : "0 jobs"),
    h("a", { class: "button secondary", href: go(offset + LIMIT), "aria-disabled": last >= page.total ? "true" : null,
      onclick: (e) => last >= page.total && e.preventDefault() }, "Older →"));
  const fresh = h("p", { class: "banner info", hidden: true }, "New jobs arrived. ",
    h("button", { type: "button", class: "secondary", onclick: () => window.dispatchEvent(new HashChangeEvent("hashchange")) }, "Show them"));
  add(main, h("h1", {}, "Jobs", h("a", { class: "button", href: "#/new" }, "New job")), form, fresh, list, pager);

  const filtered = f.status || f.recipe || f.part_serial || f.from || f.to || offset;
  return watchJobs({
    onJob: (job) => {
      const tr = rows.get(job.id);
      if (tr) {
        const next = row(job);
        tr.replaceWith(next);
        rows.set(job.id, next);
      } else if (!filtered && job.id > Math.max(0, ...rows.keys())) {
        // live at the top of the list; a user who scrolled away is told instead
        const body = list.querySelector?.("tbody");
        if (!body || window.scrollY > 200) {
          fresh.hidden = false;
          return;
        }
        const tr = row(job);
        rows.set(job.id, tr);
        body.prepend(tr);
        while (body.children.length > LIMIT) {
          const gone = body.lastElementChild;
          rows.delete(Number(gone.dataset.job));
          gone.remove();
        }
      }
    },
  });
}

function row(job) {
  const recipe = job.kind === "calibration" ? h("span", { class: "muted" }, `calibration ${job.calibration_id}`)
    : `${job.recipe_name} v${job.recipe_version}`;
  return h("tr", { class: decisionKind(job) ? `row-${decisionKind(job)}` : "", dataset: { job: job.id } },
    h("td", {}, h("a", { href: job.kind === "calibration" ? `#/calibrations/${job.calibration_id}` : `#/jobs/${job.id}` }, `#${job.id}`)),
    h("td", { class: "when" }, when(job.created_at)),
    h("td", {}, recipe),
    h("td", {}, job.part_serial ?? "–"),
    h("td", {}, badge(job.status), job.error ? h("div", { class: "field-error" }, job.error) : null),
    h("td", {}, progressBar(job)),
    h("td", {}, job.kind === "calibration" ? "" : verdictBadge(job)));
}
