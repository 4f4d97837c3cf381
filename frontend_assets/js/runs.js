/* Runs: simulate, keep for compare (hide, rename, delete), labels that show what differs, the
 * metrics table, export of every run on screen (CSV, JSON, PNG). */
import { $, COLORS, S, escapeHtml, fmt, seriesConv, seriesUnit, seriesValue, toDisplay } from "./state.js";
import { api, markBad, say } from "./api.js";
import { overrides, scenario } from "./panel.js";
import { drawPlots, shownRuns } from "./plots.js";
import { setPlaying, setTime } from "./playback.js";
import { sendRun } from "./scene.js";
import { stopLive } from "./live.js";
import { runUrl } from "./pagestate.js";

export function requestBody() {
  // every series the model returns: the signal chooser may plot any of them
  return { preset: $("#preset").value, params: overrides(), scenario: scenario(), output: { n_points: 601 } };
}

/** The facts of a request, flat: {"kind": "angle_step", "target": "80 deg", "t_end": "3 s", "d1": ...}. */
export function facts(body) {
  const sc = body.scenario || {};
  const out = { preset: body.preset, kind: sc.kind };
  if (sc.kind === "current_step") out.current = sc.current; else out.target = sc.target;
  out.t_end = `${sc.t_end} s`;
  if (sc.start && sc.start !== "unpressurised") out.start = sc.start;
  for (const [k, v] of Object.entries(body.params || {})) out[k] = v;
  for (const [k, v] of Object.entries(sc.controller || {})) out[k] = v;
  return out;
}

export function describe(body) {
  const f = facts(body);
  const what = `${f.kind} ${f.current ?? f.target}`;
  const ps = Object.entries(f).filter(([k]) => !["preset", "kind", "target", "current", "t_end"].includes(k)).map(([k, v]) => `${k}=${v}`);
  return [what, ...ps, `t_end=${f.t_end}`].join(", ");
}

/** The value a request leaves at its default: the preset's parameter, the controller's gain. */
function unchanged(key, body) {
  const row = S.meta.parameters.find((r) => r.name === key);
  if (row) {
    const si = S.meta.presets[body?.preset || "paper"]?.values[key];
    if (si == null) return "auto";
    if (row.choices?.length) return si;
    return `${fmt(toDisplay(si, row), 4)}${row.display_unit && row.display_unit !== "1" ? ` ${row.display_unit}` : ""}`;
  }
  const c = (S.meta.controller || []).find((d) => d.name === key);
  if (c) return typeof c.default === "boolean" ? String(c.default) : `${fmt(toDisplay(c.default, c), 4)} ${c.display_unit || ""}`.trim();
  if (key === "start") return "unpressurised";
  return "-";
}

/** Labels that name what differs between the runs on screen (t_end included); a name wins. */
export function relabel() {
  const items = [...S.kept, ...(S.run && S.runBody ? [{ body: S.runBody, n: S.runN, current: true }] : [])];
  const all = items.map((it) => facts(it.body || {}));
  const keys = new Set(all.flatMap((f) => Object.keys(f)));
  const differ = [...keys].filter((k) => new Set(all.map((f) => String(f[k] ?? "-"))).size > 1);
  for (const [i, it] of items.entries()) {
    const f = all[i];
    const auto = items.length < 2 || !differ.length ? describe(it.body || {}) : differ.map((k) => `${k}=${f[k] ?? unchanged(k, it.body)}`).join(", ");
    const label = it.name || `#${it.n} ${auto}`;
    if (it.current) S.runLabel = label; else it.label = label;
  }
}

export async function runNow({ play = true } = {}) {
  if (S.busy) { S.again = true; return null; }
  stopLive();
  let body;
  try { body = requestBody(); } catch (e) { say(e.message, "error"); return null; }
  S.busy = true; $("#run").disabled = true;
  S.whatif.abort?.abort();
  say(`Running ${describe(body)} ...`);
  try {
    const res = await api("/api/simulate", body);
    markBad(null);
    S.runCount += 1;
    showRun(res, body, S.runCount, { keepTime: false });
    const m = res.metrics?.p2;
    say(`Done: ${S.runLabel}. ${p2Sentence(m, res.params)}.`, "ok");
    if (play) setPlaying(true); else setTime(0);
    return res;
  } catch (e) {
    markBad(e); say(e.message, "error"); return null;
  } finally {
    S.busy = false; $("#run").disabled = false;
    if (S.again) { S.again = false; setTimeout(() => runNow(), 0); }
  }
}

