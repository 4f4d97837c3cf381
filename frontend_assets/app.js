/* apu-servo dashboard: parameters, runs, plots, playback, compare, studies, live mode, demo.
 *
 * One source of truth: every curve and every scene frame comes from the server's answer. The page
 * owns the playback clock; it sends the run it shows and the time it is at to its own 3D scene over
 * WS /dashboard/scene (the scene is the iframe of /viser/, linked to this page by a session id).
 */
"use strict";

const $ = (sel) => document.querySelector(sel);
const $$ = (sel) => Array.from(document.querySelectorAll(sel));
const COLORS = ["#1f6feb", "#d9822b", "#2e7d32", "#8e24aa", "#c62828", "#00838f", "#6d4c41", "#5d6d7e"];
// the plotted series and their titles; the units come from GET /api/params
const PLOTS = [
  { key: "p2", title: "p2, control-chamber pressure" },
  { key: "y", title: "y, piston stroke" },
  { key: "v", title: "v, piston speed" },
  { key: "theta", title: "theta, plate opening" },
  { key: "current", title: "current, torque motor" },
];
const SERIES_WANTED = ["p2", "y", "v", "theta", "current", "setpoint", "F", "gap"];

const S = {
  meta: null, sid: null, sceneWs: null, sceneClients: 0,
  run: null, runLabel: "", runColor: COLORS[0], runCount: 0, kept: [],
  t: 0, tEnd: 1, playing: false, lastFrame: 0, lastSent: 0,
  plots: [], busy: false, live: null, liveBuf: null, demo: -1,
};

// --- units: every conversion is the server's (display = si * display_scale + display_offset) -----
function toDisplay(v, row) {
  if (v === null || v === undefined) return null;
  return v * (row.display_scale ?? 1) + (row.display_offset ?? 0);
}
function fromDisplay(v, row) { return (v - (row.display_offset ?? 0)) / (row.display_scale ?? 1); }
/** The conversion of a series in a run: a gauge unit is relative to the run's own ambient (p0). */
function seriesConv(key, params) {
  const row = (S.meta && S.meta.series[key]) || {};
  const scale = row.display_scale ?? 1;
  const ref = row.gauge_reference && params ? params[row.gauge_reference] : undefined;
  return { scale, offset: ref !== undefined ? -ref * scale : (row.display_offset ?? 0) };
}
function seriesUnit(key) { return (S.meta && S.meta.series[key] && S.meta.series[key].display_unit) || ""; }
function seriesValue(v, conv) { return v == null ? null : v * conv.scale + conv.offset; }
function fmt(v, digits = 4) {
  if (v === null || v === undefined || !Number.isFinite(v)) return "";
  const r = Number(v.toPrecision(digits));
  return String(r);
}
function withUnit(value, disp, unit) {
  const v = String(value).trim();
  if (!disp || disp === "1" || disp === unit) return Number(v);
  return `${v} ${disp}`;
}

// --- messages -------------------------------------------------------------------------------------
function say(text, kind = "info") {
  const m = $("#message");
  m.hidden = !text;
  m.textContent = text || "";
  m.className = "message " + kind;
}
function errorText(status, body) {
  if (body && Array.isArray(body.detail)) {
    return body.detail.map((d) => d.msg || JSON.stringify(d)).join("; ");
  }
  if (body && typeof body.detail === "string") return body.detail;
  return `the server answered ${status}`;
}
async function api(path, body, { method = "POST" } = {}) {
  let res;
  try {
    res = await fetch(path, {
      method, headers: body ? { "Content-Type": "application/json" } : {},
      body: body ? JSON.stringify(body) : undefined,
    });
  } catch (e) {
    throw Object.assign(new Error("The server cannot be reached: is it running? (" + e.message + ")"), { status: 0 });
  }
  let data = null;
  const text = await res.text();
  try { data = text ? JSON.parse(text) : null; } catch { data = null; }
  if (!res.ok) {
    const prefix = res.status === 422 ? "Bad value: " : res.status >= 500 ? `Server error (${res.status}): ` : `Error ${res.status}: `;
    const err = new Error(prefix + errorText(res.status, data ?? text.slice(0, 200)));
    err.status = res.status; err.body = data;
    throw err;
  }
  return data;
}
function markBad(err) {
  $$(".prow input.bad, fieldset input.bad").forEach((el) => el.classList.remove("bad"));
  const items = (err && err.body && Array.isArray(err.body.detail)) ? err.body.detail : [];
  for (const d of items) {
    const loc = d.loc || [];
    const name = loc[loc.length - 1];
    const el = document.querySelector(`[data-param="${name}"]`) || document.querySelector(`[data-scenario="${name}"]`);
    if (el) el.classList.add("bad");
  }
}

