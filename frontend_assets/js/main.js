/* apu-servo dashboard: parameters, runs, plots, playback, compare, studies, live mode, demo.
 *
 * The entry: wires the modules to the page's controls and starts. Every list, unit and conversion
 * comes from GET /api/params; every curve from the server's answer. The page owns the playback
 * clock: it tells its own 3D scene (the iframe of /viser/, linked by a session id) which run to show
 * (the run's reference in the server's run cache) and the time it is at, over WS /dashboard/scene.
 *
 * Modules: state (S, units), api (REST, messages), panel (parameters, scenario, share link), runs,
 * plots, playback, scene (the scene link), live, studies, demo, login (the form a 401 shows),
 * fit (the Fit tab: fit, sensitivity, FMU), tools (Tune, the stability map); whatif (the
 * sliders' instant runs), analysis (signals, XY, difference, linearisation, batches), pagestate
 * (the share link and the session file).
 */
import { $, $$, S } from "./state.js";
import { api, say } from "./api.js";
import { applyQuery, buildController, buildPanel, filterParams, resetController, scenarioChanged, setPreset, versionNote } from "./panel.js";
import { autoRun, clearCompare, deleteKept, exportCsv, exportJson, exportPng, hideKept, keepRun, renameKept, runNow } from "./runs.js";
import { drawPlots } from "./plots.js";
import { setPlaying, setTime } from "./playback.js";
import { connectScene } from "./scene.js";
import { liveModeChanged, liveSliderMoved, loadReach, startLive, stopLive } from "./live.js";
import { labelStudies, runStudy } from "./studies.js";
import { demoGo } from "./demo.js";
import { setupTools as setupFit } from "./fit.js";
import { setupTools } from "./tools.js";
import { addSliders, sliderFollows, syncSliders, whatIf } from "./whatif.js";
import { buildBatchForm, buildSignalChooser, fillDiffRuns, wireSignalTools } from "./analysis.js";
import { applyPageState, capturePageState, linkState, loadSession, saveSession, shareUrl } from "./pagestate.js";
import { setupLessons } from "./lessons.js";
import { admit, joinCode, setupPresenter } from "./presenter.js";

