/* Live mode: WS /api/live, which also feeds this page's 3D scene itself. */
import { $, S, readout, seriesConv, seriesValue } from "./state.js";
import { errorText, say } from "./api.js";
import { overrides, paramsSI } from "./panel.js";
import { drawPlots } from "./plots.js";
import { setPlaying, setTime } from "./playback.js";
import { sendRun, wsUrl } from "./scene.js";

export function liveSliderSetup() {
  const open = $("#live-mode").value === "open_loop";
  const sl = $("#live-slider");
  if (open) { sl.min = "0"; sl.max = "100"; sl.step = "0.25"; sl.value = "18"; } else { sl.min = "0"; sl.max = "90"; sl.step = "0.5"; sl.value = "45"; }
  $("#live-slider-label").firstChild.textContent = open ? "current " : "setpoint ";
  liveValue();
}

export function liveValue() {
  const open = $("#live-mode").value === "open_loop";
  const v = $("#live-slider").value;
  $("#live-value").textContent = open ? `${v} mA` : `${v} deg`;
  return open ? { type: "current", value: `${v} mA` } : { type: "setpoint", value: `${v} deg` };
}

export function startLive() {
  if (S.live) return;
  setPlaying(false);
  let params;
  try { params = overrides(); } catch (e) { say(e.message, "error"); return; }
  // the live session feeds this page's scene itself (?scene=): no state goes back through the page
  const ws = new WebSocket(wsUrl(`/api/live?preset=${encodeURIComponent($("#preset").value)}&speed=1&scene=${S.sid}`));
  S.live = ws;
  S.liveBuf = { t: [], p2: [], y: [], v: [], theta: [], current: [], setpoint: [] };
  let lastPlot = 0;
  const liveParams = paramsSI(params);
  const conv = Object.fromEntries(["p2", "y", "v", "theta", "current", "setpoint"].map((k) => [k, seriesConv(k, liveParams)]));
  $("#live-toggle").textContent = "Stop live";
  ws.onopen = () => {
    if (Object.keys(params).length) ws.send(JSON.stringify({ type: "params", values: params }));
    ws.send(JSON.stringify({ type: "mode", value: $("#live-mode").value }));
    ws.send(JSON.stringify(liveValue()));
    say("Live: move the slider; the plate follows.", "ok");
    drawPlots(S.liveBuf);
  };
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "error") { say(`Live: ${errorText(0, m)}`, "error"); return; }
    if (m.type !== "state") return;
    const b = S.liveBuf;
    b.t.push(m.t);
    for (const k of ["p2", "y", "v", "theta", "current", "setpoint"]) b[k].push(seriesValue(m[k], conv[k]));
    while (b.t.length && b.t[0] < m.t - 10) for (const k in b) b[k].shift();
    const now = performance.now();
    if (now - lastPlot > 150) {
      lastPlot = now;
      for (const p of S.plots) {
        const d = [b.t, b[p.key]]; if (p.key === "theta") d.push(b.setpoint);
        p.u.setData(d);
      }
      $("#live-readout").textContent = `t ${m.t.toFixed(2)} s   ${readout((k) => m[k], liveParams, ["theta", "p2", "current"])}`;
      $("#clock").textContent = `live t = ${m.t.toFixed(2)} s   ${readout((k) => m[k], liveParams)}`;
    }
  };
  ws.onclose = (ev) => {
    if (S.live === ws) { S.live = null; $("#live-toggle").textContent = "Start live"; if (ev.code !== 1000 && ev.code !== 1005) say(`Live session closed (${ev.code}${ev.reason ? `: ${ev.reason}` : ""}).`, "error"); }
  };
}

export function stopLive() {
  if (!S.live) return;
  const ws = S.live; S.live = null; ws.close(1000);
  $("#live-toggle").textContent = "Start live";
  drawPlots(); if (S.run) { sendRun(); setTime(S.t); }
}
