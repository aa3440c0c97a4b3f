// Live job updates: server-sent events from /api/v1/jobs/events, polling when they fail. The
// list holds a stream only while a job is active; with none, it asks for the newest jobs every
// IDLE_POLL_MS, so that an idle page holds no request open (a headless browser's virtual time,
// and proxies, wait for open requests).
import { api, qs } from "./api.js";
import { FINAL } from "./dom.js";
import { setConnection } from "./notify.js";

const POLL_MS = 2000;
const IDLE_POLL_MS = 3000;
const SSE_FAILURES_BEFORE_POLLING = 3;

// onJob(summary) for each change; with jobId, onEnd() once the job is final. Returns stop().
export function watchJobs({ jobId = null, onJob, onEnd = () => {} }) {
  let stopped = false;
  let source = null;
  let timer = null;
  let failures = 0;
  const active = new Set();  // the jobs the list knows to be queued or running
  const seen = (job) => {
    if (FINAL.has(job.status)) active.delete(job.id);
    else active.add(job.id);
    onJob(job);
  };

  const stop = () => {
    stopped = true;
    source?.close();
    clearTimeout(timer);
    setConnection("idle");
  };
  const end = () => {
    stop();
    onEnd();
  };

  async function poll() {
    if (stopped) return;
    try {
      if (jobId) {
        const job = await api(`/jobs/${jobId}`);
        if (stopped) return;
        onJob(job);
        if (FINAL.has(job.status)) return end();
      } else {
        const page = await api(`/jobs${qs({ limit: 100 })}`);
        if (stopped) return;
        page.items.forEach(onJob);
      }
      setConnection("polling");
    } catch (err) {
      if (stopped) return;
      setConnection("lost");
      if (err.status === 404) return stop();
    }
    timer = setTimeout(poll, POLL_MS);
  }

  // The newest jobs and any still active (an old one running too): a stream once one is.
  async function idle() {
    if (stopped) return;
    try {
      const pages = await Promise.all([api(`/jobs${qs({ limit: 25 })}`),
        api(`/jobs${qs({ status: "running", limit: 100 })}`), api(`/jobs${qs({ status: "queued", limit: 100 })}`)]);
      if (stopped) return;
      pages.flatMap((p) => p.items).forEach(seen);
      setConnection("live");
      if (active.size) return listen();
    } catch {
      if (stopped) return;
      setConnection("lost");
    }
    timer = setTimeout(idle, IDLE_POLL_MS);
  }

  function listen() {
    if (stopped) return;
    source = new EventSource(`/api/v1/jobs/events${qs({ job_id: jobId })}`);
    source.addEventListener("open", () => {
      failures = 0;
      setConnection("live");
    });
    source.addEventListener("job", (e) => seen(JSON.parse(e.data)));
    source.addEventListener("end", end);
    // The server ends each stream after ~20 s and EventSource reconnects by itself; only
    // repeated failures (server down, a proxy that buffers) switch to polling. The list goes
    // back to idle polling at a stream's end when no job is active.
    source.addEventListener("error", () => {
      if (stopped) return;
      if (!jobId && !active.size && source.readyState === EventSource.CONNECTING) {
        source.close();
        return idle();
      }
      failures += 1;
      setConnection("lost");
      if (source.readyState === EventSource.CLOSED || failures >= SSE_FAILURES_BEFORE_POLLING) {
        source.close();
        poll();
      }
    });
  }

  if (!("EventSource" in window)) poll();
  else if (jobId) listen();
  else idle();
  return stop;
}