/** Put a run on screen: the plots, the table, the scene, the address (what is on screen). */
export function showRun(res, body, n, { keepTime = true, scene = true } = {}) {
  if (!keepTime || !S.runColor) S.runColor = nextColor();
  S.run = res; S.runBody = body; S.runN = n;
  relabel();
  S.tEnd = res.series.t[res.series.t.length - 1];
  S.t = keepTime ? Math.min(S.t, S.tEnd) : 0;
  // the address names the run on screen (not the panel's unrun values)
  history.replaceState(null, "", runUrl(body));
  S.dataGen += 1;
  drawPlots(); renderTable();
  if (scene) sendRun();
}

/** "p2 settles (2 %) in 0.631 s", "p2 does not settle: limit cycle 40-90 deg", never "in no time". */
export function p2Sentence(m, params) {
  if (!m) return "p2: no metrics";
  if (m.settled === false) return `p2 ${settleText(m, "p2", params)}`;
  if (m.settling_time_2pct == null) return "p2 has no 2 % settling time";
  return `p2 settles (2 %) in ${settleText(m, "p2", params)}`;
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
  S.kept.push({ res: S.run, body: S.runBody, n: S.runN, label: S.runLabel, color: S.runColor, name: null, hidden: false });
  S.runColor = nextColor();
  relabel(); drawPlots(); renderTable();
  say(`Kept ${S.runLabel}. Change a parameter and Run: both traces show, a colour each.`, "ok");
}

export function clearCompare() { S.kept = []; S.diff = null; if (S.run) S.runColor = COLORS[0]; relabel(); drawPlots(); renderTable(); }

export function hideKept(i) { const k = S.kept[i]; if (!k) return; k.hidden = !k.hidden; drawPlots(); renderTable(); }

export function renameKept(i, name) { const k = S.kept[i]; if (!k) return; k.name = name?.trim() || null; relabel(); drawPlots(); renderTable(); }

export function deleteKept(i) {
  S.kept.splice(i, 1);
  S.diff = null;
  relabel(); drawPlots(); renderTable();
}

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
  let why = REASON_TEXT[m.reason] || m.reason || "not settled";
  if (m.reason === "limit_cycle" && m.detail) {
    const conv = seriesConv(key, params);
    const lo = seriesValue(m.detail.min, conv), hi = seriesValue(m.detail.max, conv);
    why += ` ${lo.toFixed(0)}-${hi.toFixed(0)} ${seriesUnit(key)}`;
  }
  return `does not settle: ${why}`;
}

/** A number with its unit, or "—" alone (never "— s"). */
export function valueText(v, unit, digits = 3) {
  return v == null || !Number.isFinite(v) ? "—" : `${v.toFixed(digits)}${unit ? ` ${unit}` : ""}`;
}

function tableRows() {
  const kept = S.kept.map((k, i) => ({ res: k.res, label: k.label, color: k.color, kept: i, hidden: k.hidden }));
  const cur = S.run && !S.kept.some((k) => k.res === S.run) ? [{ res: S.run, label: S.runLabel, color: S.runColor, kept: null }] : [];
  return [...kept, ...cur];
}

export function renderTable() {
  // a series that does not settle has no settling time, t63 or overshoot worth a number: the
  // model's reason says why (a limit cycle with its band)
  $("#metrics tbody").innerHTML = tableRows().map((r) => {
    const m = r.res.metrics || {}, p = m.p2 || {}, th = m.theta || {}, prm = r.res.params;
    const ok = (x) => x.settled !== false;
    const tools = r.kept == null ? "" :
      `<span class="run-tools"><button data-run-hide="${r.kept}" title="Hide or show this run">${r.hidden ? "show" : "hide"}</button>` +
      `<button data-run-rename="${r.kept}" title="Rename this run">rename</button>` +
      `<button data-run-delete="${r.kept}" title="Delete this run">delete</button></span>`;
    return `<tr class="${r.hidden ? "hidden-run" : ""}"><td><span class="swatch" style="background:${r.color}"></span></td><td>${escapeHtml(r.label)} ${tools}</td>` +
      `<td>${escapeHtml(settleText(p, "p2", prm))}</td><td>${ok(p) ? valueText(p.t63, "s") : "—"}</td>` +
      `<td>${valueText(seriesValue(th.final_value, seriesConv("theta", prm)), seriesUnit("theta"), 1)}</td>` +
      `<td>${escapeHtml(settleText(th, "theta", prm))}</td><td>${ok(th) ? valueText(th.overshoot_pct, "%", 1) : "—"}</td></tr>`;
  }).join("");
}