// --- the parameter panel --------------------------------------------------------------------------
function paramRows() { return S.meta ? S.meta.parameters : []; }
function presetValues(name) { return (S.meta.presets[name] || S.meta.presets.paper).values; }

function buildPanel() {
  const sel = $("#preset");
  sel.innerHTML = "";
  for (const name of Object.keys(S.meta.presets)) {
    const o = document.createElement("option"); o.value = name; o.textContent = name; sel.appendChild(o);
  }
  const box = $("#params");
  box.innerHTML = "";
  const byName = Object.fromEntries(paramRows().map((r) => [r.name, r]));
  const placed = new Set();
  const groups = S.meta.groups.map((title) => [title, paramRows().filter((r) => r.group === title).map((r) => r.name)]);
  const rest = paramRows().filter((r) => !S.meta.groups.includes(r.group)).map((r) => r.name);
  if (rest.length) groups.push(["Other", rest]);
  for (const [title, names] of groups) {
    const g = document.createElement("div"); g.className = "group";
    g.innerHTML = `<h4>${title}</h4>`;
    for (const n of names) {
      const r = byName[n]; placed.add(n);
      const row = document.createElement("div"); row.className = "prow"; row.dataset.name = n;
      const range = r.display_range ? `allowed ${r.display_range[0]} .. ${r.display_range[1]} ${r.display_unit}` : "";
      row.title = `${r.description || ""} ${range}`.trim();
      let input;
      if (r.choices && r.choices.length) {
        input = document.createElement("select");
        for (const c of r.choices) { const o = document.createElement("option"); o.value = c; o.textContent = c; input.appendChild(o); }
      } else {
        input = document.createElement("input"); input.type = "text"; input.inputMode = "decimal";
        if (r.nullable) input.placeholder = "auto";
      }
      input.dataset.param = n; input.id = "p-" + n;
      input.addEventListener("change", () => { markChanged(); input.classList.remove("bad"); autoRun(); });
      const unit = r.display_unit && r.display_unit !== "1" ? r.display_unit : "";
      row.innerHTML = `<label class="pname" for="p-${n}">${n}</label>`;
      row.appendChild(input);
      const u = document.createElement("span"); u.className = "punit"; u.textContent = unit; row.appendChild(u);
      const d = document.createElement("div"); d.className = "pdesc"; d.textContent = `${(r.description || "").split(". ")[0]}${range ? " (" + range + ")" : ""}`;
      row.appendChild(d);
      g.appendChild(row);
    }
    box.appendChild(g);
  }
  // the page's scenario forms, of the kinds the model has
  for (const o of $$("#sc-kind option")) if (!S.meta.scenario_kinds.includes(o.value)) o.remove();
  setPreset("paper");
}

