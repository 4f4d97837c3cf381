/* The plots of a run (uPlot), the kept runs overlaid, the time cursor. */
import { $, COLORS, S, escapeHtml, seriesConv, seriesUnit, seriesValue } from "./state.js";
import { setTime } from "./playback.js";

// the plotted series and their titles; the units come from GET /api/params
export const PLOTS = [
  { key: "p2", title: "p2, control-chamber pressure" },
  { key: "y", title: "y, piston stroke" },
  { key: "v", title: "v, piston speed" },
  { key: "theta", title: "theta, plate opening" },
  { key: "current", title: "current, torque motor" },
];

export function displaySeries(res, key) {
  const conv = seriesConv(key, res.params);
  return (res.series[key] || []).map((v) => seriesValue(v, conv));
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

function plotWidth() { return Math.max(320, $("#plots-col").clientWidth - 14); }

export function drawPlots(liveData) {
  for (const p of S.plots) p.u.destroy();
  S.plots = [];
  const box = $("#plots"); box.innerHTML = "";
  const runs = liveData ? [] : [...S.kept.map((k) => ({ res: k.res, label: k.label, color: k.color })),
    ...(S.run ? [{ res: S.run, label: S.runLabel, color: S.runColor }] : [])];
  const t = liveData ? liveData.t : (S.run ? S.run.series.t : [0]);
  const legend = $("#legend");
  legend.innerHTML = liveData ? `<span><span class="swatch" style="background:${COLORS[0]}"></span> live</span>` :
    runs.map((r) => `<span><span class="swatch" style="background:${r.color}"></span> ${escapeHtml(r.label)}</span>`).join("");
  const h = Math.max(110, Math.floor((window.innerHeight - 190) / PLOTS.length) - 26);
  for (const spec of PLOTS) {
    const div = document.createElement("div"); div.className = "plot"; div.dataset.key = spec.key; box.appendChild(div);
    const data = [t];
    const series = [{ label: "t (s)" }];
    if (liveData) {
      data.push(liveData[spec.key]); series.push({ label: "live", stroke: COLORS[0], width: 2 });
      if (spec.key === "theta") { data.push(liveData.setpoint); series.push({ label: "setpoint", stroke: "#888", dash: [6, 4], width: 1 }); }
    } else {
      for (const r of runs) {
        const ys = displaySeries(r.res, spec.key);
        data.push(r.res === S.run ? ys : interpOnto(t, r.res.series.t, ys));
        series.push({ label: r.label.slice(0, 24), stroke: r.color, width: r.res === S.run ? 2 : 1.5 });
      }
      if (spec.key === "theta" && S.run && S.run.series.setpoint) {
        data.push(displaySeries(S.run, "setpoint")); series.push({ label: "setpoint", stroke: "#999", dash: [6, 4], width: 1 });
      }
    }
    const u = new uPlot({
      title: `${spec.title} (${seriesUnit(spec.key)})`, width: plotWidth(), height: h,
      legend: { show: false }, cursor: { drag: { x: false, y: false }, sync: { key: "apu" } },
      scales: { x: { time: false } },
      axes: [{ label: "", size: 28 }, { space: 16, size: (_u, vals) => 18 + 7 * Math.max(4, ...(vals || []).map((v) => String(v).length)) }],
      series,
    }, data, div);
    const cur = document.createElement("div"); cur.className = "cursor"; u.over.appendChild(cur);
    u.over.addEventListener("click", (ev) => {
      if (liveData || !S.run) return;
      setTime(u.posToVal(ev.offsetX, "x"));
    });
    S.plots.push({ u, cur, key: spec.key, div });
  }
  updateCursor();
}

export function updateCursor() {
  for (const p of S.plots) {
    const x = p.u.valToPos(S.t, "x");
    p.cur.style.left = `${x}px`; p.cur.style.height = `${p.u.over.clientHeight}px`;
    p.cur.style.display = S.run && !S.live ? "block" : "none";
  }
}
