// SVG charts for the quality report and the trends (no library: a few shapes each).
import { fmt, svg } from "./dom.js";

const PASS = "#1d7a3a";
const FAIL = "#b3261e";
const ACCENT = "#1f5fa8";

function chartBox(width, height, label) {
  return svg("svg", { viewBox: `0 0 ${width} ${height}`, class: "chart", role: "img", "aria-label": label });
}

function linear(d0, d1, r0, r1) {
  const span = d1 - d0 || 1;
  return (v) => r0 + ((v - d0) / span) * (r1 - r0);
}

// Per-view RMS bars; rejected views drawn as red stubs with the reason (hover).
export function viewRmsBars(viewRms, rejected) {
  const views = [...Object.keys(viewRms), ...rejected.map((r) => r.view)];
  // room under the bars for the longest name, written at 60 degrees (about 6 px a character)
  const longest = Math.max(8, ...views.map((v) => v.length + 2));
  const W = 640, B = Math.min(220, 16 + longest * 6 * Math.sin(Math.PI / 3)), H = 170 + B, L = 48, T = 12;
  const max = Math.max(0.05, ...Object.values(viewRms)) * 1.15;
  const y = linear(0, max, H - B, T);
  const bw = Math.min(40, (W - L - 10) / Math.max(views.length, 1));
  const g = chartBox(W, H, `RMS reprojection error per view, ${rejected.length} rejected`);
  for (const t of [0, max / 2, max]) {
    g.append(svg("line", { x1: L, x2: W - 4, y1: y(t), y2: y(t), stroke: "#e3e7eb" }),
      svg("text", { x: L - 6, y: y(t) + 4, "text-anchor": "end" }, fmt(t, 3)));
  }
  g.append(svg("text", { x: 12, y: T + 4, transform: `rotate(-90 12 ${T + 4})`, "text-anchor": "end" }, "RMS px"));
  views.forEach((v, i) => {
    const x = L + 6 + i * bw;
    const rej = rejected.find((r) => r.view === v);
    const value = viewRms[v];
    const bar = rej
      ? svg("rect", { x, y: H - B - 14, width: bw * 0.7, height: 14, fill: FAIL, class: "rejected" },
        svg("title", {}, `${v}: rejected (${rej.reason}) ${rej.detail ?? ""}`))
      : svg("rect", { x, y: y(value), width: bw * 0.7, height: H - B - y(value), fill: ACCENT },
        svg("title", {}, `${v}: ${fmt(value, 4)} px`));
    g.append(bar, svg("text", {
      x: x + bw * 0.35, y: H - B + 10, transform: `rotate(60 ${x + bw * 0.35} ${H - B + 10})`,
      fill: rej ? FAIL : "#444",
    }, rej ? `${v} ✕` : v));
  });
  return g;
}

// Residual vectors at the image points where they were measured, exaggerated to be seen.
export function residualVectors(width, height, pointsByView, residualsByView) {
  const W = 640;
  const H = Math.round((W * height) / width);
  const s = W / width;
  const lengths = Object.values(residualsByView).flat().map(([dx, dy]) => Math.hypot(dx, dy)).sort((a, b) => a - b);
  const longest = lengths.at(-1) ?? 0;
  const typical = lengths[Math.floor(0.95 * (lengths.length - 1))] ?? 0;
  const gain = typical > 0 ? (0.03 * width) / typical : 1; // 95 % of the vectors within 3 % of the image
  const g = chartBox(W, H + 24, `Residual vectors over the ${width} x ${height} image, drawn ${Math.round(gain)} x`);
  g.append(svg("rect", { x: 0, y: 0, width: W, height: H, fill: "#fbfcfd", stroke: "#9aa5b1" }));
  for (const [view, res] of Object.entries(residualsByView)) {
    const pts = pointsByView?.[view];
    if (!pts) continue;
    res.forEach(([dx, dy], i) => {
      const [px, py] = pts[i];
      g.append(svg("line", {
        x1: px * s, y1: py * s, x2: (px + gain * dx) * s, y2: (py + gain * dy) * s,
        stroke: ACCENT, "stroke-width": 1,
      }), svg("circle", { cx: px * s, cy: py * s, r: 1.2, fill: "#333" }));
    });
  }
  const bar = (0.1 * gain) * s;
  g.append(svg("line", { x1: 8, x2: 8 + bar, y1: H + 14, y2: H + 14, stroke: ACCENT, "stroke-width": 2 }),
    svg("text", { x: 14 + bar, y: H + 18 }, `0.1 px (vectors × ${Math.round(gain)}); longest ${fmt(longest, 3)} px`));
  return g;
}