export function download(name, blob) {
  const a = document.createElement("a"); a.href = URL.createObjectURL(blob); a.download = name;
  document.body.appendChild(a); a.click(); setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 1000);
}

function versionsLine() {
  const v = S.meta.versions;
  return `# apu-servo format_version=${v.format_version} model_version=${v.model_version}\n`;
}

function exportRuns() {
  const kept = S.kept.filter((k) => !k.hidden).map((k) => ({ res: k.res, label: k.label, body: k.body }));
  const cur = S.run && !S.kept.some((k) => k.res === S.run) ? [{ res: S.run, label: S.runLabel, body: S.runBody }] : [];
  return [...kept, ...cur];
}

/** The CSV of what is on screen: every shown run (SI, units in the header), not a fresh run. */
export function runsCsv() {
  const runs = exportRuns();
  const names = ["t", ...Object.keys(S.meta.series).filter((k) => k !== "t" && runs.some((r) => r.res.series[k]))];
  const unit = (k) => S.meta.series[k]?.unit || "";
  const many = runs.length > 1;
  const cell = (v) => (v == null || !Number.isFinite(v) ? "" : String(v));
  const q = (s) => `"${String(s).replace(/"/g, '""')}"`;
  const lines = [(many ? ["run"] : []).concat(names.map((k) => `${k} [${unit(k)}]`)).join(",")];
  for (const r of runs) {
    const s = r.res.series;
    for (let i = 0; i < s.t.length; i++) lines.push((many ? [q(r.label)] : []).concat(names.map((k) => cell(s[k]?.[i]))).join(","));
  }
  return `${versionsLine()}${lines.join("\n")}\n`;
}

/** One run: the run's own JSON (as POST /api/simulate gives it) with its label and request;
 * several: {format_version, model_version, units, runs: [...]}. */
export function runsJson() {
  const v = S.meta.versions;
  const runs = exportRuns().map((r) => ({ ...r.res, label: r.label, request: r.body }));
  if (runs.length === 1) return { format_version: v.format_version, model_version: v.model_version, ...runs[0] };
  return { format_version: v.format_version, model_version: v.model_version, units: Object.fromEntries(Object.entries(S.meta.series).map(([k, x]) => [k, x.unit])), runs };
}

export function exportCsv() {
  if (!S.run) { say("Run something first.", "error"); return; }
  download("apu-servo-runs.csv", new Blob([runsCsv()], { type: "text/csv" }));
}

export function exportJson() {
  if (!S.run) { say("Run something first.", "error"); return; }
  download("apu-servo-runs.json", new Blob([JSON.stringify(runsJson())], { type: "application/json" }));
}

/** The plots as one PNG: every plot's canvas stacked, with its title. */
export function plotsPng() {
  const plots = S.plots.filter((p) => p.u);
  const w = Math.max(...plots.map((p) => p.u.ctx.canvas.width));
  const hs = plots.map((p) => p.u.ctx.canvas.height + 24);
  const c = document.createElement("canvas"); c.width = w; c.height = hs.reduce((a, b) => a + b, 30);
  const g = c.getContext("2d");
  g.fillStyle = "#fff"; g.fillRect(0, 0, c.width, c.height);
  g.fillStyle = "#000"; g.font = "14px sans-serif";
  g.fillText(shownRuns().map((r) => r.label).join("   |   ").slice(0, 300), 8, 20);
  let y = 30;
  plots.forEach((p, i) => { g.fillText(p.title, 8, y + 16); g.drawImage(p.u.ctx.canvas, 0, y + 22); y += hs[i]; });
  return c;
}

export function exportPng() {
  if (!S.plots.length) return;
  plotsPng().toBlob((b) => download("apu-servo-plots.png", b), "image/png");
}