/** The controller's gains, from the served controller fields (display units). */
function controllerDefs() {
  return (S.meta.controller || []).map((d) => ({ ...d, type: typeof d.default === "boolean" ? "boolean" : "number" }));
}
function buildController() {
  const box = $("#ctrl-fields");
  box.innerHTML = "";
  for (const d of controllerDefs()) {
    const row = document.createElement("div"); row.className = "prow"; row.dataset.name = "c." + d.name;
    row.title = `${d.description || ""}${d.display_range ? ` allowed ${d.display_range[0]} .. ${d.display_range[1]} ${d.display_unit}` : ""}`;
    let input;
    if (d.type === "boolean") { input = document.createElement("input"); input.type = "checkbox"; input.checked = !!d.default; }
    else { input = document.createElement("input"); input.type = "text"; input.value = fmt(toDisplay(d.default, d), 4); }
    input.id = "c-" + d.name; input.dataset.scenario = d.name; input.dataset.default = d.type === "boolean" ? String(!!d.default) : input.value;
    input.addEventListener("change", () => { input.classList.remove("bad"); input.classList.toggle("changed", ctrlValue(input) !== input.dataset.default); autoRun(); });
    row.innerHTML = `<label class="pname" for="c-${d.name}">${d.name}</label>`;
    row.appendChild(input);
    const u = document.createElement("span"); u.className = "punit"; u.textContent = d.display_unit || ""; row.appendChild(u);
    box.appendChild(row);
  }
}
function ctrlValue(el) { return el.type === "checkbox" ? String(el.checked) : el.value.trim(); }
function controller() {
  const out = {};
  for (const d of controllerDefs()) {
    const el = document.getElementById("c-" + d.name);
    if (!el || ctrlValue(el) === el.dataset.default) continue;
    if (el.type === "checkbox") { out[d.name] = el.checked; continue; }
    if (!Number.isFinite(Number(el.value))) {
      el.classList.add("bad");
      throw Object.assign(new Error(`Bad value: controller ${d.name} = "${el.value}" is not a number (${d.display_unit})`), { status: 422 });
    }
    out[d.name] = withUnit(el.value, d.display_unit, d.unit);
  }
  return out;
}
function resetController() {
  for (const d of controllerDefs()) {
    const el = document.getElementById("c-" + d.name);
    if (!el) continue;
    if (el.type === "checkbox") el.checked = el.dataset.default === "true"; else el.value = el.dataset.default;
    el.classList.remove("changed", "bad");
  }
}

function displayValueOf(r, si) {
  if (r.choices && r.choices.length) return si ?? "";
  if (si === null || si === undefined) return "";
  return fmt(toDisplay(si, r), 6);
}
function setPreset(name) {
  $("#preset").value = name;
  $("#preset-desc").textContent = (S.meta.presets[name] || {}).description || "";
  const vals = presetValues(name);
  for (const r of paramRows()) {
    const el = document.getElementById("p-" + r.name);
    if (el) { el.value = displayValueOf(r, vals[r.name]); el.classList.remove("bad"); }
  }
  markChanged();
}
function markChanged() {
  const vals = presetValues($("#preset").value);
  for (const r of paramRows()) {
    const el = document.getElementById("p-" + r.name);
    if (el) el.classList.toggle("changed", el.value !== displayValueOf(r, vals[r.name]));
  }
}
function setParam(name, displayValue) {
  const el = document.getElementById("p-" + name);
  if (!el) return;
  el.value = String(displayValue);
  markChanged();
}
/** The parameter overrides (unit strings) that differ from the preset; throws on text that is no number. */
function overrides() {
  const vals = presetValues($("#preset").value);
  const out = {};
  for (const r of paramRows()) {
    const el = document.getElementById("p-" + r.name);
    if (!el) continue;
    if (el.value === displayValueOf(r, vals[r.name])) continue;
    if (r.choices && r.choices.length) { out[r.name] = el.value; continue; }
    const txt = el.value.trim();
    if (txt === "") { if (r.nullable) continue; }
    if (txt === "" || !Number.isFinite(Number(txt))) {
      el.classList.add("bad");
      throw Object.assign(new Error(`Bad value: ${r.name} = "${el.value}" is not a number` +
        (r.display_range ? `; allowed range ${r.display_range[0]} .. ${r.display_range[1]} ${r.display_unit}` : "")), { status: 422 });
    }
    out[r.name] = withUnit(txt, r.display_unit, r.unit);
  }
  return out;
}
function scenario() {
  const kind = $("#sc-kind").value;
  const sc = { kind, t_end: Number($("#sc-tend").value), start: $("#sc-start").value };
  if (!Number.isFinite(sc.t_end)) throw Object.assign(new Error(`Bad value: t_end = "${$("#sc-tend").value}" is not a number of seconds`), { status: 422 });
  if (kind === "current_step") sc.current = `${$("#sc-current").value.trim()} mA`;
  else sc.target = `${$("#sc-target").value.trim()} deg`;
  const c = kind === "angle_step" ? controller() : {};
  if (Object.keys(c).length) sc.controller = c;
  return sc;
}
function scenarioChanged() {
  const k = $("#sc-kind").value;
  $("#sc-target-row").hidden = k === "current_step";
  $("#sc-current-row").hidden = k !== "current_step";
  $("#controller").hidden = k !== "angle_step";
}

