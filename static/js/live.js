// Live job updates: server-sent events from /api/v1/jobs/events, polling when they fail.
import { api, qs } from "./api.js";
import { FINAL } from "./dom.js";
import { setConnection } from "./notify.js";

const POLL_MS = 2000;
const SSE_FAILURES_BEFORE_POLLING = 3;

// onJob(summary) for each change; with jobId, onEnd() once the job is final. Returns stop().
export function watchJobs({ jobId = null, onJob, onEnd = () => {} }) {
  let stopped = false;
  let source = null;
  let timer = null;
  let failures = 0;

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
        onJob(job);
        if (FINAL.has(job.status)) return end();
      } else {
        const page = await api(`/jobs${qs({ limit: 100 })}`);
        page.items.forEach(onJob);
      }
      setConnection("polling");
    } catch (err) {
      setConnection("lost");
      if (err.status === 404) return stop();
    }
    timer = setTimeout(poll, POLL_MS);
  }

  function listen() {
    source = new EventSource(`/api/v1/jobs/events${qs({ job_id: jobId })}`);
    source.addEventListener("open", () => {
      failures = 0;
      setConnection("live");
    });
    source.addEventListener("job", (e) => onJob(JSON.parse(e.data)));
    source.addEventListener("end", end);
    // The server ends each stream after ~20 s and EventSource reconnects by itself; only
    // repeated failures (server down, a proxy that buffers) switch to polling.
    source.addEventListener("error", () => {
      if (stopped) return;
      failures += 1;
      setConnection("lost");
      if (source.readyState === EventSource.CLOSED || failures >= SSE_FAILURES_BEFORE_POLLING) {
        source.close();
        poll();
      }
    });
  }

  if ("EventSource" in window) listen();
  else poll();
  return stop;
}
