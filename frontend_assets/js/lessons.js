/* Lessons (GET /api/lessons): a trainer's steps played on the page, and the faults box.
 *
 * A step (server/lessons.py) sets a preset, parameters (SI, shown in their display units), a
 * scenario and faults, then runs, plays or opens a study; its caption, what to look at and an
 * optional question (choices, then the explanation) show in the demo card. The faults box holds
 * the faults of the next runs ('kind=size@T', one a line), which the scenario carries (S.faults).
 */
import { $, S, fmt, toDisplay } from "./state.js";
import { api, errorText, say } from "./api.js";
import { paramRows, resetController, setParam, setPreset, setScenario } from "./panel.js";
import { autoRun, clearCompare, keepRun, runNow } from "./runs.js";
import { runStudy } from "./studies.js";

const DEG = Math.PI / 180;
const cache = new Map();
let stepSeq = 0; // the latest lessonGo: an older one still waiting for its run does not finish

/** Until no run is in flight (the page's first run, an auto-run, a follower's page state). */
export async function idle() {
  while (S.busy) await new Promise((r) => setTimeout(r, 20));
}

/** The step's own run, on screen before the step is done: runNow only queues another run while
 * one is in flight, so the run in flight is waited for first. */
async function runStep(opts) {
  await idle();
  S.again = false; // this run carries the step's values
  return runNow(opts);
}

async function lesson(id) {
  if (!cache.has(id)) cache.set(id, await api(`/api/lessons/${encodeURIComponent(id)}`, null, { method: "GET" }));
  return cache.get(id);
}

function el(tag, attrs = {}, text = "") {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text) e.textContent = text;
  return e;
}

/** A fault object (as the server serves it) in its compact form. */
export function faultText(f) {
  if (typeof f === "string") return f;
  const size = f.size === null || f.size === undefined ? "" : `=${f.size}`;
  const until = f.until === null || f.until === undefined ? "" : `~${f.until}`;
  return `${f.kind}${size}@${f.at}${until}`;
}

/** The faults typed in the box, one a line (or comma separated): the scenario's faults. */
export function readFaults() {
  const box = $("#faults-text");
  S.faults = box ? box.value.split(/[\n,]/).map((x) => x.trim()).filter(Boolean) : [];
  return S.faults;
}

/** While live, the box's new lines are injected now; an emptied box repairs (server/live.py). */
function injectLive() {
  if (S.liveFaultsOf !== S.live) { S.liveFaults = []; S.liveFaultsOf = S.live; } // a new session
  const sent = S.liveFaults;
  if (!S.faults.length && sent.length) S.live.send(JSON.stringify({ type: "fault", clear: true }));
  for (const f of S.faults) if (!sent.includes(f)) S.live.send(JSON.stringify({ type: "fault", fault: f }));
  S.liveFaults = [...S.faults];
}

/** The faults box (and so the next runs' faults) set to ``list``. */
export function showFaults(list) {
  S.faults = list.map(faultText);
  if ($("#faults-text")) $("#faults-text").value = S.faults.join("\n");
}

function setStepParams(st) {
  if (st.preset) { setPreset(st.preset); resetController(); }
  const rows = new Map(paramRows().map((r) => [r.name, r]));
  for (const [name, si] of Object.entries(st.params || {})) {
    const r = rows.get(name);
    if (r) setParam(name, r.choices?.length ? si : fmt(toDisplay(si, r), 6));
  }
  const sc = st.scenario;
  if (sc) {
    const kind = sc.kind || $("#sc-kind").value;
    const tEnd = sc.t_end ?? Number($("#sc-tend").value);
    const value = kind === "current_step" ? fmt((sc.current ?? 0) * 1e3, 6) : fmt((sc.target ?? 80 * DEG) / DEG, 6);
    setScenario(kind, value, tEnd);
  }
  showFaults(st.faults || []);
}

function lookAt(h) {
  const box = $("#lesson-look");
  for (const p of S.plots || []) p.div.classList.toggle("highlight", !!h?.plot && p.key === h.plot);
  S.highlight = h || null;
  if (!h) { box.hidden = true; return; }
  const parts = [];
  if (h.plot) parts.push(`the ${h.plot} plot${h.t0 != null ? ` from ${h.t0} s` : ""}${h.t1 != null ? ` to ${h.t1} s` : ""}`);
  if (h.scene) parts.push(`the scene's ${h.scene} label`);
  box.textContent = `Look at ${parts.join(" and ")}.`;
  box.hidden = false;
}

function ask(q) {
  const box = $("#lesson-question");
  box.innerHTML = "";
  box.hidden = !q;
  if (!q) return;
  box.appendChild(el("p", { class: "lesson-q" }, q.text));
  const answer = el("p", { class: "lesson-answer", hidden: "" });
  q.choices.forEach((c, i) => {
    const b = el("button", { "data-choice": String(i) }, c);
    b.addEventListener("click", () => {
      for (const x of box.querySelectorAll("button")) x.disabled = true;
      b.classList.add(i === q.answer ? "right" : "wrong");
      answer.textContent = `${i === q.answer ? "Right." : `Not quite: the answer is "${q.choices[q.answer]}".`} ${q.explanation}`;
      answer.hidden = false;
      document.dispatchEvent(new CustomEvent("lesson-answer", { detail: { step: S.demo, choice: i } }));
    });
    box.appendChild(b);
  });
  box.appendChild(answer);
}