// Target points per image cell: empty cells show where more views are needed.
// next: where the next view should go, as fractions (x0, y0, x1, y1) of the image, outlined.
export function coverageMap(grid, next = null) {
  const rows = grid.length, cols = grid[0]?.length ?? 0;
  const W = 640, cw = W / Math.max(cols, 1), H = rows * cw;
  const max = Math.max(1, ...grid.flat());
  const g = chartBox(W, H, next ? "Coverage so far, and where the next view should go" : "Coverage of the image by target points");
  grid.forEach((row, r) => row.forEach((n, c) => {
    const fill = n === 0 ? "#f6d5d1" : `rgba(29, 122, 58, ${0.2 + 0.8 * (n / max)})`;
    g.append(svg("rect", { x: c * cw, y: r * cw, width: cw - 1, height: cw - 1, fill },
      svg("title", {}, `row ${r + 1}, column ${c + 1}: ${n} points`)),
    svg("text", { x: c * cw + cw / 2, y: r * cw + cw / 2 + 4, "text-anchor": "middle",
      fill: n / max > 0.45 ? "#fff" : "#1f2a33" }, n));  // light on the dark cells
  }));
  if (next) {
    const [x0, y0, x1, y1] = next;
    g.append(svg("rect", { x: x0 * W + 3, y: y0 * H + 3, width: (x1 - x0) * W - 6, height: (y1 - y0) * H - 6,
      fill: "none", stroke: ACCENT, "stroke-width": 4, "stroke-dasharray": "10 6", class: "next-view" }),
    svg("text", { x: (x0 + x1) / 2 * W, y: (y0 + y1) / 2 * H + 5, "text-anchor": "middle", fill: ACCENT, "font-weight": "bold" }, "next view"));
  }
  return g;
}

// Values sampled over the image (x, y: pixel centres; values[row][col]) as a heat map: white
// for nothing, deepening red to the scale's top (at least ``floor``, so that noise stays pale).
export function heatMap(width, height, x, y, values, label, floor = 0.1) {
  const W = 640, H = Math.round((W * height) / width);
  const sx = W / width, sy = H / height;
  const top = Math.max(floor, ...values.flat());
  const cw = (x.length > 1 ? x[1] - x[0] : width) * sx, ch = (y.length > 1 ? y[1] - y[0] : height) * sy;
  const g = chartBox(W, H + 26, label);
  values.forEach((row, r) => row.forEach((m, c) => {
    g.append(svg("rect", { x: (x[c] + 0.5) * sx - cw / 2, y: (y[r] + 0.5) * sy - ch / 2, width: cw, height: ch, "shape-rendering": "crispEdges",
      fill: `rgba(179, 38, 30, ${m / top})` }, svg("title", {}, `(${Math.round(x[c])}, ${Math.round(y[r])}) px: ${fmt(m, 3)} px`)));
  }));
  g.append(svg("rect", { x: 0, y: 0, width: W, height: H, fill: "none", stroke: "#888" }));
  g.append(svg("text", { x: 4, y: H + 18 }, `white: 0 px, full red: ${fmt(top, 3)} px`));
  return g;
}

// The projection difference between two calibrations, by its magnitude.
export function differenceMap(width, height, x, y, dx, dy) {
  const mag = dy.map((row, r) => row.map((v, c) => Math.hypot(dx[r][c], v)));
  return heatMap(width, height, x, y, mag, "Projection difference over the image");
}

