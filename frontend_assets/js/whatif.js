/* Instant what-if: a slider beside each numeric parameter redraws the curves while it moves.
 *
 * Each input event asks POST /api/simulate?format=f32 for only the series the page draws (a JSON
 * header and little-endian float32 arrays, about a tenth of the JSON's bytes). One request is in
 * flight at a time and the latest value waits (input events coalesce); a full run (Run, a
 * released slider) aborts a what-if in flight. The time from the input event to the last plot
 * drawn is kept in S.whatif.latencies (ms) for benchmarks/whatif.py. */
import { $, $$, S, fmt, toDisplay } from "./state.js";
import { errorText, markBad, say } from "./api.js";
import { markChanged, overrides, paramRows, presetValues, scenario } from "./panel.js";
import { drawnSeries } from "./plots.js";
import { runNow, showRun } from "./runs.js";

/** Decode the f32 body (server.serialize.f32_body) into the JSON's shape: {series: {t: [...]}, ...}. */
export function decodeF32(buf) {
  const n = new DataView(buf).getUint32(0, true);
  const head = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
  const m = head.n, series = {};
  head.series.forEach((k, i) => {
    const a = new Float32Array(buf, 4 + n + 4 * m * i, m);
    series[k] = Array.from(a, (v) => (Number.isNaN(v) ? null : v));
  });
  return { ...head, series };
}

const SCENE_EVERY_MS = 1000;
const SCENE_DRAG_FRAME_MS = 250;  // the scene's frame interval while a slider moves
const DRAG_END_MS = 400;  // no what-if input for this long: the drag is over

/** While a slider moves, the 3D client draws a frame every SCENE_DRAG_FRAME_MS instead of every
 *  display frame. Its iframe is same-origin, so it shares this page's thread: in a browser that
 *  renders WebGL in software, its continuous frames left the plots' requests waiting hundreds of
 *  milliseconds. The scene stays on screen and catches up when the drag ends. */
function sceneBudget() {
  const w = S.whatif;
  clearTimeout(w.dragEnd);
  w.dragEnd = setTimeout(() => setSceneFrames(false), DRAG_END_MS);
  setSceneFrames(true);
}

function setSceneFrames(slow) {
  let win = null;
  try { win = $("#scene")?.contentWindow; } catch { return; }
  if (!win?.requestAnimationFrame) return;
  try {
    if (slow && !win.__apuRaf) {
      const raf = win.requestAnimationFrame.bind(win);
      win.__apuRaf = raf;
      win.requestAnimationFrame = (cb) => win.setTimeout(() => raf(cb), SCENE_DRAG_FRAME_MS);
    } else if (!slow && win.__apuRaf) {
      win.requestAnimationFrame = win.__apuRaf;
      delete win.__apuRaf;
    }
  } catch { /* the scene is not ours to slow (another origin): leave it */ }
}

function sliderRange(r, value) {
  const [lo, hi] = r.display_range || [value - 1, value + 1];
  if (value > 0) return [Math.max(lo, value / 4), Math.min(hi, value * 4)];
  return [lo, hi];
}

/** A slider under each numeric parameter field (a range around its preset value). */
export function addSliders() {
  const rows = Object.fromEntries(paramRows().map((r) => [r.name, r]));
  for (const row of $$("#params .prow")) {
    const r = rows[row.dataset.name];
    const input = row.querySelector("input[type=text]");
    if (!r || r.choices?.length || !input || row.querySelector(".pslider")) continue;
    const s = document.createElement("input");
    s.type = "range"; s.className = "pslider"; s.dataset.slider = r.name;
    s.title = `Drag: ${r.name} follows, the curves redraw while it moves`;
    row.appendChild(s);
    s.addEventListener("input", (ev) => {
      input.value = fmt(Number(s.value), 4);
      markChanged(); input.classList.remove("bad");
      whatIf(ev.timeStamp);
    });
    // the slider let go: a full run of every series (the table, the exports, the scene)
    s.addEventListener("change", () => { if ($("#autorun").checked) runNow({ play: false }); });
  }
  syncSliders();
}