/** Play step i of the lesson ``id``: set, run or study, and show what to look at. A follower
 * (``follow``) only shows the step: the presenter's state brings its runs (presenter.js); it runs
 * the step's study only with ``study`` (a follower's join code runs no job, server/auth.py). */
export async function lessonGo(id, i, { follow = false, study = true } = {}) {
  let les;
  try { les = await lesson(id); } catch (e) { say(e.message, "error"); return; }
  if (i < 0 || i >= les.steps.length) return;
  const seq = ++stepSeq;
  S.lessonId = id;
  S.demo = i;
  const st = les.steps[i];
  $("#demo").hidden = false;
  if ($("#lesson-pick")) $("#lesson-pick").value = id;
  $("#demo-title").textContent = st.title;
  $("#demo-step").textContent = `step ${i + 1} / ${les.steps.length}`;
  $("#demo-caption").textContent = st.caption;
  $("#demo-prev").disabled = i === 0;
  $("#demo-next").disabled = i === les.steps.length - 1;
  $("#speed").value = "0.5";
  delete $("#demo").dataset.done;
  await idle(); // the previous step's run, kept beside this one
  if (seq !== stepSeq) return;
  if (!follow) {
    if (st.clear_compare) clearCompare();
    else if (st.keep && S.run) keepRun();
    setStepParams(st);
  }
  ask(st.question);
  document.dispatchEvent(new CustomEvent("lesson-step", { detail: { id, step: i, question: st.question } }));
  if (!follow && (st.run === "play" || st.run === "run")) await runStep({ play: st.run === "play" });
  else if (st.run === "study" && study) { await idle(); await runStudy(st.study); }
  if (seq !== stepSeq) return;
  lookAt(st.highlight);
  $("#demo").dataset.done = String(i + 1);
}

async function upload(file) {
  const text = await file.text();
  try {
    const type = file.name.endsWith(".json") ? "application/json" : "application/yaml";
    const res = await fetch("/api/lessons", { method: "POST", headers: { "Content-Type": type }, body: text });
    const body = await res.json().catch(() => null);
    if (!res.ok) {
      const items = body && Array.isArray(body.detail) ? body.detail : [];
      const where = (d) => (d.loc || []).slice(1).map((x) => (typeof x === "number" ? `[${x}]` : `.${x}`)).join("").slice(1);
      throw new Error(`The lesson file has errors: ${items.length ? items.map((d) => `${where(d)}: ${d.msg}`).join("; ") : errorText(res.status, body)}`);
    }
    const r = body;
    cache.delete(r.id);
    await fillPicker();
    say(`Lesson "${r.title}" uploaded (${r.steps} steps).`, "ok");
    await lessonGo(r.id, 0);
  } catch (e) { say(e.message, "error"); }
}

async function fillPicker() {
  const data = await api("/api/lessons", null, { method: "GET" });
  S.faultKinds = data.faults;
  const sel = $("#lesson-pick");
  sel.innerHTML = "";
  for (const l of data.lessons) sel.appendChild(el("option", { value: l.id }, `${l.title} (${l.steps})`));
  if (S.lessonId) sel.value = S.lessonId;
  const hint = $("#faults-hint");
  if (hint) hint.title = Object.entries(data.faults).map(([k, d]) => `${k}: ${d}`).join("\n");
}

/** The lesson controls in the demo card and the faults box under the scenario (built here, so
 * that the page's layout needs no more than the two places they go). */
export async function setupLessons() {
  const card = $("#demo");
  const bar = el("div", { class: "lesson-bar" });
  const pick = el("select", { id: "lesson-pick", title: "The lessons the server offers" });
  const file = el("input", { id: "lesson-file", type: "file", accept: ".yaml,.yml,.json", title: "Upload your own lesson file" });
  pick.addEventListener("change", () => lessonGo(pick.value, 0));
  file.addEventListener("change", () => { if (file.files[0]) upload(file.files[0]); file.value = ""; });
  bar.append(el("label", {}, "lesson "), pick, el("label", { class: "lesson-upload" }, " upload "), file);
  card.insertBefore(bar, card.firstChild);
  const look = el("p", { id: "lesson-look", class: "hint", hidden: "" });
  const question = el("div", { id: "lesson-question", class: "lesson-question", hidden: "" });
  card.insertBefore(question, card.querySelector(".demo-buttons"));
  card.insertBefore(look, question);

  const fs = el("fieldset", { id: "faults" });
  fs.append(el("legend", {}, "Faults"));
  const hint = el("p", { id: "faults-hint", class: "hint" }, "One a line, kind=size@T (a step) or @T1~T2 (a ramp): chamber_leak=0.3mm@1");
  const ta = el("textarea", { id: "faults-text", rows: "2", cols: "28", spellcheck: "false", placeholder: "supply_drop=-30kPa@1~2" });
  ta.addEventListener("change", () => { readFaults(); if (S.live?.readyState === 1) injectLive(); else autoRun(); });
  fs.append(hint, ta);
  const anchor = $("#controller");
  if (anchor) anchor.parentNode.insertBefore(fs, anchor); else $("#tab-params").appendChild(fs);
  try { await fillPicker(); } catch (e) { say(`Cannot load the lessons: ${e.message}`, "error"); }
}