// A run chart: values in job order with the tolerance band, nominal, mean and +-3 sigma.
export function runChart(points, cap, unit) {
  const W = 960, H = 340, L = 70, R = 150, T = 24, B = 36;
  const values = points.filter((p) => p.measured !== null).map((p) => p.measured);
  const refs = [cap.lsl, cap.usl, cap.mean === null ? null : cap.mean + 3 * (cap.sigma ?? 0),
    cap.mean === null ? null : cap.mean - 3 * (cap.sigma ?? 0)].filter((v) => v !== null);
  let lo = Math.min(...values, ...refs), hi = Math.max(...values, ...refs);
  const pad = (hi - lo || Math.abs(hi) * 1e-3 || 1) * 0.08;
  lo -= pad; hi += pad;
  const x = linear(0, Math.max(points.length - 1, 1), L, W - R);
  const y = linear(lo, hi, H - B, T);
  const g = chartBox(W, H, `Run chart of ${points.length} values`);
  if (cap.lsl !== null || cap.usl !== null) {  // a one-sided tolerance's band runs to the edge
    const top = y(cap.usl ?? hi), bottom = y(cap.lsl ?? lo);
    g.append(svg("rect", { x: L, width: W - R - L, y: top, height: bottom - top, fill: "#e3f4e8" }));
  }
  for (let i = 0; i <= 4; i++) {
    const v = lo + ((hi - lo) * i) / 4;
    g.append(svg("text", { x: L - 6, y: y(v) + 4, "text-anchor": "end" }, fmt(v, 4)));
  }
  g.append(svg("text", { x: L - 6, y: 12, "text-anchor": "end" }, unit ?? ""));
  // reference lines; their labels on the right, pushed apart where the lines lie close
  const lines = [[cap.usl, "USL", PASS], [cap.lsl, "LSL", PASS], [cap.mean, "mean", ACCENT]];
  if (cap.sigma) lines.push([cap.mean + 3 * cap.sigma, "+3σ", "#888", "4 3"], [cap.mean - 3 * cap.sigma, "−3σ", "#888", "4 3"]);
  const shown = lines.filter(([v]) => v !== null).map(([v, label, color, dash]) => ({ v, label, color, dash, at: y(v) + 4 }))
    .sort((a, b) => a.at - b.at);
  shown.forEach((l, i) => { if (i > 0) l.at = Math.max(l.at, shown[i - 1].at + 14); });
  for (const l of shown) {
    g.append(svg("line", { x1: L, x2: W - R, y1: y(l.v), y2: y(l.v), stroke: l.color, "stroke-dasharray": l.dash ?? "" }),
      svg("text", { x: W - R + 6, y: l.at, fill: l.color }, `${l.label} ${fmt(l.v, 4)} ${unit ?? ""}`));
  }
  const path = points.map((p, i) => (p.measured === null ? null : `${x(i)},${y(p.measured)}`)).filter(Boolean);
  g.append(svg("polyline", { points: path.join(" "), fill: "none", stroke: "#7d8894" }));
  points.forEach((p, i) => {
    if (p.measured === null) {
      g.append(svg("text", { x: x(i), y: H - B - 4, "text-anchor": "middle", fill: FAIL }, "✕"));
      return;
    }
    g.append(svg("circle", { cx: x(i), cy: y(p.measured), r: 4.5, fill: p.passed === false ? FAIL : PASS, class: "point" },
      svg("title", {}, `job ${p.job_id} ${p.part_serial ?? ""}: ${fmt(p.measured, 4)} ${unit ?? ""}`)));
  });
  g.append(svg("text", { x: (L + W - R) / 2, y: H - 8, "text-anchor": "middle" }, "jobs, oldest first"));
  return g;
}

// Drift checks over time: each check's drift (px) by date, the alarm limit as a red line,
// each calibration's start as a grey mark.
export function driftChart(checks, alarm, starts) {
  const W = 960, H = 260, L = 60, R = 120, T = 20, B = 40;
  const times = [...checks.map((c) => Date.parse(c.created_at)), ...starts.map((s) => Date.parse(s.created_at))];
  // a day at least across, the points kept off the edges
  const pad = Math.max((Math.max(...times) - Math.min(...times)) * 0.05, 12 * 3600e3);
  const t0 = Math.min(...times) - pad, t1 = Math.max(...times) + pad;
  const hi = Math.max(alarm * 1.25, ...checks.map((c) => c.drift_px)) * 1.05;
  const x = linear(t0, t1, L, W - R), y = linear(0, hi, H - B, T);
  const g = chartBox(W, H, `Drift of ${checks.length} checks against an alarm limit of ${fmt(alarm, 3)} px`);
  for (let i = 0; i <= 4; i++) {
    const v = (hi * i) / 4;
    g.append(svg("text", { x: L - 6, y: y(v) + 4, "text-anchor": "end" }, fmt(v, 3)));
  }
  g.append(svg("text", { x: L - 6, y: 12, "text-anchor": "end" }, "px"));
  for (const s of starts) {
    g.append(svg("line", { x1: x(Date.parse(s.created_at)), x2: x(Date.parse(s.created_at)), y1: T, y2: H - B, stroke: "#bbb", "stroke-dasharray": "3 3" }),
      svg("text", { x: x(Date.parse(s.created_at)) + 3, y: T + 10, fill: "#777" }, `#${s.id}`));
  }
  g.append(svg("line", { x1: L, x2: W - R, y1: y(alarm), y2: y(alarm), stroke: FAIL }),
    svg("text", { x: W - R + 6, y: y(alarm) + 4, fill: FAIL }, `alarm ${fmt(alarm, 3)} px`));
  for (const c of checks) {
    const bad = c.verdict === "drifting", warn = c.verdict === "watch" || c.verdict === "inconclusive";
    g.append(svg("circle", { cx: x(Date.parse(c.created_at)), cy: y(c.drift_px), r: 5, fill: bad ? FAIL : warn ? "#a15c00" : PASS, class: "point" },
      svg("title", {}, `${new Date(c.created_at).toLocaleString()}: ${c.verdict}, ${fmt(c.drift_px, 3)} px (calibration #${c.calibration_id})`)));
  }
  const day = (t) => new Date(t).toLocaleDateString();
  g.append(svg("text", { x: L, y: H - B + 16 }, day(t0)), svg("text", { x: W - R, y: H - B + 16, "text-anchor": "end" }, day(t1)));
  g.append(svg("text", { x: (L + W - R) / 2, y: H - 6, "text-anchor": "middle" }, "checks over time (calibrations marked by their number)"));
  return g;
}

