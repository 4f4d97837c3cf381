/* The Fit tab: fit parameters to a CSV of test data (a fit job), the Sobol indices of a Monte
 * Carlo (the monte_carlo job's sensitivity option) as a bar chart, and the FMU download link.
 * The base parameters and the scenario are the Parameters tab's. */
import { $, COLORS, S, escapeHtml, fmt } from "./state.js";
import { api, say } from "./api.js";
import { overrides, scenario } from "./panel.js";

const TAB = `
  <fieldset>
    <legend>Fit to test data</legend>
    <p class="hint">A CSV with units in the headers: <code>t [s]</code> and any of p2, y, theta, current
      (a time series under the Parameters tab's scenario), or <code>current</code> and <code>p2</code>,
      or <code>p2</code> and <code>theta</code> (a static curve).</p>
    <label>data <input id="fit-file" type="file" accept=".csv,text/csv"></label>
    <label>free <input id="fit-free" type="text" value="C1,Fc,By" size="14"></label>
    <button id="fit-run" class="primary">Fit</button>
    <div id="fit-progress" class="hint"></div>
    <table id="fit-table" hidden><thead><tr><th>parameter</th><th>value</th><th>95 % interval</th><th>unit</th></tr></thead><tbody></tbody></table>
    <p id="fit-summary" class="hint"></p>
  </fieldset>
  <fieldset>
    <legend>Sensitivity (Sobol indices)</legend>
    <label>tolerances <input id="sens-tol" type="text" value="p1=10 kPa, T2=10 K, Fc=1 N" size="22"></label>
    <label>N <input id="sens-n" type="text" value="16" size="4"></label>
    <button id="sens-run">Run</button>
    <div id="sens-progress" class="hint"></div>
    <div id="sens-chart"></div>
  </fieldset>
  <fieldset>
    <legend>FMU</legend>
    <p class="hint">FMI 2.0 co-simulation of the current preset and parameters (inputs current, p1).</p>
    <a id="fmu-link" href="/api/fmu" download="apu_servo.fmu">Download the FMU</a>
  </fieldset>`;

async function waitJob(job, prog, what) {
  for (;;) {
    const st = await api(job.links.self, null, { method: "GET" });
    prog.textContent = `${what}: ${st.progress.done} of ${st.progress.total} ...`;
    if (st.state === "done") break;
    if (st.state === "failed" || st.state === "cancelled") throw new Error(`The ${what} job ${st.state}: ${st.error || ""}`);
    await new Promise((r) => setTimeout(r, 300));
  }
  return api(job.links.results, null, { method: "GET" });
}

function fitTable(res) {
  const body = $("#fit-table tbody");
  body.innerHTML = Object.entries(res.estimates).map(([name, e]) => {
    const ci = e.ci_low == null ? "none" : `${fmt(e.ci_low)} .. ${fmt(e.ci_high)}`;
    return `<tr><td>${escapeHtml(name)}</td><td class="mono">${fmt(e.value)}</td><td class="mono">${ci}</td><td>${escapeHtml(e.unit ?? "")}</td></tr>`;
  }).join("");
  $("#fit-table").hidden = false;
  const verdict = res.identifiable ? "identifiable" : "NOT identifiable";
  $("#fit-summary").textContent = `residual RMS ${fmt(res.rms_pct, 3)} % of the range (initial ${fmt(res.rms_pct_initial, 3)} %); ${verdict}. ${res.warnings.join(" ")}`;
}

function fitPlot(res) {
  const pl = res.plot, sig = Object.keys(pl.data)[0];
  $("#tool-card").hidden = false;
  $("#tool-title").textContent = `Fit: ${sig} against ${pl.x_name} (SI): data, initial and fitted model`;
  if (S.toolPlot) S.toolPlot.destroy();
  const series = [{ label: pl.x_name }, { label: "data", stroke: COLORS[5], width: 0, points: { show: true, size: 3 } },
    { label: "initial", stroke: COLORS[1], width: 1.5, dash: [6, 4] }, { label: "fitted", stroke: COLORS[0], width: 2 }];
  const w = Math.max(360, $("#tool-card").clientWidth - 24);
  S.toolPlot = new uPlot({ width: w, height: 240, scales: { x: { time: false } }, series,
    axes: [{ label: `${pl.x_name} [${pl.units[pl.x_name]}]` }, { label: `${sig} [${pl.units[sig]}]`, size: 64 }] },
  [pl.x, pl.data[sig], pl.initial[sig] || [], pl.fitted[sig] || []], $("#tool-plot"));
}

