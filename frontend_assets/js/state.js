/* The page's state (one object, S), its DOM helpers and the display units served by GET /api/params. */

export const $ = (sel) => document.querySelector(sel);

export const $$ = (sel) => Array.from(document.querySelectorAll(sel));

export const COLORS = ["#1f6feb", "#d9822b", "#2e7d32", "#8e24aa", "#c62828", "#00838f", "#6d4c41", "#5d6d7e"];

export const S = {
  meta: null, sid: null, sceneWs: null, sceneClients: 0,
  run: null, runLabel: "", runColor: COLORS[0], runCount: 0, kept: [],
  t: 0, tEnd: 1, playing: false, lastFrame: 0, lastSent: 0,
  plots: [], busy: false, live: null, liveBuf: null, demo: -1,
  // the analysis tools: the plotted signals (null: the default), the XY plot {x, y}, the zoomed
  // time range, the two measurement marks, the difference plot [kept index, kept index | "run"]
  signals: null, xy: null, zoom: null, marks: [], diff: null, diffKey: null,
  plotSig: "", dataGen: 0, onDrawn: null, whatif: { latencies: [], inflight: null, pending: null },
};

export function toDisplay(v, row) {
  if (v === null || v === undefined) return null;
  return v * (row.display_scale ?? 1) + (row.display_offset ?? 0);
}

export function fromDisplay(v, row) { return (v - (row.display_offset ?? 0)) / (row.display_scale ?? 1); }

/** The conversion of a series in a run: a gauge unit is relative to the run's own ambient (p0). */
export function seriesConv(key, params) {
  const row = (S.meta?.series[key]) || {};
  const scale = row.display_scale ?? 1;
  const ref = row.gauge_reference && params ? params[row.gauge_reference] : undefined;
  return { scale, offset: ref !== undefined ? -ref * scale : (row.display_offset ?? 0) };
}

export function seriesUnit(key) { return (S.meta?.series[key]?.display_unit) || ""; }

export function seriesValue(v, conv) { return v == null ? null : v * conv.scale + conv.offset; }

export function fmt(v, digits = 4) {
  if (v === null || v === undefined || !Number.isFinite(v)) return "";
  const r = Number(v.toPrecision(digits));
  return String(r);
}

export function escapeHtml(s) { return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]); }

/** "theta 80.0 deg   p2 62.0 kPa gauge   y 40.0 mm": the clock's readout, in the served units. */
export function readout(get, params, keys = ["theta", "p2", "y"]) {
  return keys.map((k) => `${k} ${fmt1(seriesValue(get(k), seriesConv(k, params)))} ${seriesUnit(k)}`).join("   ");
}

export function fmt1(v) { return v == null || !Number.isFinite(v) ? "" : v.toFixed(1); }
