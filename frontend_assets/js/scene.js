/* The link to this page's 3D scene: a run's reference and the clock over WS /dashboard/scene. */
import { $, S } from "./state.js";
import { runNow } from "./runs.js";
import { setPlaying, setTime } from "./playback.js";

function newSid() {
  const a = new Uint8Array(12); crypto.getRandomValues(a);
  return Array.from(a, (b) => b.toString(16).padStart(2, "0")).join("");
}

export function wsUrl(path) { return `${location.protocol === "https:" ? "wss:" : "ws:"}//${location.host}${path}`; }

export function connectScene() {
  S.sid = sessionStorage.getItem("apu-scene-session") || newSid();
  sessionStorage.setItem("apu-scene-session", S.sid);
  // The relay reads the id from the viser client's websocket query; the cookie is a fallback.
  // biome-ignore lint/suspicious/noDocumentCookie: the relay's fallback, one cookie scoped to /viser
  document.cookie = `apu_scene=${S.sid}; path=/viser; SameSite=Strict`;
  $("#scene").src = `/viser/?websocket=${encodeURIComponent(wsUrl(`/viser?session=${S.sid}`))}`;
  openSceneChannel();
}

export function openSceneChannel() {
  const ws = new WebSocket(wsUrl(`/dashboard/scene?session=${S.sid}`));
  S.sceneWs = ws;
  ws.onopen = () => { if (S.run) sendRun(); };
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "hello") {
      S.sceneClients = m.clients;
      $("#scene-status").textContent = m.clients > 0 ? "scene: connected" : "scene: waiting for the 3D client";
      if (m.clients > 0 && S.run) sendRun();
    } else if (m.type === "command") {
      if (m.action === "play") setPlaying(true);
      else if (m.action === "pause") setPlaying(false);
      else if (m.action === "restart") { setTime(0); setPlaying(true); }
    } else if (m.type === "error" && m.code === "run_not_cached") {
      // the server no longer keeps this run: run it again (once), which puts it back
      if (S.run && S.run.run === m.run && S.rerunOf !== m.run && !S.live) { S.rerunOf = m.run; runNow({ play: S.playing }); }
    } else if (m.type === "error") {
      $("#scene-status").textContent = `scene: ${m.detail}`;
      if (/not running/.test(m.detail)) ws.gaveUp = true;  // the server has no scene: stop trying
    }
  };
  ws.onclose = () => {
    if (ws.gaveUp) return;
    $("#scene-status").textContent = "scene: reconnecting";
    setTimeout(openSceneChannel, 2000);
  };
}

export function sceneSend(msg) { if (S.sceneWs && S.sceneWs.readyState === 1) S.sceneWs.send(JSON.stringify(msg)); }

/** Tell the scene which run to show: its reference in the server's run cache, and the time. */
export function sendRun() {
  if (!S.run?.run) return;
  sceneSend({ type: "show", run: S.run.run, t: S.t });
}

export function sendTime(force) {
  const now = performance.now();
  if (!force && now - S.lastSent < 33) return;
  S.lastSent = now;
  sceneSend({ type: "time", t: S.t });
}
