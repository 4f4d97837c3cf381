/* The plots of a run (uPlot): the chosen signals against time, an optional XY plot, the kept runs
 * overlaid on the union of their time spans, zoom and pan synchronised in x, a cursor readout of
 * every run, a two-cursor measurement (shift-click), the playback cursor.
 *
 * Every series, its unit and its description come from GET /api/params (S.meta.series). A plot is
 * rebuilt only when what it shows changes (signals, runs, size); a new run of the same shape (the
 * what-if of a dragged slider) only replaces the data. */
import { $, COLORS, S, escapeHtml, fmt, seriesConv, seriesUnit, seriesValue } from "./state.js";
import { setTime } from "./playback.js";

// the signals plotted when the page opens (each one a series of GET /api/params)
export const DEFAULT_SIGNALS = ["p2", "y", "v", "theta", "current"];

export function plottable() { return Object.keys(S.meta?.series || {}).filter((k) => k !== "t"); }

export function signals() {
  const known = plottable();
  const chosen = (S.signals || DEFAULT_SIGNALS).filter((k) => !known.length || known.includes(k));
  return chosen.length ? chosen : DEFAULT_SIGNALS.slice(0, 1);
}

/** The series the page draws (what a what-if run needs to fetch). */
export function drawnSeries() {
  const out = new Set(signals());
  if (out.has("theta")) out.add("setpoint");
  if (S.xy) { out.add(S.xy.x); out.add(S.xy.y); }
  return [...out];
}

export function seriesTitle(key) {
  const d = (S.meta?.series[key]?.description || "").replace(/\s*\(.*\)\s*$/, "");
  return d ? `${key}, ${d}` : key;
}

export function displaySeries(res, key) {
  const conv = seriesConv(key, res.params);
  return Array.from(res.series[key] || [], (v) => seriesValue(v, conv));
}

export function interpOnto(t, tx, ya) {
  const out = new Array(t.length); let j = 0;
  for (let i = 0; i < t.length; i++) {
    const x = t[i];
    if (x < tx[0] || x > tx[tx.length - 1]) { out[i] = null; continue; }
    while (j < tx.length - 2 && tx[j + 1] < x) j++;
    const x0 = tx[j], x1 = tx[j + 1] ?? x0, y0 = ya[j], y1 = ya[j + 1] ?? y0;
    out[i] = (y0 == null || y1 == null) ? null : x1 === x0 ? y0 : y0 + (y1 - y0) * (x - x0) / (x1 - x0);
  }
  return out;
}

/** A range uPlot can split into ticks: a flat, tiny or empty range is widened (never zero height). */
export function safeRange(min, max) {
  if (!Number.isFinite(min) || !Number.isFinite(max)) return [0, 1];
  if (min > max) [min, max] = [max, min];
  const mag = Math.max(Math.abs(min), Math.abs(max));
  if (max - min <= Math.max(mag * 1e-6, 1e-12)) {
    const pad = mag > 1e-9 ? mag * 0.01 : 1;
    return [min - pad, max + pad];
  }
  const pad = (max - min) * 0.05;
  return [min - pad, max + pad];
}

const yRange = (_u, min, max) => safeRange(min, max);
const xRange = (_u, min, max) => (Number.isFinite(min) && Number.isFinite(max) && max > min ? [min, max] : safeRange(min, max));

/** The time grid of every run shown: the union of their samples (a kept run keeps its own span). */
export function unionGrid(runs) {
  if (!runs.length) return [0, 1];
  if (runs.length === 1) return Array.from(runs[0].res.series.t);
  const all = [];
  for (const r of runs) for (const v of r.res.series.t) all.push(v);
  all.sort((a, b) => a - b);
  const out = [];
  for (const v of all) if (!out.length || v - out[out.length - 1] > 1e-12) out.push(v);
  return out;
}

export function shownRuns() {
  return [...S.kept.filter((k) => !k.hidden).map((k) => ({ res: k.res, label: k.label, color: k.color })),
    ...(S.run ? [{ res: S.run, label: S.runLabel, color: S.runColor }] : [])];
}

function plotWidth() { return Math.max(320, $("#plots-col").clientWidth - 14); }

function onGrid(t, r, key) {
  const ys = displaySeries(r.res, key);
  return r.res.series.t.length === t.length && r.res.series.t[0] === t[0] ? ys : interpOnto(t, r.res.series.t, ys);
}

