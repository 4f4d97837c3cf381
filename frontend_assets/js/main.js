/* apu-servo dashboard: parameters, runs, plots, playback, compare, studies, live mode, demo.
 *
 * The entry: wires the modules to the page's controls and starts. Every list, unit and conversion
 * comes from GET /api/params; every curve from the server's answer. The page owns the playback
 * clock: it tells its own 3D scene (the iframe of /viser/, linked by a session id) which run to show
 * (the run's reference in the server's run cache) and the time it is at, over WS /dashboard/scene.
 *
 * Modules: state (S, units), api (REST, messages), panel (parameters, scenario, share link), runs,
 * plots, playback, scene (the scene link), live, studies, demo.
 */
import { $, $$, S } from "./state.js";
import { api, say } from "./api.js";
import { applyQuery, buildController, buildPanel, resetController, scenarioChanged, setPreset, shareQuery, versionNote } from "./panel.js";
import { autoRun, clearCompare, exportCsv, exportJson, keepRun, runNow } from "./runs.js";
import { drawPlots } from "./plots.js";
import { setPlaying, setTime } from "./playback.js";
import { connectScene } from "./scene.js";
import { liveSliderSetup, liveValue, startLive, stopLive } from "./live.js";
import { labelStudies, runStudy } from "./studies.js";
import { demoGo } from "./demo.js";
import { setupLessons } from "./lessons.js";
import { setupPresenter } from "./presenter.js";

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
    const url = `${location.origin + location.pathname}?${shareQuery().toString()}`;
    history.replaceState(null, "", url);
    try { await navigator.clipboard.writeText(url); say(`Link copied: ${url}`, "ok"); } catch { say(`Share this link: ${url}`, "ok"); }
  });
  $("#preset").addEventListener("change", () => setPreset($("#preset").value));
  $("#reset").addEventListener("click", () => { setPreset($("#preset").value); resetController(); say("Parameters and gains reset to the preset's values."); });
  $("#sc-kind").addEventListener("change", () => { scenarioChanged(); autoRun(); });
  for (const id of ["#sc-target", "#sc-current", "#sc-tend", "#sc-start"]) $(id).addEventListener("change", autoRun);
  $("#param-filter").addEventListener("input", () => {
    const q = $("#param-filter").value.toLowerCase();
    $$(".prow").forEach((r) => { r.hidden = q && !(r.dataset.name.toLowerCase().includes(q) || (r.title || "").toLowerCase().includes(q)); });
  });
  for (const b of $$("[data-study]")) b.addEventListener("click", () => runStudy(b.dataset.study));
  $("#live-toggle").addEventListener("click", () => (S.live ? stopLive() : startLive()));
  $("#live-mode").addEventListener("change", () => { liveSliderSetup(); if (S.live) { S.live.send(JSON.stringify({ type: "mode", value: $("#live-mode").value })); S.live.send(JSON.stringify(liveValue())); } });
  $("#live-slider").addEventListener("input", () => { const m = liveValue(); if (S.live && S.live.readyState === 1) S.live.send(JSON.stringify(m)); });
  $("#demo-start").addEventListener("click", () => demoGo(0));
  $("#demo-next").addEventListener("click", () => demoGo(S.demo + 1));
  $("#demo-prev").addEventListener("click", () => demoGo(S.demo - 1));
  $("#demo-exit").addEventListener("click", () => { $("#demo").hidden = true; S.demo = -1; });
  window.addEventListener("resize", () => { if (!S.live) drawPlots(); });

  connectScene();
  drawPlots();
  try {
    S.meta = await api("/api/params", null, { method: "GET" });
  } catch (e) { say(`Cannot load the parameters: ${e.message}`, "error"); return; }
  buildPanel();
  buildController();
  await setupLessons();
  labelStudies();
  scenarioChanged();
  const q = new URLSearchParams(location.search);
  applyQuery(q);
  await setupPresenter();
  document.body.dataset.ready = "1";
  await runNow({ play: true });
  const note = versionNote(q);
  if (note) say(note, "error");
}

// for the browser tests and the console: the page's state and its clock
Object.assign(window, { S, say, setPlaying, setTime });
main();
