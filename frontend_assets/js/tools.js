/* The engineering tools: the Tune button (POST /api/tune) and the stability map (a stability_map job). */
import { $, S, escapeHtml, fmt, toDisplay } from "./state.js";
import { api, markBad, say } from "./api.js";
import { controller, controllerDefs, displayValueOf, markChanged, overrides, paramRows, scenarioChanged } from "./panel.js";
import { runNow } from "./runs.js";
import { interpOnto } from "./plots.js";
import { showStudy, runJob } from "./studies.js";
import { stopLive } from "./live.js";

const DEG = Math.PI / 180;
// the classes of model.stability (one colour each); a row's class comes from the server
export const CLASS_COLORS = {
  settles: "#2e7d32", limit_cycle: "#c62828", saturates: "#d9822b", still_moving: "#8e24aa",
  on_stop: "#5d6d7e", cannot_hold: "#1d2330",
};
// the map's axes (SI): V 25 .. 125 mL, d1 0.25 .. 1.25 mm (the paper's Section 4.2 ranges), n held
const MAP = { x: "V", y: "d1", side: 16, range: { V: [25e-6, 125e-6], d1: [0.25e-3, 1.25e-3] } };

function targetText() { return `${$("#sc-target").value.trim()} deg`; }

/** Tune at the form's target: fill the gains in, show the step before and after, run again. */
export async function tuneNow() {
  stopLive();
  let body;
  try {
    body = { preset: $("#preset").value, params: overrides(), target: targetText(), controller: controller(),
      scenario: { t_end: Number($("#sc-tend").value), start: $("#sc-start").value } };
  } catch (e) { say(e.message, "error"); return; }
  const btn = $("#tune");
  btn.disabled = true;
  say(`Tuning at ${body.target} ...`);
  try {
    const out = await api("/api/tune", body);
    if (!out.gains) { say(`No gains found: ${out.reason}`, "error"); return; }
    for (const d of controllerDefs()) {
      const el = document.getElementById(`c-${d.name}`);
      if (!el || !(d.name in out.gains)) continue;
      el.value = fmt(toDisplay(out.gains[d.name], d), 4);
      el.classList.toggle("changed", el.value !== el.dataset.default);
    }
    const b = out.steps.before, a = out.steps.after;
    const deg = (xs) => xs.map((v) => (v == null ? null : v / DEG));
    const m = out.margins, v = out.verification.metrics;
    const settle = (x) => (x.metrics.settled ? `settles in ${fmt(x.metrics.settling_time_2pct, 3)} s` : `does not settle (${x.metrics.reason})`);
    showStudy(`Tune at ${body.target}: the closed-loop step before and after`, "t (s)", "theta (deg)", a.t,
      [interpOnto(a.t, b.t, deg(b.theta)), deg(a.theta)], ["before", "after"],
      `Before: ${settle(b)}. After: ${settle(a)}, overshoot ${fmt(v.overshoot_pct, 2)} %. ` +
      `Phase margin ${fmt(m.phase_margin_deg, 3)} deg at ${fmt(m.gain_crossover_w, 3)} rad/s; Nyquist: ` +
      `${m.encirclements} encirclement(s) of -1 around ${m.open_loop_unstable} unstable open-loop pole(s), ` +
      `closed loop ${m.stable ? "stable" : "unstable"}.${out.meets_spec ? "" : ` Misses: ${out.misses.join(", ")}.`}`);
    $("#study-card").dataset.tool = "tune";
    say(`Tuned: ${out.meets_spec ? "meets the spec" : `misses ${out.misses.join(", ")}`}.`, out.meets_spec ? "ok" : "error");
    await runNow({ play: true });
  } catch (e) { markBad(e); say(e.message, "error"); } finally { btn.disabled = false; }
}

function linspace(a, b, n) { return Array.from({ length: n }, (_, k) => a + (b - a) * k / (n - 1)); }