function timeData(spec, runs, t, liveData) {
  const data = [t];
  const series = [{ label: "t (s)" }];
  if (liveData) {
    data.push(liveData[spec.key]); series.push({ label: "live", stroke: COLORS[0], width: 2 });
    if (spec.key === "theta") { data.push(liveData.setpoint); series.push({ label: "setpoint", stroke: "#888", dash: [6, 4], width: 1 }); }
    return { data, series };
  }
  if (spec.diff) {
    const [a, b] = spec.diff;
    const ya = onGrid(t, a, spec.key), yb = onGrid(t, b, spec.key);
    data.push(ya.map((v, i) => (v == null || yb[i] == null ? null : v - yb[i])));
    series.push({ label: `${a.label.slice(0, 12)} - ${b.label.slice(0, 12)}`, stroke: "#444", width: 1.5 });
    return { data, series };
  }
  for (const r of runs) {
    data.push(onGrid(t, r, spec.key));
    series.push({ label: r.label.slice(0, 40), stroke: r.color, width: r.res === S.run ? 2 : 1.5 });
  }
  if (spec.key === "theta" && S.run?.series.setpoint) {
    data.push(onGrid(t, { res: S.run }, "setpoint")); series.push({ label: "setpoint", stroke: "#999", dash: [6, 4], width: 1 });
  }
  return { data, series };
}

function xyData(runs) {
  // uPlot's x must be one array: each run gets its own x column, drawn in the order of its samples
  const { x, y } = S.xy;
  const data = [[]];
  const series = [{ label: x }];
  const rows = [];
  runs.forEach((r, i) => {
    const xs = displaySeries(r.res, x), ys = displaySeries(r.res, y);
    for (let j = 0; j < xs.length; j++) rows.push([xs[j], i, ys[j]]);
    series.push({ label: r.label.slice(0, 40), stroke: r.color, width: r.res === S.run ? 2 : 1.5, spanGaps: false });
  });
  // sorted by x so that uPlot's cursor works; each run's points stay joined in time order by
  // drawing them as points (a loop, such as a hysteresis, shows as its dots)
  rows.sort((a, b) => a[0] - b[0]);
  data[0] = rows.map((r) => r[0]);
  runs.forEach((_, i) => { data.push(rows.map((r) => (r[1] === i ? r[2] : null))); });
  return { data, series };
}

function specs(liveData) {
  const keys = liveData ? signals().filter((k) => k in liveData) : signals();
  const out = keys.map((key) => ({ key, title: `${seriesTitle(key)} (${seriesUnit(key)})` }));
  if (!liveData && S.diff) {
    const a = S.kept[S.diff[0]], b = S.diff[1] === "run" ? { res: S.run, label: S.runLabel } : S.kept[S.diff[1]];
    if (a && b?.res) out.push({ key: S.diffKey || keys[0], diff: [a, b], title: `difference of ${S.diffKey || keys[0]} (${seriesUnit(S.diffKey || keys[0])})` });
  }
  if (!liveData && S.xy) out.push({ key: `xy:${S.xy.x}:${S.xy.y}`, xy: true, title: `${S.xy.y} against ${S.xy.x}` });
  return out;
}

function signature(list, runs, liveData) {
  // labels are not part of it: a what-if run renames the current run without a rebuild
  return JSON.stringify([list.map((s) => s.title), liveData ? "live" : runs.map((r) => r.color), plotWidth(), window.innerHeight]);
}

