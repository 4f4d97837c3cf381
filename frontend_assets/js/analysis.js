/* The analysis tools beside the plots: the signal chooser, the XY plot, the difference of two
 * runs, the linearisation (Eq. 8, Bode, margins: POST /api/linearize) and sweeps and Monte Carlo
 * batches (POST /api/jobs) with a progress bar, a results table and a plot. Every list (series,
 * parameters, units) comes from GET /api/params; the answers' extra fields are ignored. */
import { $, COLORS, S, escapeHtml, fmt, seriesUnit, toDisplay } from "./state.js";
import { api, markBad, say } from "./api.js";
import { overrides, paramRows, scenario } from "./panel.js";
import { DEFAULT_SIGNALS, clearMarks, drawPlots, plottable, resetZoom, safeRange, seriesTitle } from "./plots.js";
import { stopLive } from "./live.js";

const opt = (v, text, sel) => `<option value="${escapeHtml(v)}"${sel ? " selected" : ""}>${escapeHtml(text)}</option>`;

/** The signal chooser (every series the model returns) and the XY and difference selectors. */
export function buildSignalChooser() {
  const keys = plottable();
  const chosen = new Set(S.signals || DEFAULT_SIGNALS);
  $("#signal-list").innerHTML = keys.map((k) =>
    `<label title="${escapeHtml(seriesTitle(k))} (${escapeHtml(seriesUnit(k))})"><input type="checkbox" data-signal="${k}"${chosen.has(k) ? " checked" : ""}> ${k}</label>`).join("");
  const xs = keys.map((k) => opt(k, `${k} (${seriesUnit(k)})`, false)).join("");
  $("#xy-x").innerHTML = xs; $("#xy-y").innerHTML = xs;
  $("#xy-x").value = S.xy?.x || "p2"; $("#xy-y").value = S.xy?.y || "theta";
  $("#xy-on").checked = !!S.xy;
  $("#diff-key").innerHTML = keys.map((k) => opt(k, k, k === (S.diffKey || "theta"))).join("");
}

export function signalsChanged() {
  const picked = [...document.querySelectorAll("[data-signal]")].filter((c) => c.checked).map((c) => c.dataset.signal);
  S.signals = picked.length ? picked : null;
  S.xy = $("#xy-on").checked ? { x: $("#xy-x").value, y: $("#xy-y").value } : null;
  drawPlots();
}

/** The kept runs (and the current one) a difference can be taken of. */
export function fillDiffRuns() {
  const items = [...S.kept.map((k, i) => [String(i), k.label]), ...(S.run ? [["run", `current: ${S.runLabel}`]] : [])];
  for (const id of ["#diff-a", "#diff-b"]) {
    const el = $(id), was = el.value;
    el.innerHTML = items.map(([v, t]) => opt(v, t.slice(0, 50), v === was)).join("");
  }
  if (!$("#diff-a").value && items[0]) $("#diff-a").value = items[0][0];
  if (items[1] && $("#diff-b").value === $("#diff-a").value) $("#diff-b").value = items[items.length - 1][0];
}

export function showDiff() {
  const a = $("#diff-a").value, b = $("#diff-b").value;
  if (a === "" || b === "" || a === b) { say("Choose two different runs (keep one first).", "error"); return; }
  if (a === "run") { say("The first run of a difference is a kept one.", "error"); return; }
  S.diff = [Number(a), b === "run" ? "run" : Number(b)];
  S.diffKey = $("#diff-key").value;
  drawPlots();
}

export function clearDiff() { S.diff = null; drawPlots(); }

export function wireSignalTools() {
  $("#signal-list").addEventListener("change", signalsChanged);
  for (const id of ["#xy-on", "#xy-x", "#xy-y"]) $(id).addEventListener("change", signalsChanged);
  $("#diff-show").addEventListener("click", showDiff);
  $("#diff-clear").addEventListener("click", clearDiff);
  $("#diff-a").addEventListener("focus", fillDiffRuns);
  $("#diff-b").addEventListener("focus", fillDiffRuns);
  $("#zoom-reset").addEventListener("click", resetZoom);
  $("#marks-clear").addEventListener("click", clearMarks);
  S.signalsChanged = buildSignalChooser;
}

// --- the linearisation ------------------------------------------------------------------------

function linPlot(el, title, w, ys, labels, yLabel, old) {
  if (old) old.destroy();
  const width = Math.max(300, $("#analysis-card").clientWidth - 24);
  return new uPlot({
    title, width, height: 170, legend: { show: true },
    scales: { x: { time: false, distr: 3 }, y: { range: (_u, lo, hi) => safeRange(lo, hi) } },
    axes: [{ label: "w (rad/s)", size: 34 }, { label: yLabel, size: 56 }],
    series: [{ label: "w (rad/s)" }, ...ys.map((_, i) => ({ label: labels[i], stroke: COLORS[i], width: 2 }))],
  }, [w, ...ys], el);
}