// --- share URL ------------------------------------------------------------------------------------
function shareQuery() {
  const q = new URLSearchParams();
  q.set("preset", $("#preset").value);
  q.set("kind", $("#sc-kind").value);
  if ($("#sc-kind").value === "current_step") q.set("current", $("#sc-current").value); else q.set("target", $("#sc-target").value);
  q.set("t_end", $("#sc-tend").value);
  if ($("#sc-start").value !== "unpressurised") q.set("start", $("#sc-start").value);
  const vals = presetValues($("#preset").value);
  for (const r of paramRows()) {
    const el = document.getElementById("p-" + r.name);
    if (el && el.value !== displayValueOf(r, vals[r.name])) q.set("p." + r.name, el.value);
  }
  for (const d of controllerDefs()) {
    const el = document.getElementById("c-" + d.name);
    if (el && ctrlValue(el) !== el.dataset.default) q.set("c." + d.name, ctrlValue(el));
  }
  return q;
}
function applyQuery(q) {
  if (q.get("preset") && S.meta.presets[q.get("preset")]) setPreset(q.get("preset"));
  if (q.get("kind")) $("#sc-kind").value = q.get("kind");
  if (q.get("target")) $("#sc-target").value = q.get("target");
  if (q.get("current")) $("#sc-current").value = q.get("current");
  if (q.get("t_end")) $("#sc-tend").value = q.get("t_end");
  if (q.get("start")) $("#sc-start").value = q.get("start");
  for (const [k, v] of q.entries()) {
    if (k.startsWith("p.")) setParam(k.slice(2), v);
    if (k.startsWith("c.")) {
      const el = document.getElementById("c-" + k.slice(2));
      if (el && el.type === "checkbox") el.checked = v === "true"; else if (el) el.value = v;
      if (el) el.classList.toggle("changed", ctrlValue(el) !== el.dataset.default);
    }
  }
  scenarioChanged();
  return [...q.keys()].length > 0;
}

// --- runs -----------------------------------------------------------------------------------------
function requestBody() {
  return { preset: $("#preset").value, params: overrides(), scenario: scenario(), output: { n_points: 601, series: SERIES_WANTED } };
}
function describe(body) {
  const sc = body.scenario;
  const what = sc.kind === "current_step" ? `${sc.kind} ${sc.current}` : `${sc.kind} ${sc.target}`;
  const ps = [...Object.entries(body.params), ...Object.entries(sc.controller || {})].map(([k, v]) => `${k}=${v}`).join(", ");
  return ps ? `${what}, ${ps}` : what;
}
async function runNow({ play = true } = {}) {
  if (S.busy) { S.again = true; return null; }
  stopLive();
  let body;
  try { body = requestBody(); } catch (e) { say(e.message, "error"); return null; }
  S.busy = true; $("#run").disabled = true;
  say("Running " + describe(body) + " ...");
  try {
    const res = await api("/api/simulate", body);
    markBad(null);
    S.runCount += 1;
    S.run = res; S.runLabel = `#${S.runCount} ${describe(body)}`;
    S.runColor = nextColor();
    S.tEnd = res.series.t[res.series.t.length - 1];
    S.t = 0;
    history.replaceState(null, "", "?" + shareQuery().toString());
    drawPlots(); renderTable(); sendRun();
    const m = res.metrics && res.metrics.p2;
    say(`Done: ${S.runLabel}. p2 settles (2 %) in ${m && m.settling_time_2pct != null ? m.settling_time_2pct.toFixed(3) + " s" : "no time (not settled)"}.`, "ok");
    if (play) setPlaying(true); else setTime(0);
    return res;
  } catch (e) {
    markBad(e); say(e.message, "error"); return null;
  } finally {
    S.busy = false; $("#run").disabled = false;
    if (S.again) { S.again = false; setTimeout(() => runNow(), 0); }
  }
}
let autoTimer = null;
/** A changed value re-runs by itself (when "auto-run" is on), a moment after the last change. */
function autoRun() {
  if (!$("#autorun").checked) return;
  clearTimeout(autoTimer);
  autoTimer = setTimeout(() => runNow(), 300);
}
function nextColor() {
  const used = new Set(S.kept.map((k) => k.color));
  return COLORS.find((c) => !used.has(c)) || COLORS[S.runCount % COLORS.length];
}
function keepRun() {
  if (!S.run) { say("Run something first, then keep it to compare.", "error"); return; }
  if (S.kept.some((k) => k.res === S.run)) { say("This run is kept already."); return; }
  S.kept.push({ res: S.run, label: S.runLabel, color: S.runColor });
  S.runColor = nextColor();
  drawPlots(); renderTable();
  say(`Kept ${S.runLabel}. Change a parameter and Run: both traces show, a colour each.`, "ok");
}
function clearCompare() { S.kept = []; if (S.run) S.runColor = COLORS[0]; drawPlots(); renderTable(); }