export function drawPlots(liveData) {
  const runs = liveData ? [] : shownRuns();
  const list = specs(liveData);
  const t = liveData ? liveData.t : unionGrid(runs);
  const sig = signature(list, runs, liveData);
  renderLegend(runs, liveData);
  if (sig === S.plotSig && S.plots.length === list.length) {
    // the same plots: only the data changes (a what-if run), zoom kept
    S.settingData = true;
    try { S.plots.forEach((p, i) => {
      const { data, series } = list[i].xy ? xyData(runs) : timeData(list[i], runs, t, liveData);
      series.forEach((s, j) => { if (p.u.series[j]) p.u.series[j].label = s.label; });
      p.u.setData(data, !S.zoom || p.xy);
      if (S.zoom && !p.xy) p.u.setScale("x", S.zoom);
    }); } finally { S.settingData = false; }
    updateCursor();
    return;
  }
  for (const p of S.plots) p.u.destroy();
  S.plots = [];
  S.plotSig = sig;
  const box = $("#plots"); box.innerHTML = "";
  const h = Math.max(90, Math.floor((window.innerHeight - 190) / Math.max(list.length, 3)) - 26);
  S.building = true;
  for (const spec of list) {
    const div = document.createElement("div"); div.className = "plot"; div.dataset.key = spec.key; box.appendChild(div);
    const read = document.createElement("div"); read.className = "plot-readout mono"; div.appendChild(read);
    const { data, series } = spec.xy ? xyData(runs) : timeData(spec, runs, t, liveData);
    if (spec.xy) for (const s of series.slice(1)) { s.points = { show: true, size: 3 }; s.paths = () => null; }
    const xUnit = spec.xy ? seriesUnit(S.xy.x) : "s";
    const yUnit = spec.xy ? seriesUnit(S.xy.y) : seriesUnit(spec.key);
    const p = { key: spec.key, div, read, xy: !!spec.xy, runs, title: spec.title };
    const u = new uPlot({
      title: spec.title, width: plotWidth(), height: spec.xy ? Math.max(h, 200) : h,
      legend: { show: false },
      cursor: spec.xy ? { drag: { x: true, y: true } } : { drag: { x: true, y: false, setScale: true }, sync: { key: "apu", scales: ["x", null] } },
      scales: { x: { time: false, range: spec.xy ? yRange : xRange }, y: { range: yRange } },
      axes: [{ label: spec.xy ? `${S.xy.x} (${xUnit})` : "t (s)", size: 34, labelSize: 14 }, { label: yUnit, labelSize: 14, space: 16, size: (_u, vals) => 32 + 7 * Math.max(4, ...(vals || []).map((v) => String(v).length)) }],
      series,
      hooks: {
        setScale: [(uu, key) => { if (key === "x" && !p.xy) syncZoom(uu); }],
        setCursor: [(uu) => cursorReadout(p, uu)],
        draw: [() => { p.drawn = S.dataGen; allDrawn(); }],
      },
    }, data, div);
    p.u = u;
    const cur = document.createElement("div"); cur.className = "cursor"; u.over.appendChild(cur); p.cur = cur;
    p.marks = [0, 1].map((i) => { const m = document.createElement("div"); m.className = `mark mark-${i ? "b" : "a"}`; u.over.appendChild(m); return m; });
    u.over.addEventListener("click", (ev) => {
      if (p.xy) return;
      const x = u.posToVal(ev.offsetX, "x");
      if (ev.shiftKey) { placeMark(x); return; }
      if (liveData || !S.run || S.dragged) return;
      setTime(x);
    });
    u.over.addEventListener("mousedown", (ev) => { S.downX = ev.clientX; S.dragged = false; });
    u.over.addEventListener("mouseup", (ev) => { S.dragged = Math.abs(ev.clientX - (S.downX ?? ev.clientX)) > 3; });
    u.over.addEventListener("dblclick", () => resetZoom());
    S.plots.push(p);
  }
  S.building = false;
  if (S.zoom) for (const p of S.plots) if (!p.xy) p.u.setScale("x", S.zoom);
  updateCursor();
}

/** When every plot has drawn the latest data, S.onDrawn (the what-if's timer) hears of it. */
function allDrawn() {
  if (!S.onDrawn || S.plots.some((p) => p.drawn !== S.dataGen)) return;
  const f = S.onDrawn; S.onDrawn = null; f(performance.now());
}

function renderLegend(runs, liveData) {
  const legend = $("#legend");
  legend.innerHTML = liveData ? `<span><span class="swatch" style="background:${COLORS[0]}"></span> live</span>` :
    runs.map((r) => `<span><span class="swatch" style="background:${r.color}"></span> ${escapeHtml(r.label)}</span>`).join("");
}

/** A zoom (drag) or a reset on one plot sets the same time range on the others. */
function syncZoom(u) {
  if (S.syncing) return;
  const { min, max } = u.scales.x;
  // only a person's zoom counts: not the plots being built, new data, or the live session's
  if (S.building || S.settingData || S.live) return;
  const all = S.run || S.kept.length ? fullSpan() : null;
  S.zoom = !all || (min <= all[0] + 1e-9 && max >= all[1] - 1e-9) ? null : { min, max };
  S.syncing = true;
  try { for (const p of S.plots) if (p.u !== u && !p.xy) p.u.setScale("x", { min, max }); } finally { S.syncing = false; }
  updateCursor();
}

