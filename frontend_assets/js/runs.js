/* Runs: simulate, keep for compare, the metrics table, export. */
import { $, COLORS, S, escapeHtml, seriesConv, seriesUnit, seriesValue } from "./state.js";
import { api, errorText, markBad, say } from "./api.js";
import { overrides, scenario, shareQuery } from "./panel.js";
import { drawPlots } from "./plots.js";
import { setPlaying, setTime } from "./playback.js";
import { sendRun } from "./scene.js";
import { stopLive } from "./live.js";

export const SERIES_WANTED = ["p2", "y", "v", "theta", "current", "setpoint", "F", "gap"];

export function requestBody() {
  return { preset: $("#preset").value, params: overrides(), scenario: scenario(), output: { n_points: 601, series: SERIES_WANTED } };
}

export function describe(body) {
  const sc = body.scenario;
  const what = sc.kind === "current_step" ? `${sc.kind} ${sc.current}` : `${sc.kind} ${sc.target}`;
  const ps = [...Object.entries(body.params), ...Object.entries(sc.controller || {})].map(([k, v]) => `${k}=${v}`).join(", ");
  return ps ? `${what}, ${ps}` : what;
}

export async function runNow({ play = true } = {}) {
  if (S.busy) { S.again = true; return null; }
  stopLive();
  let body;
  try { body = requestBody(); } catch (e) { say(e.message, "error"); return null; }
  S.busy = true; $("#run").disabled = true;
  say(`Running ${describe(body)} ...`);
  try {
    const res = await api("/api/simulate", body);
    markBad(null);
    S.runCount += 1;
    S.run = res; S.runLabel = `#${S.runCount} ${describe(body)}`;
    S.runColor = nextColor();
    S.tEnd = res.series.t[res.series.t.length - 1];
    S.t = 0;
    history.replaceState(null, "", `?${shareQuery().toString()}`);
    drawPlots(); renderTable(); sendRun();
    const m = res.metrics?.p2;
    const p2Text = m && m.settled !== false ? `p2 settles (2 %) in ${settleText(m, "p2", res.params)}` : `p2 ${settleText(m, "p2", res.params)}`;
    say(`Done: ${S.runLabel}. ${p2Text}.`, "ok");
    if (play) setPlaying(true); else setTime(0);
    return res;
  } catch (e) {
    markBad(e); say(e.message, "error"); return null;
  } finally {
    S.busy = false; $("#run").disabled = false;
    if (S.again) { S.again = false; setTimeout(() => runNow(), 0); }
  }
}

let autoTimer = null;

/** A changed value re-runs by itself (when "auto-run" is on), a moment after the last change. */
export function autoRun() {
  if (!$("#autorun").checked) return;
  clearTimeout(autoTimer);
  autoTimer = setTimeout(() => runNow(), 300);
}

export function nextColor() {
  const used = new Set(S.kept.map((k) => k.color));
  return COLORS.find((c) => !used.has(c)) || COLORS[S.runCount % COLORS.length];
}

export function keepRun() {
  if (!S.run) { say("Run something first, then keep it to compare.", "error"); return; }
  if (S.kept.some((k) => k.res === S.run)) { say("This run is kept already."); return; }
  S.kept.push({ res: S.run, label: S.runLabel, color: S.runColor });
  S.runColor = nextColor();
  drawPlots(); renderTable();
  say(`Kept ${S.runLabel}. Change a parameter and Run: both traces show, a colour each.`, "ok");
}

export function clearCompare() { S.kept = []; if (S.run) S.runColor = COLORS[0]; drawPlots(); renderTable(); }

const REASON_TEXT = {
  limit_cycle: "limit cycle",
  still_moving: "still moving at the end",
  saturated: "current saturated",
  on_stop: "ends on a stop",
};

/** "0.631 s", or "does not settle: limit cycle 40-90 deg" from the model's settled and reason. */
export function settleText(m, key, params) {
  if (!m) return "—";
  if (m.settled !== false) return m.settling_time_2pct == null ? "—" : `${m.settling_time_2pct.toFixed(3)} s`;
  let why = REASON_TEXT[m.reason] || m.reason;
  if (m.reason === "limit_cycle" && m.detail) {
    const conv = seriesConv(key, params);
    const lo = seriesValue(m.detail.min, conv), hi = seriesValue(m.detail.max, conv);
    why += ` ${lo.toFixed(0)}-${hi.toFixed(0)} ${seriesUnit(key)}`;
  }
  return `does not settle: ${why}`;
}

export function renderTable() {
  const rows = [...S.kept.map((k) => ({ res: k.res, label: k.label, color: k.color })), ...(S.run && !S.kept.some((k) => k.res === S.run) ? [{ res: S.run, label: S.runLabel, color: S.runColor }] : [])];
  const s = (v, f = 3) => (v == null || !Number.isFinite(v) ? "—" : v.toFixed(f));
  // stepinfo's values of a series that did not settle stay, flagged: they hide a limit cycle
  const flag = (m, text) => (m && m.settled === false ? `<span class="unsettled" title="not settled: ${escapeHtml(settleText(m, "theta"))}">${text} *</span>` : text);
  $("#metrics tbody").innerHTML = rows.map((r) => {
    const m = r.res.metrics || {}, p = m.p2 || {}, th = m.theta || {}, prm = r.res.params;
    return `<tr><td><span class="swatch" style="background:${r.color}"></span></td><td>${escapeHtml(r.label)}</td>` +
      `<td>${escapeHtml(settleText(p, "p2", prm))}</td><td>${flag(p, `${s(p.t63)} s`)}</td><td>${s(seriesValue(th.final_value, seriesConv("theta")), 1)} ${seriesUnit("theta")}</td>` +
      `<td>${escapeHtml(settleText(th, "theta", prm))}</td><td>${flag(th, `${s(th.overshoot_pct, 1)} %`)}</td></tr>`;
  }).join("");
}

export function download(name, blob) {
  const a = document.createElement("a"); a.href = URL.createObjectURL(blob); a.download = name;
  document.body.appendChild(a); a.click(); setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 1000);
}

export async function exportCsv() {
  let body; try { body = requestBody(); } catch (e) { say(e.message, "error"); return; }
  try {
    const res = await fetch("/api/simulate?format=csv", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
    if (!res.ok) { let d = null; try { d = await res.json(); } catch { /* not JSON */ } throw new Error(errorText(res.status, d)); }
    download("apu-servo-run.csv", await res.blob());
  } catch (e) { say(`Export failed: ${e.message}`, "error"); }
}

export function exportJson() {
  if (!S.run) { say("Run something first.", "error"); return; }
  download("apu-servo-run.json", new Blob([JSON.stringify(S.run)], { type: "application/json" }));
}