/** Each slider's range and position from its field (after a preset, a link, a session). */
export function syncSliders() {
  const rows = Object.fromEntries(paramRows().map((r) => [r.name, r]));
  for (const s of $$(".pslider")) {
    const r = rows[s.dataset.slider];
    const input = document.getElementById(`p-${r.name}`);
    const preset = toDisplay(presetValues($("#preset").value)[r.name], r);
    if (!Number.isFinite(preset)) { s.hidden = true; continue; }
    const [lo, hi] = sliderRange(r, preset);
    s.min = String(lo); s.max = String(hi); s.step = "any";
    const v = Number(input.value);
    s.value = String(Number.isFinite(v) ? v : preset);
  }
}

function whatIfBody() {
  return { preset: $("#preset").value, params: overrides(), scenario: scenario(), output: { n_points: 601, series: drawnSeries() } };
}

/** A what-if run of the panel's values; coalesced to one in flight plus the latest pending. */
export function whatIf(t0 = performance.now()) {
  const w = S.whatif;
  sceneBudget();
  if (w.inflight) { w.pending = t0; return; }
  let body;
  try { body = whatIfBody(); } catch (e) { say(e.message, "error"); return; }
  const ctl = new AbortController();
  w.abort = ctl; w.inflight = fetchRun(body, ctl.signal, t0).finally(() => {
    w.inflight = null;
    if (w.abort === ctl) w.abort = null;
    if (w.pending != null) { const t = w.pending; w.pending = null; whatIf(t); }
  });
}

/** The f32 request: {ok, buf} or {ok: false, status, body | error, aborted}. */
function request(body, signal) {
  return fetch("/api/simulate?format=f32", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body), signal })
    .then(async (res) => (res.ok ? { ok: true, buf: await res.arrayBuffer() } : { ok: false, status: res.status, body: await res.json().catch(() => null) }))
    .catch((e) => ({ ok: false, status: 0, aborted: e.name === "AbortError", error: e.message }));
}

async function fetchRun(body, signal, t0) {
  const r = await request(body, signal);
  if (!r.ok) {
    if (r.aborted || signal.aborted) return;
    if (r.status === 0) { say(`The server cannot be reached: ${r.error}`, "error"); return; }
    const err = Object.assign(new Error(`Bad value: ${errorText(r.status, r.body)}`), { status: r.status, body: r.body });
    markBad(err); say(err.message, "error"); return;
  }
  const buf = r.buf;
  const tBody = performance.now();
  const run = decodeF32(buf);
  if (signal.aborted || S.busy || S.live) return;
  markBad(null);
  const tShow = performance.now();
  S.onDrawn = (t1) => {
    const w = S.whatif;
    w.latencies.push(t1 - t0);
    // where the time went: the request (and the wait for the page's thread), decoding, drawing
    w.last = { ms: t1 - t0, request: tBody - t0, decode: tShow - tBody, draw: t1 - tShow, bytes: buf.byteLength };
    w.parts = [...(w.parts || []), w.last].slice(-200);
  };
  // the scene follows at most every SCENE_EVERY_MS while a slider moves (rebuilding its geometry
  // costs the page's thread far more than the plots), and on release with the full run
  const now = performance.now();
  const toScene = now - (S.whatif.sceneAt || 0) > SCENE_EVERY_MS;
  if (toScene) S.whatif.sceneAt = now;
  showRun(run, body, S.runN || S.runCount, { scene: toScene });
}

/** For a parameter typed by hand: move its slider too. */
export function sliderFollows(name) {
  const s = document.querySelector(`.pslider[data-slider="${name}"]`);
  const el = document.getElementById(`p-${name}`);
  if (s && el && Number.isFinite(Number(el.value))) s.value = el.value;
}
