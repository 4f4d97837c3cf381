/* Live mode: WS /api/live, which also feeds this page's 3D scene itself. */
import { $, S, fmt, readout, seriesConv, seriesValue } from "./state.js";
import { api, errorText, say } from "./api.js";
import { overrides, paramsSI } from "./panel.js";
import { drawPlots } from "./plots.js";
import { setPlaying, setTime } from "./playback.js";
import { sendRun, wsUrl } from "./scene.js";

const LIVE_KEYS = ["p2", "y", "v", "theta", "current", "setpoint"];

/** The slider's reachable range: the static chain of these parameters (POST /api/static/chain),
 *  theta over 0 .. i_max for the setpoint, 0 .. i_max for the current; null until it is known. */
S.reach = null;

export async function loadReach() {
  let params;
  try { params = overrides(); } catch { return; }
  try {
    const c = await api("/api/static/chain", { preset: $("#preset").value, params, n_points: 401 });
    const th = seriesConv("theta"), cur = seriesConv("current");
    const thetas = c.columns.theta.filter((v) => v != null).map((v) => seriesValue(v, th));
    const currents = c.columns.current.map((v) => seriesValue(v, cur));
    S.reach = { theta: [Math.min(...thetas), Math.max(...thetas)], current: [0, Math.max(...currents)] };
  } catch { S.reach = null; }
  liveSliderSetup({ keep: true });
}

export function liveSliderSetup({ keep = false } = {}) {
  const open = $("#live-mode").value === "open_loop";
  const sl = $("#live-slider");
  const old = Number(sl.value);
  // a setpoint below the chain's opening at 0 mA (or past its top) cannot be held: the slider
  // offers only what the static chain reaches, rounded inwards to its step
  const step = open ? 0.25 : 0.5;
  const [lo, hi] = S.reach ? S.reach[open ? "current" : "theta"] : open ? [0, 100] : [0, 90];
  const min = Math.ceil(lo / step + 1e-9) * step + (open ? 0 : step);
  const max = Math.floor(hi / step - 1e-9) * step;
  sl.min = String(min); sl.max = String(max); sl.step = String(step);
  const want = keep && Number.isFinite(old) && S.liveMode === $("#live-mode").value ? old : open ? 18 : 60;
  sl.value = String(Math.min(Math.max(want, min), max));
  S.liveMode = $("#live-mode").value;
  $("#live-slider-label").firstChild.textContent = open ? "current " : "setpoint ";
  $("#live-range").textContent = S.reach
    ? `reachable ${fmt(min, 4)} .. ${fmt(max, 4)} ${open ? "mA" : "deg"} (the static chain of these parameters)`
    : "";
  liveValue();
}

export function liveValue() {
  const open = $("#live-mode").value === "open_loop";
  const v = $("#live-slider").value;
  $("#live-value").textContent = open ? `${v} mA` : `${v} deg`;
  return open ? { type: "current", value: `${v} mA` } : { type: "setpoint", value: `${v} deg` };
}

/** Send a message to the live session (when it is open). */
export function liveSend(msg) {
  if (S.live && S.live.readyState === 1) { S.live.send(JSON.stringify(msg)); return true; }
  return false;
}

/** Clear a message the live session put up (a refused value, "Live: ..."), leaving others. */
function clearLiveMessage() {
  const m = $("#message");
  if (m.dataset.source === "live") { say(""); delete m.dataset.source; }
}

function sayLive(text, kind) { say(text, kind); $("#message").dataset.source = "live"; }

export function liveModeChanged() {
  clearLiveMessage();
  liveSliderSetup();
  if (liveSend({ type: "mode", value: $("#live-mode").value })) liveSend(liveValue());
}

export function liveSliderMoved() {
  clearLiveMessage();
  liveSend(liveValue());
}

/** A parameter changed during a live session: apply it live (the session keeps its state). */
export function liveParam(name, value) {
  clearLiveMessage();
  liveSend({ type: "params", values: { [name]: value } });
  loadReach();
}

function onLiveError(m) {
  sayLive(`Live: ${errorText(0, m)}`, "error");
  const loc = (Array.isArray(m.detail) && m.detail[0]?.loc) || [];
  // a refused setpoint or current: the slider goes back to the value the session holds
  if (loc.includes("value") && S.liveLast) {
    const open = $("#live-mode").value === "open_loop";
    const held = open ? S.liveLast.current : S.liveLast.setpoint;
    if (held != null) {
      $("#live-slider").value = String(seriesValue(held, seriesConv(open ? "current" : "theta")));
      liveValue();
    }
  }
  const name = loc[loc.length - 1];
  const el = typeof name === "string" && document.querySelector(`[data-param="${name}"]`);
  if (el) { el.classList.add("bad"); el.title = errorText(0, m); }
}

export function startLive() {
  if (S.live) return;
  setPlaying(false);
  let params;
  try { params = overrides(); } catch (e) { say(e.message, "error"); return; }
  // the live session feeds this page's scene itself (?scene=): no state goes back through the page
  const ws = new WebSocket(wsUrl(`/api/live?preset=${encodeURIComponent($("#preset").value)}&speed=1&scene=${S.sid}`));
  S.live = ws;
  S.liveLast = null;
  S.liveBuf = { t: [], p2: [], y: [], v: [], theta: [], current: [], setpoint: [] };
  let lastPlot = 0;
  const liveParams = paramsSI(params);
  const conv = Object.fromEntries(LIVE_KEYS.map((k) => [k, seriesConv(k, liveParams)]));
  $("#live-toggle").textContent = "Stop live";
  drawPlots(S.liveBuf);
  ws.onopen = () => {
    if (Object.keys(params).length) ws.send(JSON.stringify({ type: "params", values: params }));
    ws.send(JSON.stringify({ type: "mode", value: $("#live-mode").value }));
    ws.send(JSON.stringify(liveValue()));
    sayLive("Live: move the slider; the plate follows.", "ok");
  };
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "error") { onLiveError(m); return; }
    if (m.type !== "state") return;
    S.liveLast = m;
    const b = S.liveBuf;
    b.t.push(m.t);
    for (const k of LIVE_KEYS) b[k].push(seriesValue(m[k], conv[k]));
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
    if (S.live === ws) {
      S.live = null; $("#live-toggle").textContent = "Start live";
      if (ev.code !== 1000 && ev.code !== 1005) sayLive(`Live session closed (${ev.code}${ev.reason ? `: ${ev.reason}` : ""}).`, "error");
    }
  };
  loadReach();
}

export function stopLive() {
  if (!S.live) return;
  const ws = S.live; S.live = null; ws.close(1000);
  $("#live-toggle").textContent = "Start live";
  clearLiveMessage();
  drawPlots(); if (S.run) { sendRun(); setTime(S.t); }
}