function fullSpan() {
  const runs = shownRuns();
  if (!runs.length) return [0, 1];
  const lo = Math.min(...runs.map((r) => r.res.series.t[0]));
  const hi = Math.max(...runs.map((r) => r.res.series.t[r.res.series.t.length - 1]));
  return [lo, hi];
}

export function resetZoom() {
  S.zoom = null;
  const [min, max] = fullSpan();
  S.syncing = true;
  try { for (const p of S.plots) if (!p.xy) p.u.setScale("x", { min, max }); } finally { S.syncing = false; }
  updateCursor();
}

/** Each shown run's value at the cursor (and, with two marks, the deltas). */
function cursorReadout(p, u) {
  const i = u.cursor.idx;
  if (i == null) { p.read.textContent = markText(p); return; }
  const x = u.data[0][i];
  const parts = u.series.slice(1).map((s, j) => `${s.label.split(" ")[0]} ${fmt(u.data[j + 1][i], 4)}`);
  const unit = p.xy ? seriesUnit(S.xy.y) : seriesUnit(p.key);
  p.read.textContent = `${p.xy ? `${S.xy.x} ${fmt(x, 4)}` : `t ${fmt(x, 4)} s`}: ${parts.join("  ")} ${unit}${markText(p) ? `   |  ${markText(p)}` : ""}`;
}

function valueOn(p, j, x) {
  const xs = p.u.data[0], ys = p.u.data[j];
  let lo = 0, hi = xs.length - 1;
  if (x <= xs[0]) return ys[0]; if (x >= xs[hi]) return ys[hi];
  while (hi - lo > 1) { const mid = (lo + hi) >> 1; if (xs[mid] <= x) lo = mid; else hi = mid; }
  const a = ys[lo], b = ys[hi];
  if (a == null || b == null) return null;
  return a + (b - a) * (x - xs[lo]) / (xs[hi] - xs[lo]);
}

/** "A-B: dt 0.210 s, #1 +12.3, #2 +8.1": the two marks' deltas on one plot. */
export function markText(p) {
  if (S.marks.length < 2 || p.xy) return "";
  const [a, b] = S.marks;
  const d = p.u.series.slice(1).map((s, j) => {
    const va = valueOn(p, j + 1, a), vb = valueOn(p, j + 1, b);
    return `${s.label.split(" ")[0]} ${va == null || vb == null ? "n/a" : fmt(vb - va, 4)}`;
  });
  return `B-A: dt ${fmt(b - a, 4)} s, ${d.join(", ")}`;
}

export function placeMark(x) {
  S.marks = S.marks.length >= 2 ? [x] : [...S.marks, x];
  for (const p of S.plots) p.read.textContent = markText(p);
  updateCursor();
  const m = $("#measure");
  if (m) m.textContent = S.marks.length === 2 ? `Measurement ${S.plots.filter((p) => !p.xy).map((p) => `${p.key}: ${markText(p)}`).join("; ")}` : S.marks.length ? "Mark A placed: shift-click again for B." : "";
}

export function clearMarks() {
  S.marks = [];
  for (const p of S.plots) p.read.textContent = "";
  const m = $("#measure"); if (m) m.textContent = "";
  updateCursor();
}

/** The time cursor and the two marks of every plot, moved at each frame of playback. They are
 * moved by a transform only (their own compositor layer, app.css): nothing is laid out or
 * repainted, and nothing of the page's layout is read, so a page that plays costs little. */
export function updateCursor() {
  for (const p of S.plots) {
    if (!p.cur) continue;
    const show = S.run && !S.live && !p.xy;
    place(p.cur, show, p.u.valToPos(S.t, "x"));
    p.marks.forEach((m, i) => {
      const v = S.marks[i];
      place(m, show && Number.isFinite(v), Number.isFinite(v) ? p.u.valToPos(v, "x") : 0);
    });
  }
}

function place(el, show, x) {
  const display = show ? "block" : "none";
  if (el.style.display !== display) el.style.display = display;
  if (show) { el.style.transform = `translateX(${x}px)`; el.dataset.x = String(x); }
}