// --- plots ----------------------------------------------------------------------------------------
function displaySeries(res, key) {
  const conv = seriesConv(key, res.params);
  return (res.series[key] || []).map((v) => seriesValue(v, conv));
}
function interpOnto(t, tx, ya) {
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
function drawPlots(liveData) {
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
      axes: [{ label: "", size: 28 }, { size: 52, space: 16 }],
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
function escapeHtml(s) { return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]); }
function updateCursor() {
  for (const p of S.plots) {
    const x = p.u.valToPos(S.t, "x");
    p.cur.style.left = `${x}px`; p.cur.style.height = `${p.u.over.clientHeight}px`;
    p.cur.style.display = S.run && !S.live ? "block" : "none";
  }
}

// --- playback -------------------------------------------------------------------------------------
function valueAt(key, t) {
  const s = S.run.series, tt = s.t, a = s[key];
  if (!a) return null;
  let lo = 0, hi = tt.length - 1;
  if (t <= tt[0]) return a[0]; if (t >= tt[hi]) return a[hi];
  while (hi - lo > 1) { const mid = (lo + hi) >> 1; if (tt[mid] <= t) lo = mid; else hi = mid; }
  const f = (t - tt[lo]) / (tt[hi] - tt[lo]);
  return a[lo] + f * (a[hi] - a[lo]);
}
/** "theta 80.0 deg   p2 62.0 kPa gauge   y 40.0 mm": the clock's readout, in the served units. */
function readout(get, params, keys = ["theta", "p2", "y"]) {
  return keys.map((k) => `${k} ${fmt1(seriesValue(get(k), seriesConv(k, params)))} ${seriesUnit(k)}`).join("   ");
}
function fmt1(v) { return v == null || !Number.isFinite(v) ? "" : v.toFixed(1); }
function setTime(t, { send = true } = {}) {
  S.t = Math.min(Math.max(t, 0), S.tEnd);
  $("#scrub").value = String(Math.round(1000 * S.t / (S.tEnd || 1)));
  let txt = `t = ${S.t.toFixed(3)} s`;
  if (S.run) txt += "   " + readout((k) => valueAt(k, S.t), S.run.params);
  $("#clock").textContent = txt;
  updateCursor();
  if (send) sendTime(true);
}
function setPlaying(on) {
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
  setTime(t, { send: false });
  sendTime(false);
  requestAnimationFrame(tick);
}

// --- the scene link -------------------------------------------------------------------------------
function newSid() {
  const a = new Uint8Array(12); crypto.getRandomValues(a);
  return Array.from(a, (b) => b.toString(16).padStart(2, "0")).join("");
}
function wsUrl(path) { return `${location.protocol === "https:" ? "wss:" : "ws:"}//${location.host}${path}`; }
function connectScene() {
  S.sid = sessionStorage.getItem("apu-scene-session") || newSid();
  sessionStorage.setItem("apu-scene-session", S.sid);
  // The relay reads the id from the viser client's websocket query; the cookie is a fallback.
  document.cookie = `apu_scene=${S.sid}; path=/viser; SameSite=Strict`;
  $("#scene").src = `/viser/?websocket=${encodeURIComponent(wsUrl("/viser?session=" + S.sid))}`;
  openSceneChannel();
}
function openSceneChannel() {
  const ws = new WebSocket(wsUrl("/dashboard/scene?session=" + S.sid));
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
      $("#scene-status").textContent = "scene: " + m.detail;
      if (/not running/.test(m.detail)) ws.gaveUp = true;  // the server has no scene: stop trying
    }
  };
  ws.onclose = () => {
    if (ws.gaveUp) return;
    $("#scene-status").textContent = "scene: reconnecting";
    setTimeout(openSceneChannel, 2000);
  };
}
function sceneSend(msg) { if (S.sceneWs && S.sceneWs.readyState === 1) S.sceneWs.send(JSON.stringify(msg)); }
/** Tell the scene which run to show: its reference in the server's run cache, and the time. */
function sendRun() {
  if (!S.run || !S.run.run) return;
  sceneSend({ type: "show", run: S.run.run, t: S.t });
}
function sendTime(force) {
  const now = performance.now();
  if (!force && now - S.lastSent < 33) return;
  S.lastSent = now;
  sceneSend({ type: "time", t: S.t });
}

