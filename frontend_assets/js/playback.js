/* The playback clock the plots' cursor and the 3D scene follow. */
import { $, S, readout } from "./state.js";
import { say } from "./api.js";
import { updateCursor } from "./plots.js";
import { sendTime } from "./scene.js";

export function valueAt(key, t) {
  const s = S.run.series, tt = s.t, a = s[key];
  if (!a) return null;
  let lo = 0, hi = tt.length - 1;
  if (t <= tt[0]) return a[0]; if (t >= tt[hi]) return a[hi];
  while (hi - lo > 1) { const mid = (lo + hi) >> 1; if (tt[mid] <= t) lo = mid; else hi = mid; }
  const f = (t - tt[lo]) / (tt[hi] - tt[lo]);
  return a[lo] + f * (a[hi] - a[lo]);
}

const TEXT_EVERY_MS = 100; // during playback the clock's text and the scrub bar move at 10 Hz

/** Move the clock to ``t``: the plots' cursors at once; the clock's text and the scrub bar too,
 * except on a playback frame (``frame``) that comes within TEXT_EVERY_MS of the last text. Text
 * and a range input changed at every display frame made the browser lay out and repaint the
 * header sixty times a second, most of what a playing page cost (a core, in software rendering). */
export function setTime(t, { send = true, frame = false } = {}) {
  S.t = Math.min(Math.max(t, 0), S.tEnd);
  const now = performance.now();
  if (!frame || !(now - S.textAt < TEXT_EVERY_MS)) {
    S.textAt = now;
    $("#scrub").value = String(Math.round(1000 * S.t / (S.tEnd || 1)));
    let txt = `t = ${S.t.toFixed(3)} s`;
    if (S.run) txt += `   ${readout((k) => valueAt(k, S.t), S.run.params)}`;
    $("#clock").textContent = txt;
  }
  updateCursor();
  if (send) sendTime(true);
}

export function setPlaying(on) {
  if (on && !S.run) { say("Run something first.", "error"); return; }
  if (on && S.t >= S.tEnd - 1e-9) S.t = 0;
  S.playing = on;
  $("#play").textContent = on ? "Pause" : "Play";
  S.lastFrame = performance.now();
  if (on) requestAnimationFrame(tick); else sendTime(true);
}

function tick(now) {
  if (!S.playing) return;
  const dt = Math.min((now - S.lastFrame) / 1000, 0.1);
  S.lastFrame = now;
  let t = S.t + dt * Number($("#speed").value);
  if (t >= S.tEnd) {
    if ($("#loop").checked) t = 0; else { setTime(S.tEnd); setPlaying(false); return; }
  }
  setTime(t, { send: false, frame: true });
  sendTime(false);
  requestAnimationFrame(tick);
}
