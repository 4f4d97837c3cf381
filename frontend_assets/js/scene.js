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
  loadSceneClient();
  openSceneChannel();
}

/** (Re)load the 3D client in its iframe, linked to this page's session. */
function loadSceneClient() {
  S.sceneLoaded = performance.now();
  $("#scene").src = `/viser/?websocket=${encodeURIComponent(wsUrl(`/viser?session=${S.sid}`))}&r=${Math.round(S.sceneLoaded)}`;
}

// viser's client does not come back by itself after the server went away (it stays "Inactive"):
// when the page's channel reconnects, or the server reports no 3D client for a while, the page
// loads the client again, so the scene recovers without a reload of the page
const NO_CLIENT_GRACE_MS = 8000;
let noClientTimer = null;
let grace = NO_CLIENT_GRACE_MS;  // doubles at each reload that did not help (a slow machine)

function watchClients(clients) {
  clearTimeout(noClientTimer);
  if (clients > 0) { grace = NO_CLIENT_GRACE_MS; return; }
  noClientTimer = setTimeout(() => {
    if (S.sceneClients === 0 && S.sceneWs?.readyState === 1) {
      $("#scene-status").textContent = "scene: reconnecting the 3D client";
      loadSceneClient();
      grace = Math.min(2 * grace, 60000);
      watchClients(0);
    }
  }, Math.max(grace - (performance.now() - S.sceneLoaded), 1000));
}

export function openSceneChannel() {
  const ws = new WebSocket(wsUrl(`/dashboard/scene?session=${S.sid}`));
  S.sceneWs = ws;
  ws.onopen = () => {
    if (S.sceneDropped) { S.sceneDropped = false; loadSceneClient(); }  // the server came back
    if (S.run) sendRun();
  };
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "hello") {
      S.sceneClients = m.clients;
      $("#scene-status").textContent = m.clients > 0 ? "scene: connected" : "scene: waiting for the 3D client";
      watchClients(m.clients);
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
    S.sceneDropped = true;
    clearTimeout(noClientTimer);
    $("#scene-status").textContent = "scene: the server is away; reconnecting";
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