async function runFit() {
  const file = $("#fit-file").files[0];
  if (!file) { say("Choose a CSV file of test data first.", "error"); return; }
  const prog = $("#fit-progress");
  try {
    const body = { kind: "fit", priority: "interactive", data: await file.text(), free: $("#fit-free").value.split(",").map((s) => s.trim()).filter(Boolean),
      preset: $("#preset").value, params: overrides(), scenario: scenario() };
    const out = await waitJob(await api("/api/jobs", body), prog, "fit");
    prog.textContent = "";
    fitTable(out.result);
    fitPlot(out.result);
    say(`Fit done: ${Object.keys(out.result.estimates).join(", ")}.`, "ok");
  } catch (e) { prog.textContent = ""; say(e.message, "error"); }
}

function tolerances() {
  const out = {};
  for (const part of $("#sens-tol").value.split(",").map((s) => s.trim()).filter(Boolean)) {
    const [name, value] = part.split("=").map((s) => s.trim());
    if (!value) throw new Error(`Bad value: tolerance "${part}": expected NAME=half width, e.g. p1=10 kPa`);
    out[name] = { dist: "uniform", half_width: value };
  }
  return out;
}

function bars(sens) {
  const blocks = [];
  for (const [name, r] of Object.entries(sens)) {
    if (!r || typeof r !== "object" || Array.isArray(r)) continue;
    if (r.ST == null) { blocks.push(`<h4>${escapeHtml(name)}</h4><p class="hint">no indices: ${escapeHtml(r.reason)}</p>`); continue; }
    const rows = r.ranking.map((p) => {
      const st = Math.max(0, Math.min(1, r.ST[p])), s1 = Math.max(0, Math.min(1, r.S1[p]));
      return `<div class="sens-row" data-param="${escapeHtml(p)}"><span class="mono">${escapeHtml(p)}</span>` +
        `<span class="sens-bar"><span class="st" style="width:${(st * 100).toFixed(1)}%"></span>` +
        `<span class="s1" style="width:${(s1 * 100).toFixed(1)}%"></span></span><span class="mono">ST ${fmt(r.ST[p], 2)}</span></div>`;
    }).join("");
    const note = r.note ? `<p class="hint">${escapeHtml(r.note)}</p>` : "";
    blocks.push(`<h4>${escapeHtml(name)}</h4>${rows}${note}`);
  }
  $("#sens-chart").innerHTML = `<p class="hint">Total index ST (light) and first-order S1 (dark), most important first.</p>${blocks.join("")}`;
}

async function runSensitivity() {
  const prog = $("#sens-progress");
  try {
    const body = { kind: "monte_carlo", priority: "interactive", samples: Number($("#sens-n").value), tolerances: tolerances(),
      sensitivity: ["response_time", "final_angle", "overshoot"], preset: $("#preset").value, params: overrides(), scenario: scenario() };
    const job = await api("/api/jobs", body);
    prog.textContent = `${job.runs} runs (N(2D+2)) ...`;
    const out = await waitJob(job, prog, "sensitivity");
    prog.textContent = `${out.sensitivity.runs} runs, ${out.sensitivity.base_samples} base samples`;
    bars(out.sensitivity);
    say("Sensitivity done.", "ok");
  } catch (e) { prog.textContent = ""; say(e.message, "error"); }
}

function fmuHref() {
  const q = new URLSearchParams({ preset: $("#preset").value });
  try { for (const [k, v] of Object.entries(overrides())) q.append("set", `${k}=${v}`); } catch { /* bad values: the preset alone */ }
  $("#fmu-link").href = `/api/fmu?${q.toString()}`;
}

const STYLE = `.sens-row { display: grid; grid-template-columns: 4em 1fr 5em; gap: 6px; align-items: center; margin: 2px 0; }
  .sens-bar { position: relative; height: 12px; background: #eef1f4; border-radius: 2px; }
  .sens-bar span { position: absolute; left: 0; top: 0; bottom: 0; border-radius: 2px; }
  .sens-bar .st { background: #9ec5fe; } .sens-bar .s1 { background: #1f6feb; }`;

export function setupTools() {
  const style = document.createElement("style");
  style.textContent = STYLE;
  document.head.append(style);
  $("#tab-fit").innerHTML = TAB;
  $("#fit-run").addEventListener("click", runFit);
  $("#sens-run").addEventListener("click", runSensitivity);
  $("#fmu-link").addEventListener("mousedown", fmuHref);
  $("#fmu-link").addEventListener("focus", fmuHref);
  fmuHref();
}