// Digits for an axis whose ticks lie span / 4 apart: enough to tell them apart, at most 4.
const tickDigits = (span) => Math.max(0, Math.min(4, 1 - Math.floor(Math.log10(span / 4 || 1))));

// One quantity against frame number: points (y) with bars of ±2u, a line through the smoothed
// values (line; broken where a frame is missing), frames not measured marked ✕ with their
// reason (hover). points: [{ x, y, u, line, reason }], y null where not measured. Where no
// value is negative (a distance, an error's size) the bars stop at zero: such a quantity
// cannot be below it, whatever its u.
export function seriesChart(points, yLabel, xLabel) {
  const W = 480, H = 260, L = 64, R = 14, T = 26, B = 42, SMOOTHED = "#a15c00";
  const shown = points.filter((p) => p.y !== null);
  const floor = shown.every((p) => p.y >= 0) ? 0 : -Infinity;
  const low = (p) => Math.max(floor, p.y - 2 * (p.u ?? 0));
  const ends = [...shown.flatMap((p) => [low(p), p.y + 2 * (p.u ?? 0)]),
    ...points.filter((p) => p.line !== null).map((p) => p.line)];
  let lo = Math.min(...ends), hi = Math.max(...ends);
  const pad = (hi - lo || Math.abs(hi) * 1e-3 || 1) * 0.08;
  lo -= pad; hi += pad;
  const frames = points.map((p) => p.x);
  const f0 = Math.min(...frames), f1 = Math.max(...frames);
  const x = linear(f0 - 0.5, f1 + 0.5, L, W - R);
  const y = linear(lo, hi, H - B, T);
  const digits = tickDigits(hi - lo);
  const missing = points.length - shown.length;
  const g = chartBox(W, H, `${yLabel} against ${xLabel.toLowerCase()}, ${points.length} frames, ${missing} not measured`);
  for (let i = 0; i <= 4; i++) {
    const v = lo + ((hi - lo) * i) / 4;
    g.append(svg("line", { x1: L, x2: W - R, y1: y(v), y2: y(v), stroke: "#e3e7eb" }),
      svg("text", { x: L - 6, y: y(v) + 4, "text-anchor": "end" }, fmt(v, digits)));
  }
  const step = Math.max(1, Math.ceil((f1 - f0) / 10));
  for (let f = f0; f <= f1; f += step) g.append(svg("text", { x: x(f), y: H - B + 16, "text-anchor": "middle" }, f));
  g.append(svg("text", { x: 12, y: T, transform: `rotate(-90 12 ${T})`, "text-anchor": "end" }, yLabel),
    svg("text", { x: (L + W - R) / 2, y: H - 6, "text-anchor": "middle" }, xLabel));
  // the smoothed line, one polyline per run of frames that have it
  const runs = [];
  points.forEach((p, i) => {
    if (p.line === null) return;
    if (i === 0 || points[i - 1].line === null) runs.push([]);
    runs.at(-1).push(`${x(p.x)},${y(p.line)}`);
  });
  for (const run of runs) g.append(svg("polyline", { points: run.join(" "), fill: "none", stroke: SMOOTHED, "stroke-width": 1.5, class: "smoothed" }));
  for (const p of points) {
    if (p.y === null) {
      g.append(svg("text", { x: x(p.x), y: H - B - 4, "text-anchor": "middle", fill: FAIL, class: "not-measured" }, "✕",
        svg("title", {}, `frame ${p.x}: not measured: ${p.reason}`)));
      continue;
    }
    const bar = 2 * (p.u ?? 0);
    if (bar) g.append(svg("line", { x1: x(p.x), x2: x(p.x), y1: y(low(p)), y2: y(p.y + bar), stroke: ACCENT }));
    g.append(svg("circle", { cx: x(p.x), cy: y(p.y), r: 3.5, fill: ACCENT, class: "point" },
      svg("title", {}, `frame ${p.x}: ${fmt(p.y, 4)}${p.u === null ? "" : ` ± ${fmt(bar, 4)} (2u)`}${p.line === null ? "" : `, smoothed ${fmt(p.line, 4)}`}`)));
  }
  g.append(svg("circle", { cx: L + 8, cy: 12, r: 3.5, fill: ACCENT }),
    svg("text", { x: L + 16, y: 16 }, "measured ± 2u"));
  if (runs.length) {
    g.append(svg("line", { x1: L + 110, x2: L + 130, y1: 12, y2: 12, stroke: SMOOTHED, "stroke-width": 1.5 }),
      svg("text", { x: L + 134, y: 16 }, "smoothed"));
  }
  return g;
}