// --- live mode ------------------------------------------------------------------------------------
function liveSliderSetup() {
  const open = $("#live-mode").value === "open_loop";
  const sl = $("#live-slider");
  if (open) { sl.min = "0"; sl.max = "100"; sl.step = "0.25"; sl.value = "18"; } else { sl.min = "0"; sl.max = "90"; sl.step = "0.5"; sl.value = "45"; }
  $("#live-slider-label").firstChild.textContent = open ? "current " : "setpoint ";
  liveValue();
}
function liveValue() {
  const open = $("#live-mode").value === "open_loop";
  const v = $("#live-slider").value;
  $("#live-value").textContent = open ? `${v} mA` : `${v} deg`;
  return open ? { type: "current", value: `${v} mA` } : { type: "setpoint", value: `${v} deg` };
}
function startLive() {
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
    if (m.type === "error") { say("Live: " + errorText(0, m), "error"); return; }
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
      $("#live-readout").textContent = `t ${m.t.toFixed(2)} s   ` + readout((k) => m[k], liveParams, ["theta", "p2", "current"]);
      $("#clock").textContent = `live t = ${m.t.toFixed(2)} s   ` + readout((k) => m[k], liveParams);
    }
  };
  ws.onclose = (ev) => {
    if (S.live === ws) { S.live = null; $("#live-toggle").textContent = "Start live"; if (ev.code !== 1000 && ev.code !== 1005) say(`Live session closed (${ev.code}${ev.reason ? ": " + ev.reason : ""}).`, "error"); }
  };
}
/** The live run's parameters in SI: the preset's values with the typed overrides read back. */
function paramsSI(overridesDisplay) {
  const out = { ...presetValues($("#preset").value) };
  for (const r of paramRows()) {
    const el = document.getElementById("p-" + r.name);
    if (el && r.name in overridesDisplay && !(r.choices && r.choices.length)) out[r.name] = fromDisplay(Number(el.value), r);
  }
  return out;
}
function stopLive() {
  if (!S.live) return;
  const ws = S.live; S.live = null; ws.close(1000);
  $("#live-toggle").textContent = "Start live";
  drawPlots(); if (S.run) { sendRun(); setTime(S.t); }
}

// --- studies --------------------------------------------------------------------------------------
let studyPlot = null;
function showStudy(title, xLabel, yLabel, x, ys, labels, caption) {
  $("#study-card").hidden = false;
  $("#study-title").textContent = title;
  $("#study-caption").textContent = caption || "";
  if (studyPlot) studyPlot.destroy();
  const series = [{ label: xLabel }, ...ys.map((_, i) => ({ label: labels[i], stroke: COLORS[i % COLORS.length], width: 2 }))];
  const w = Math.max(360, $("#study-card").clientWidth - 24);
  $("#study-card").scrollIntoView({ block: "nearest" });
  studyPlot = new uPlot({ width: w, height: 260, scales: { x: { time: false } }, series,
    axes: [{ label: xLabel }, { label: yLabel, size: 56 }], legend: { show: true } }, [x, ...ys], $("#study-plot"));
}
async function runStudy(kind) {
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
          cv("gap")(col.gap), keys.map((k) => cv("p2")(col[k])), keys.map((k) => "n = " + k.slice(4)),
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
    if (!ok.length) throw new Error("No case of the study could run: " + failures.join("; "));
    const t = ok[0].series.t;
    const times = results.map((r, i) => `${labels[i]}: ${!r ? "cannot run" : r.metrics.p2.settling_time_2pct == null ? "not settled" : r.metrics.p2.settling_time_2pct.toFixed(3) + " s"}`);
    showStudy(`The paper's sweep of ${kind.slice(6)}: p2 after a feed-forward step to 80 deg`, "t (s)", "p2 (kPa gauge)", t,
      results.map((r) => (r ? interpOnto(t, r.series.t, displaySeries(r, "p2")) : t.map(() => null))), labels,
      "2 % settling time of p2: " + times.join("; ") + "." + (failures.length ? " Not possible: " + failures.join("; ") + "." : ""));
    prog.textContent = "";
    say(`Study done: ${kind}.`, "ok");
  } catch (e) { prog.textContent = ""; markBad(e); say(e.message, "error"); }
}