async function main() {
  for (const b of $$(".tabs button")) {
    b.addEventListener("click", () => {
      for (const x of $$(".tabs button")) x.classList.toggle("active", x === b);
      for (const t of $$(".tab")) t.classList.toggle("active", t.id === b.dataset.tab);
    });
  }
  $("#run").addEventListener("click", () => runNow());
  $("#play").addEventListener("click", () => setPlaying(!S.playing));
  $("#scrub").addEventListener("input", () => { setPlaying(false); setTime(Number($("#scrub").value) / 1000 * S.tEnd); });
  $("#keep").addEventListener("click", keepRun);
  $("#clear-compare").addEventListener("click", clearCompare);
  $("#export-csv").addEventListener("click", exportCsv);
  $("#export-json").addEventListener("click", exportJson);
  $("#share").addEventListener("click", async () => {
    // the run on screen and the kept runs (their requests, re-run on open), not the panel's unrun values
    const url = shareUrl();
    if (!url) { say("Run something first.", "error"); return; }
    history.replaceState(null, "", url);
    try { await navigator.clipboard.writeText(url); say(`Link copied: ${url}`, "ok"); } catch { say(`Share this link: ${url}`, "ok"); }
  });
  // a preset change and a reset are changes like any other: they re-run (auto-run), and the
  // message they replace (a stale error) goes
  $("#preset").addEventListener("change", () => { setPreset($("#preset").value); syncSliders(); say(`Preset ${$("#preset").value}.`); autoRun(); });
  $("#reset").addEventListener("click", () => { setPreset($("#preset").value); syncSliders(); resetController(); say("Parameters and gains reset to the preset's values."); autoRun(); });
  $("#params").addEventListener("change", (ev) => { if (ev.target.dataset.param) sliderFollows(ev.target.dataset.param); });
  $("#export-png").addEventListener("click", exportPng);
  $("#session-save").addEventListener("click", saveSession);
  $("#session-load").addEventListener("change", async (ev) => { const f = ev.target.files[0]; if (f) await loadSession(f); syncSliders(); buildSignalChooser(); ev.target.value = ""; });
  $("#metrics").addEventListener("click", (ev) => {
    const b = ev.target.closest("button"); if (!b) return;
    if (b.dataset.runHide) hideKept(Number(b.dataset.runHide));
    else if (b.dataset.runDelete) deleteKept(Number(b.dataset.runDelete));
    else if (b.dataset.runRename) { const k = S.kept[Number(b.dataset.runRename)]; const name = prompt("Name this run", k?.name || k?.label || ""); if (name !== null) renameKept(Number(b.dataset.runRename), name); }
    fillDiffRuns();
  });
  $("#sc-kind").addEventListener("change", () => { scenarioChanged(); autoRun(); });
  for (const id of ["#sc-target", "#sc-current", "#sc-tend", "#sc-start"]) $(id).addEventListener("change", autoRun);
  $("#param-filter").addEventListener("input", () => filterParams($("#param-filter").value));
  for (const b of $$("[data-study]")) b.addEventListener("click", () => runStudy(b.dataset.study));
  $("#live-toggle").addEventListener("click", () => (S.live ? stopLive() : startLive()));
  $("#live-mode").addEventListener("change", liveModeChanged);
  $("#live-slider").addEventListener("input", liveSliderMoved);
  $("#demo-start").addEventListener("click", () => demoGo(0));
  $("#demo-next").addEventListener("click", () => demoGo(S.demo + 1));
  $("#demo-prev").addEventListener("click", () => demoGo(S.demo - 1));
  $("#demo-exit").addEventListener("click", () => { $("#demo").hidden = true; S.demo = -1; });
  window.addEventListener("resize", () => { if (!S.live) drawPlots(); });

  drawPlots();
  // a trainee's join link: join first (the follower cookie, with a server token set), and wait
  // for the presenter's state instead of a first run of the page's own
  const joining = joinCode();
  const admitted = joining ? await admit(joining) : null;
  try {
    S.meta = await api("/api/params", null, { method: "GET" });
  } catch (e) { say(`Cannot load the parameters: ${e.message}`, "error"); return; }
  connectScene();  // after the first answer: without the login cookie its websockets are refused
  watchSolverPath();
  buildPanel();
  buildController();
  await setupLessons();
  labelStudies();
  setupFit();  // after the panel: the FMU link carries the preset and the parameters
  setupTools();
  scenarioChanged();
  // the live slider's reachable range, from the static chain (which a join code does not run)
  if (admitted?.rights !== "view") loadReach();
  addSliders();
  buildSignalChooser();
  wireSignalTools();
  buildBatchForm();
  const q = new URLSearchParams(location.search);
  const state = linkState(q);
  applyQuery(q);
  syncSliders();
  await setupPresenter();
  document.body.dataset.ready = "1";
  if (joining) { /* the presenter's state runs what the page shows (presenter.js) */ }
  else if (state) { await applyPageState(state); syncSliders(); buildSignalChooser(); fillDiffRuns(); } else await runNow({ play: true });
  const note = versionNote(q);
  if (note) say(note, "error");
}

/** Show which path the server's runs take: "scipy" on a first start while the compiled path
 *  compiles (GET /api/health says when it is ready), then "compiled". */
async function watchSolverPath() {
  let path = null;
  try { path = (await api("/api/health", null, { method: "GET" })).solver_path; } catch { /* the server is away: try again */ }
  const el = $("#solver-path");
  if (path) {
    el.hidden = false;
    el.textContent = path === "compiled" ? "solver: compiled" : "solver: scipy (compiling the fast path)";
    el.classList.toggle("scipy", path !== "compiled");
    document.body.dataset.solverPath = path;
  }
  if (path !== "compiled") setTimeout(watchSolverPath, 3000);
}

// for the browser tests and the console: the page's state and its clock
Object.assign(window, { S, say, setPlaying, setTime, whatIf, capturePageState, applyPageState });
main();