/** The stability map of V x d1 (n held) for the closed-loop step to the form's target: one job. */
export async function runMap() {
  stopLive();
  let base;
  try { base = { preset: $("#preset").value, params: overrides() }; } catch (e) { say(e.message, "error"); return; }
  const rows = paramRows();
  const rx = rows.find((r) => r.name === MAP.x), ry = rows.find((r) => r.name === MAP.y);
  const xs = linspace(...MAP.range[MAP.x], MAP.side), ys = linspace(...MAP.range[MAP.y], MAP.side);
  const prog = $("#study-progress");
  try {
    const out = await runJob({ kind: "stability_map", ...base, vary: { [MAP.x]: xs, [MAP.y]: ys }, hold: ["n"],
      scenario: { kind: "angle_step", target: targetText(), t_end: Number($("#sc-tend").value) } }, prog);
    prog.textContent = "";
    drawMap(out, xs, ys, rx, ry);
    say(`Stability map done: ${out.length} cases.`, "ok");
  } catch (e) { prog.textContent = ""; markBad(e); say(e.message, "error"); }
}

function drawMap(out, xs, ys, rx, ry) {
  const card = $("#map-card");
  card.hidden = false;
  const cv = $("#map-canvas");
  const n = xs.length, m = ys.length, cell = Math.floor(Math.min(360, card.clientWidth - 80) / n);
  cv.width = n * cell; cv.height = m * cell;
  const g = cv.getContext("2d");
  const grid = {};
  for (const r of out) {
    const i = xs.findIndex((x) => Math.abs(x - r[MAP.x]) <= 1e-9 * Math.abs(x));
    const j = ys.findIndex((y) => Math.abs(y - r[MAP.y]) <= 1e-9 * Math.abs(y));
    if (i < 0 || j < 0) continue;
    grid[`${i},${j}`] = r;
    g.fillStyle = CLASS_COLORS[r.class] || "#ffffff";
    g.fillRect(i * cell, (m - 1 - j) * cell, cell - 1, cell - 1);
  }
  const counts = {};
  for (const r of out) counts[r.class] = (counts[r.class] || 0) + 1;
  $("#map-legend").innerHTML = Object.entries(CLASS_COLORS).filter(([k]) => counts[k])
    .map(([k, c]) => `<span><i style="background:${c}"></i>${escapeHtml(k)} (${counts[k]})</span>`).join(" ");
  $("#map-axes").textContent = `x: ${MAP.x} ${fmt(toDisplay(xs[0], rx), 3)} .. ${fmt(toDisplay(xs[n - 1], rx), 3)} ${rx.display_unit}; ` +
    `y: ${MAP.y} ${fmt(toDisplay(ys[0], ry), 3)} .. ${fmt(toDisplay(ys[m - 1], ry), 3)} ${ry.display_unit} (n held). Click a cell to load that case.`;
  S.map = { grid, cell, m };
  card.scrollIntoView({ block: "nearest" });
  cv.onmousemove = (ev) => { const r = cellAt(ev); cv.title = r ? cellText(r, rx, ry) : ""; };
  cv.onclick = (ev) => { const r = cellAt(ev); if (r) loadCase(r); };
}

function cellAt(ev) {
  const { grid, cell, m } = S.map;
  const b = ev.target.getBoundingClientRect();
  const i = Math.floor((ev.clientX - b.left) / cell), j = m - 1 - Math.floor((ev.clientY - b.top) / cell);
  return grid[`${i},${j}`];
}

function cellText(r, rx, ry) {
  const extra = r.class === "settles" ? `, settles in ${fmt(r.settling_time, 3)} s` : r.class === "limit_cycle" ? `, amplitude ${fmt(r.amplitude / DEG, 3)} deg` : r.class === "cannot_hold" ? `: ${r.reason}` : "";
  return `${MAP.x} = ${fmt(toDisplay(r[MAP.x], rx), 4)} ${rx.display_unit}, ${MAP.y} = ${fmt(toDisplay(r[MAP.y], ry), 4)} ${ry.display_unit}: ${r.class}${extra}`;
}

/** Put a map case's parameters (with d2 where n was held) in the panel and run it, closed loop. */
export async function loadCase(r) {
  for (const row of paramRows()) {
    if (!(row.name in r)) continue;
    const el = document.getElementById(`p-${row.name}`);
    if (el) el.value = displayValueOf(row, r[row.name]);
  }
  markChanged();
  $("#sc-kind").value = "angle_step";
  scenarioChanged();
  $("#map-card").dataset.loaded = String(r.case);
  say(`Loaded map case ${r.case}: ${r.class}.`);
  await runNow({ play: true });
}

export function setupTools() {
  $("#tune").addEventListener("click", tuneNow);
  $("#map-run").addEventListener("click", runMap);
}