/** Submit a job, follow its progress, return its rows (in case order, with their series). */
async function runJob(body, prog) {
  const job = await api("/api/jobs", body);
  for (;;) {
    const st = await api(job.links.self, null, { method: "GET" });
    prog.textContent = `case ${st.progress.done} of ${st.progress.total} ...`;
    if (st.state === "done") break;
    if (st.state === "failed" || st.state === "cancelled") throw new Error(`The study's job ${st.state}: ${st.error || ""}`);
    await new Promise((r) => setTimeout(r, 250));
  }
  return (await api(job.links.results + "?series=true", null, { method: "GET" })).rows;
}

// --- table ----------------------------------------------------------------------------------------
function renderTable() {
  const rows = [...S.kept.map((k) => ({ res: k.res, label: k.label, color: k.color })), ...(S.run && !S.kept.some((k) => k.res === S.run) ? [{ res: S.run, label: S.runLabel, color: S.runColor }] : [])];
  const s = (v, f = 3) => (v == null || !Number.isFinite(v) ? "—" : v.toFixed(f));
  $("#metrics tbody").innerHTML = rows.map((r) => {
    const m = r.res.metrics || {}, p = m.p2 || {}, th = m.theta || {};
    return `<tr><td><span class="swatch" style="background:${r.color}"></span></td><td>${escapeHtml(r.label)}</td>` +
      `<td>${s(p.settling_time_2pct)} s</td><td>${s(p.t63)} s</td><td>${s(seriesValue(th.final_value, seriesConv("theta")), 1)} ${seriesUnit("theta")}</td>` +
      `<td>${s(th.settling_time_2pct)} s</td><td>${s(th.overshoot_pct, 1)} %</td></tr>`;
  }).join("");
}

