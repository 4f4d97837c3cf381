/* The Studies tab: static curves and the paper's sweeps (one job each). */
import { $, $$, COLORS, S, fmt, seriesConv, seriesValue, toDisplay } from "./state.js";
import { api, markBad, say } from "./api.js";
import { overrides, paramRows, paramsSI } from "./panel.js";
import { displaySeries, interpOnto, safeRange } from "./plots.js";
import { stopLive } from "./live.js";

export function showStudy(title, xLabel, yLabel, x, ys, labels, caption) {
  $("#study-card").hidden = false;
  $("#study-title").textContent = title;
  $("#study-caption").textContent = caption || "";
  if (S.studyPlot) S.studyPlot.destroy();
  const series = [{ label: xLabel }, ...ys.map((_, i) => ({ label: labels[i], stroke: COLORS[i % COLORS.length], width: 2 }))];
  const w = Math.max(360, $("#study-card").clientWidth - 24);
  $("#study-card").scrollIntoView({ block: "nearest" });
  // a flat curve (one case, a held value) gets a padded range, never one of zero height
  const range = (_u, lo, hi) => safeRange(lo, hi);
  S.studyPlot = new uPlot({ width: w, height: 260, scales: { x: { time: false }, y: { range } }, series,
    axes: [{ label: xLabel }, { label: yLabel, size: 56 }], legend: { show: true } }, [x, ...ys], $("#study-plot"));
}

export async function runStudy(kind) {
  stopLive();
  let base;
  try { base = { preset: $("#preset").value, params: overrides() }; } catch (e) { say(e.message, "error"); return; }
  const prog = $("#study-progress");
  const si = paramsSI(base.params);
  const cv = (key) => { const c = seriesConv(key, si); return (a) => a.map((v) => seriesValue(v, c)); };
  try {
    if (["flapper", "actuator", "n_family"].includes(kind)) {
      prog.textContent = `computing the ${kind} curve ...`;
      const c = await api(`/api/static/${kind}`, base);
      const col = c.columns;
      if (kind === "flapper") {
        showStudy("Flapper valve: static p2 against the nozzle-baffle gap (Q1 = Q2)", "gap (mm)", "p2 (kPa gauge)",
          cv("gap")(col.gap), [cv("p2")(col.p2_of_gap)], ["p2"],
          `n = ${fmt(c.notes.n, 3)}. A smaller gap (more current) throttles the outflow and raises p2.`);
      } else if (kind === "actuator") {
        showStudy("Actuator: the chamber pressure that holds each opening", "theta (deg)", "p2 (kPa gauge)",
          cv("theta")(col.theta), [cv("p2")(col.p2)], ["holding p2"],
          `The holding pressure peaks at ${fmt(cv("p2")([c.notes.peak_p2])[0], 3)} kPa gauge near ${fmt(cv("theta")([c.notes.peak_theta])[0], 3)} deg and falls beyond: past the peak a constant pressure cannot hold the plate (the open loop snaps).`);
      } else {
        const keys = Object.keys(col).filter((k) => k.startsWith("p2_"));
        showStudy("Flapper valve curves for several throttling ratios n (d2 scaled)", "gap (mm)", "p2 (kPa gauge)",
          cv("gap")(col.gap), keys.map((k) => cv("p2")(col[k])), keys.map((k) => `n = ${k.slice(4)}`),
          "A small n spreads p2 between its limits and bends the curve; a large n narrows the range over which the plate can be controlled.");
      }
      prog.textContent = "";
      say(`Study done: ${kind}.`, "ok");
      return;
    }
    // the paper's study (values and what is held: GET /api/params), one job of the server
    const name = kind.slice(6), study = S.meta.paper_studies[name];
    const row = paramRows().find((r) => r.name === name);
    const labels = study.values.map((v) => `${name} = ${fmt(toDisplay(v, row), 4)} ${row.display_unit}`);
    prog.textContent = `${labels.length} cases: ${labels.join(", ")} ...`;
    const rows = await runJob({ kind: "sweep", preset: base.preset, params: base.params, vary: { [name]: study.values },
      hold: study.hold, with_series: true, scenario: { kind: "feedforward_step", target: "80 deg", t_end: 3 } }, prog);
    const results = rows.map((r) => (r.ok ? { series: r.series, params: si, metrics: { p2: { settling_time_2pct: r["p2.settling_time_2pct"] } } } : null));
    const failures = [];
    rows.forEach((r, i) => { if (!r.ok) failures.push(`${labels[i]}: ${String(r.error || "").replace(/^Bad value: /, "")}`); });
    const ok = results.filter((r) => r);
    if (!ok.length) throw new Error(`No case of the study could run: ${failures.join("; ")}`);
    const t = ok[0].series.t;
    const times = results.map((r, i) => `${labels[i]}: ${!r ? "cannot run" : r.metrics.p2.settling_time_2pct == null ? "not settled" : `${r.metrics.p2.settling_time_2pct.toFixed(3)} s`}`);
    showStudy(`The paper's sweep of ${kind.slice(6)}: p2 after a feed-forward step to 80 deg`, "t (s)", "p2 (kPa gauge)", t,
      results.map((r) => (r ? interpOnto(t, r.series.t, displaySeries(r, "p2")) : t.map(() => null))), labels,
      `2 % settling time of p2: ${times.join("; ")}.${failures.length ? ` Not possible: ${failures.join("; ")}.` : ""}`);
    prog.textContent = "";
    say(`Study done: ${kind}.`, "ok");
  } catch (e) { prog.textContent = ""; markBad(e); say(e.message, "error"); }
}

/** Submit a job, follow its progress, return its rows (in case order, with their series). A person
 * waits for it: it runs as an interactive job, ahead of the batch jobs. */
export async function runJob(body, prog) {
  const job = await api("/api/jobs", { priority: "interactive", ...body });
  for (;;) {
    const st = await api(job.links.self, null, { method: "GET" });
    prog.textContent = `case ${st.progress.done} of ${st.progress.total} ...`;
    if (st.state === "done") break;
    if (st.state === "failed" || st.state === "cancelled") throw new Error(`The study's job ${st.state}: ${st.error || ""}`);
    await new Promise((r) => setTimeout(r, 250));
  }
  return (await api(`${job.links.results}?series=true`, null, { method: "GET" })).rows;
}

/** The study buttons name what the server serves: a sweep's range of values and what it holds. */
export function labelStudies() {
  for (const b of $$("[data-study]")) {
    const kind = b.dataset.study;
    if (!kind.startsWith("sweep_")) {
      b.hidden = !S.meta.static_curves.includes(kind);
      continue;
    }
    const name = kind.slice(6);
    const st = S.meta.paper_studies[name];
    const row = paramRows().find((r) => r.name === name);
    if (!st || !row) { b.hidden = true; continue; }
    const v = st.values.map((x) => fmt(toDisplay(x, row), 4));
    const held = st.hold.length ? ` (${st.hold.join(", ")} held)` : "";
    b.textContent = `Sweep ${name} = ${v[0]} .. ${v[v.length - 1]} ${row.display_unit}${held}`;
  }
}