/** The linear model at the chosen opening: Eq. 8's time constant and gain, Bode, margins. */
export async function linearise() {
  stopLive();
  let body;
  try {
    const sc = scenario();
    body = { preset: $("#preset").value, params: overrides(), theta: `${$("#lin-theta").value.trim()} deg` };
    if (sc.controller) body.controller = sc.controller;
  } catch (e) { say(e.message, "error"); return; }
  const out = $("#lin-out");
  out.textContent = "linearising ...";
  try {
    const r = await api("/api/linearize", body);
    const e8 = r.eq8 || {}, m = r.margins || {};
    const deg = (v) => (v == null ? "—" : `${fmt(v, 4)} deg`);
    const db = (v) => (v == null ? "none (infinite)" : `${fmt(v, 4)} dB`);
    const gain = r.dc_gain_theta == null ? "—" : `${fmt(r.dc_gain_theta * 180 / Math.PI / 1000, 4)} deg/mA`;
    out.innerHTML = `<table class="kv">` +
      `<tr><th>Eq. 8 time constant tau</th><td>${e8.tau == null ? "—" : `${fmt(e8.tau, 4)} s`}</td></tr>` +
      `<tr><th>Eq. 8 gain dp2/dx1</th><td>${e8.gain == null ? "—" : `${fmt(e8.gain / 1e3 / 1e3, 4)} kPa/mm`}</td></tr>` +
      `<tr><th>slowest time constant</th><td>${r.time_constant == null ? "—" : `${fmt(r.time_constant, 4)} s`}</td></tr>` +
      `<tr><th>static gain theta/current</th><td>${gain}</td></tr>` +
      `<tr><th>operating point</th><td>${fmt(r.current * 1e3, 4)} mA, p2 ${fmt(toDisplay(r.p2, S.meta.series.p2) , 4)} ${escapeHtml(seriesUnit("p2"))}</td></tr>` +
      `<tr><th>gain margin</th><td>${db(m.gain_margin_db)}${m.phase_crossover_w ? ` at ${fmt(m.phase_crossover_w, 4)} rad/s` : ""}</td></tr>` +
      `<tr><th>phase margin</th><td>${deg(m.phase_margin_deg)}${m.gain_crossover_w ? ` at ${fmt(m.gain_crossover_w, 4)} rad/s` : ""}</td></tr></table>`;
    const b = r.bode?.theta;
    if (b) {
      S.bodeMag = linPlot($("#bode-mag"), "Bode of theta / current: magnitude", b.w, [b.mag_db], ["|G| (dB)"], "dB", S.bodeMag);
      S.bodePhase = linPlot($("#bode-phase"), "phase", b.w, [b.phase_deg], ["phase (deg)"], "deg", S.bodePhase);
    }
    say(`Linearised at theta = ${$("#lin-theta").value} deg.`, "ok");
  } catch (e) { out.textContent = ""; markBad(e); say(e.message, "error"); }
}

// --- batches: a sweep or a Monte Carlo through /api/jobs -------------------------------------

function jobBody() {
  const base = { preset: $("#preset").value, params: overrides(), scenario: scenario() };
  const name = $("#job-param").value;
  const row = paramRows().find((r) => r.name === name);
  const unit = row.display_unit && row.display_unit !== "1" ? ` ${row.display_unit}` : "";
  if ($("#job-kind").value === "sweep") {
    const vals = $("#job-values").value.split(",").map((s) => s.trim()).filter(Boolean);
    if (!vals.length || vals.some((v) => !Number.isFinite(Number(v)))) throw new Error(`Bad value: the sweep's values "${$("#job-values").value}" are not numbers (${row.display_unit})`);
    const body = { ...base, kind: "sweep", vary: { [name]: vals.map((v) => (unit ? `${v}${unit}` : Number(v))) } };
    if ($("#job-hold").checked) body.hold = ["n"];
    return body;
  }
  const hw = $("#job-values").value.split(",")[0].trim();
  if (!Number.isFinite(Number(hw))) throw new Error(`Bad value: the half width "${hw}" is not a number (${row.display_unit})`);
  const delta = row.display_unit === "degC" ? "delta_degC" : row.display_unit;
  return { ...base, kind: "monte_carlo", samples: Number($("#job-samples").value) || 20, seed: 0,
    tolerances: { [name]: { dist: "uniform", half_width: unit ? `${hw} ${delta}` : Number(hw) } } };
}