// --- export ---------------------------------------------------------------------------------------
function download(name, blob) {
  const a = document.createElement("a"); a.href = URL.createObjectURL(blob); a.download = name;
  document.body.appendChild(a); a.click(); setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 1000);
}
async function exportCsv() {
  let body; try { body = requestBody(); } catch (e) { say(e.message, "error"); return; }
  try {
    const res = await fetch("/api/simulate?format=csv", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
    if (!res.ok) { let d = null; try { d = await res.json(); } catch { /* not JSON */ } throw new Error(errorText(res.status, d)); }
    download("apu-servo-run.csv", await res.blob());
  } catch (e) { say("Export failed: " + e.message, "error"); }
}
function exportJson() {
  if (!S.run) { say("Run something first.", "error"); return; }
  download("apu-servo-run.json", new Blob([JSON.stringify(S.run)], { type: "application/json" }));
}

// --- guided demo ----------------------------------------------------------------------------------
const DEMO = [
  { title: "Open to 80 deg", caption: "Closed loop: a PD controller with feed-forward takes the plate from closed to 80 deg. " +
      "Watch the chamber fill (its colour is p2), the piston push the rod l1 and turn the crank l2. " +
      "p2 settles near 62 kPa gauge in about 0.6 s: the paper's response time is this 2 % settling time of p2.",
    apply() { clearCompare(); setPreset("paper"); resetController(); setScenario("angle_step", 80, 3); } },
  { title: "A smaller orifice", caption: "The first run is kept (its colour stays). Now the fixed orifice d1 is 0.5 mm instead of 1 mm: " +
      "less air flows in, the chamber fills more slowly, and the plate needs more than twice as long (see the table). " +
      "The paper: a larger d1 or a smaller V makes the system faster.",
    apply() { if (S.run) keepRun(); setParam("d1", "0.5"); setScenario("angle_step", 80, 3); } },
  { title: "Why the open loop snaps past 67 deg", caption: "Open loop, a constant 24 mA. The pressure that holds the plate peaks " +
      "(about 64 kPa gauge near 67 deg) because the aerodynamic load falls faster than the spring stiffens. Past the peak a " +
      "constant pressure cannot hold the plate: it creeps to about 70 deg, then snaps to the 90 deg stop. Holding 80 deg needs the loop.",
    apply() { clearCompare(); setPreset("paper"); resetController(); setScenario("current_step", 24, 4); } },
  { title: "When the loop oscillates", caption: "The same controller gains with a chamber of 125 mL instead of 50 mL: the pressure " +
      "lags more, and the loop falls into a limit cycle between about 40 and 90 deg. Stability margins are a real question: " +
      "try V = 75 mL, or change the gains of the controller.",
    apply() { setPreset("paper"); resetController(); setParam("V", "125"); setScenario("angle_step", 80, 4); } },
];
function setScenario(kind, value, tEnd) {
  $("#sc-kind").value = kind;
  if (kind === "current_step") $("#sc-current").value = String(value); else $("#sc-target").value = String(value);
  $("#sc-tend").value = String(tEnd);
  scenarioChanged();
}
async function demoGo(i) {
  if (i < 0 || i >= DEMO.length) return;
  S.demo = i;
  const st = DEMO[i];
  $("#demo").hidden = false;
  $("#demo-title").textContent = st.title;
  $("#demo-step").textContent = `step ${i + 1} / ${DEMO.length}`;
  $("#demo-caption").textContent = st.caption;
  $("#demo-prev").disabled = i === 0;
  $("#demo-next").disabled = i === DEMO.length - 1;
  $("#speed").value = "0.5";
  st.apply();
  await runNow({ play: true });
  $("#demo").dataset.done = String(i + 1);
}

// --- start ----------------------------------------------------------------------------------------
async function main() {
  $$(".tabs button").forEach((b) => b.addEventListener("click", () => {
    $$(".tabs button").forEach((x) => x.classList.toggle("active", x === b));
    $$(".tab").forEach((t) => t.classList.toggle("active", t.id === b.dataset.tab));
  }));
  $("#run").addEventListener("click", () => runNow());
  $("#play").addEventListener("click", () => setPlaying(!S.playing));
  $("#scrub").addEventListener("input", () => { setPlaying(false); setTime(Number($("#scrub").value) / 1000 * S.tEnd); });
  $("#keep").addEventListener("click", keepRun);
  $("#clear-compare").addEventListener("click", clearCompare);
  $("#export-csv").addEventListener("click", exportCsv);
  $("#export-json").addEventListener("click", exportJson);
  $("#share").addEventListener("click", async () => {
    const url = location.origin + location.pathname + "?" + shareQuery().toString();
    history.replaceState(null, "", url);
    try { await navigator.clipboard.writeText(url); say("Link copied: " + url, "ok"); } catch { say("Share this link: " + url, "ok"); }
  });
  $("#preset").addEventListener("change", () => setPreset($("#preset").value));
  $("#reset").addEventListener("click", () => { setPreset($("#preset").value); resetController(); say("Parameters and gains reset to the preset's values."); });
  $("#sc-kind").addEventListener("change", () => { scenarioChanged(); autoRun(); });
  for (const id of ["#sc-target", "#sc-current", "#sc-tend", "#sc-start"]) $(id).addEventListener("change", autoRun);
  $("#param-filter").addEventListener("input", () => {
    const q = $("#param-filter").value.toLowerCase();
    $$(".prow").forEach((r) => { r.hidden = q && !(r.dataset.name.toLowerCase().includes(q) || (r.title || "").toLowerCase().includes(q)); });
  });
  $$("[data-study]").forEach((b) => b.addEventListener("click", () => runStudy(b.dataset.study)));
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
  } catch (e) { say("Cannot load the parameters: " + e.message, "error"); return; }
  buildPanel();
  buildController();
  scenarioChanged();
  const q = new URLSearchParams(location.search);
  applyQuery(q);
  document.body.dataset.ready = "1";
  await runNow({ play: true });
}
main();