/** Submit a job and follow it with the progress bar; its rows (case order). */
export async function followJob(body, bar, text) {
  const job = await api("/api/jobs", body);
  S.job = job.id;
  for (;;) {
    const st = await api(job.links.self, null, { method: "GET" });
    bar.max = st.progress.total || 1; bar.value = st.progress.done;
    text.textContent = `${st.state}: case ${st.progress.done} of ${st.progress.total}${st.progress.failed ? ` (${st.progress.failed} failed)` : ""}`;
    if (st.state === "done") break;
    if (st.state === "failed" || st.state === "cancelled") throw new Error(`The job ${st.state}: ${st.error || ""}`);
    await new Promise((r) => setTimeout(r, 200));
  }
  return (await api(job.links.results, null, { method: "GET" })).rows;
}

function colUnit(c) {
  if (c.endsWith("_pct")) return "%";
  if (c.includes("time") || c.endsWith("t63")) return "s";
  const r = paramRows().find((x) => x.name === c);
  return r ? r.display_unit : "";
}

function colValue(c, v) {
  const r = paramRows().find((x) => x.name === c);
  return r && typeof v === "number" ? toDisplay(v, r) : v;
}

export async function runBatch() {
  stopLive();
  let body;
  try { body = jobBody(); } catch (e) { say(e.message, "error"); return; }
  const bar = $("#job-progress"), text = $("#job-status");
  bar.hidden = false; bar.value = 0;
  $("#job-run").disabled = true;
  try {
    const rows = await followJob(body, bar, text);
    const name = $("#job-param").value, metric = $("#job-metric").value;
    const cols = [name, ...new Set(rows.flatMap((r) => Object.keys(r)).filter((k) => k.includes(".") && !k.startsWith("series")))];
    const shown = [name, metric, ...cols.filter((c) => c !== name && c !== metric && /settling_time_2pct|final_value|overshoot/.test(c))].slice(0, 6);
    $("#job-table").innerHTML = `<thead><tr><th>case</th>${shown.map((c) => `<th>${escapeHtml(c)}${colUnit(c) ? ` (${escapeHtml(colUnit(c))})` : ""}</th>`).join("")}<th></th></tr></thead><tbody>` +
      rows.map((r, i) => `<tr><td>${i + 1}</td>${shown.map((c) => `<td>${r[c] == null ? "—" : escapeHtml(fmt(colValue(c, r[c]), 4))}</td>`).join("")}<td>${r.ok === false ? escapeHtml(String(r.error || "failed").slice(0, 80)) : ""}</td></tr>`).join("") + "</tbody>";
    const pts = rows.map((r) => [colValue(name, r[name]), r[metric]]).filter(([x, y]) => Number.isFinite(x) && Number.isFinite(y)).sort((a, b) => a[0] - b[0]);
    if (S.jobPlot) S.jobPlot.destroy();
    const w = Math.max(300, $("#analysis-card").clientWidth - 24);
    S.jobPlot = new uPlot({
      title: `${metric} against ${name}`, width: w, height: 200, legend: { show: false },
      scales: { x: { time: false, range: (_u, lo, hi) => safeRange(lo, hi) }, y: { range: (_u, lo, hi) => safeRange(lo, hi) } },
      axes: [{ label: `${name} (${colUnit(name)})`, size: 34 }, { label: `${metric} (${colUnit(metric)})`, size: 56 }],
      series: [{}, { stroke: COLORS[0], width: body.kind === "sweep" ? 2 : 0, points: { show: true, size: 5 } }],
    }, [pts.map((p) => p[0]), pts.map((p) => p[1])], $("#job-plot"));
    const bad = rows.filter((r) => r.ok === false).length;
    say(`Job done: ${rows.length} case(s)${bad ? `, ${bad} could not run` : ""}.`, "ok");
  } catch (e) { markBad(e); say(e.message, "error"); text.textContent = ""; }
  finally { $("#job-run").disabled = false; }
}

export function buildBatchForm() {
  const rows = paramRows().filter((r) => !r.choices?.length && r.display_range);
  $("#job-param").innerHTML = rows.map((r) => opt(r.name, `${r.name} (${r.display_unit})`, r.name === "d1")).join("");
  const metrics = (S.meta.series && ["p2", "theta", "y"]) || [];
  const names = ["settling_time_2pct", "t63", "final_value", "overshoot_pct", "rise_time"];
  $("#job-metric").innerHTML = metrics.flatMap((s) => names.map((n) => opt(`${s}.${n}`, `${s}.${n}`, `${s}.${n}` === "p2.settling_time_2pct"))).join("");
  const kindChanged = () => {
    const sweep = $("#job-kind").value === "sweep";
    $("#job-values-label").firstChild.textContent = sweep ? "values " : "half width ";
    $("#job-values").value = sweep ? "0.5, 0.75, 1, 1.25" : "0.05";
    $("#job-samples-label").hidden = sweep;
    $("#job-hold-label").hidden = !sweep;
  };
  $("#job-kind").addEventListener("change", kindChanged);
  kindChanged();
  $("#job-run").addEventListener("click", runBatch);
  $("#lin-run").addEventListener("click", linearise);
}
