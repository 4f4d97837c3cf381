/* Presenter mode (server/presenter.py): the trainer presents, trainees follow read-only.
 *
 * The trainer's "Present" (in the demo card) starts a presentation: a join code and link for the
 * trainees. At up to 30 Hz the page sends its state when it changed: the page-state schema of
 * pagestate.js (capturePageState, versioned by PAGE_STATE_VERSION) where the page has it, and the
 * lesson step and playback clock. A follower (?join=CODE) applies each state, with its controls
 * inert; "Detach" explores a copy, "Follow" comes back to the trainer's latest state. A lesson's
 * question is answered by the trainees; the trainer sees how many chose what, no names.
 *
 * A trainee's page joins first (admit: POST /api/presentations/{code}/join), before it loads
 * anything: with a server token set, that sets the follower cookie, which admits the page's reads
 * and only the presenter's own lessons and runs (server/auth.py). So the follower renders from the
 * presenter's state: it re-runs the state's runs (the page state carries their requests) and shows
 * the lesson's step without running it; a study step's curves only where the join gave "all" rights.
 */
import { $, S } from "./state.js";
import { api, say } from "./api.js";
import { idle, lessonGo } from "./lessons.js";
import { setPlaying, setTime } from "./playback.js";

const RATE_MS = 1000 / 30;
let pageState = null; // pagestate.js, where the page has it
const P = { ws: null, code: null, token: null, role: null, rights: "all", following: true, latest: null, last: "", timer: null, applied: "", pending: null, applying: null };

async function loadPageState() {
  if (pageState !== null) return pageState;
  try { pageState = await import("./pagestate.js"); } catch { pageState = false; }
  return pageState;
}

function wsUrl(code, token) {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  return `${proto}//${location.host}/api/presentations/${code}${token ? `?token=${encodeURIComponent(token)}` : ""}`;
}

function status(text) { const el = $("#presenter-status"); if (el) el.textContent = text; }

function capture() {
  const out = { lesson: S.demo >= 0 ? { id: S.lessonId, step: S.demo } : null, t: S.t, playing: S.playing };
  if (pageState?.capturePageState) out.page = { version: pageState.PAGE_STATE_VERSION, state: pageState.capturePageState() };
  return out;
}

/** The page state without its clock: what, changed, is put on screen again (the clock alone
 * moves at up to 30 Hz while the trainer plays; it only sets the time). */
function pageKey(state) {
  const { view, ...rest } = state || {};
  const { t, ...still } = view || {};
  return JSON.stringify({ ...rest, view: still });
}

async function applyOne(st) {
  if (st.page && pageState?.applyPageState) {
    const key = pageKey(st.page.state);
    if (key !== P.applied) {
      await idle(); // the page's own run first: applyPageState's run is not queued behind it
      P.applied = key;
      await pageState.applyPageState(st.page.state);
    }
  }
  const les = st.lesson;
  // the step's caption and question; its runs come with the page state (a study, where allowed)
  if (les && (les.id !== S.lessonId || les.step !== S.demo)) await lessonGo(les.id, les.step, { follow: true, study: P.rights === "all" });
  if (S.run) { setPlaying(false); setTime(st.t); if (st.playing) setPlaying(true); }
}

/** A follower applies one state at a time, the latest: states arrive faster than runs finish. */
function apply(st) {
  P.pending = st;
  if (!P.applying) {
    P.applying = (async () => {
      while (P.pending) {
        const next = P.pending;
        P.pending = null;
        try { await applyOne(next); } catch (e) { say(`Cannot follow: ${e.message}`, "error"); }
      }
      P.applying = null;
    })();
  }
  return P.applying;
}

/** The trainer: start a presentation and send the page's state while it changes. */
export async function present() {
  await loadPageState();
  let r;
  try { r = await api("/api/presentations", null); } catch (e) { say(e.message, "error"); return; }
  Object.assign(P, { code: r.code, token: r.token, role: "presenter" });
  const ws = new WebSocket(wsUrl(r.code, r.token));
  P.ws = ws;
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "tally") showTally(m);
    if (m.type === "error") say(m.detail.map((d) => d.msg).join("; "), "error");
  };
  ws.onopen = () => {
    P.timer = setInterval(() => {
      const text = JSON.stringify(capture());
      if (text !== P.last && ws.readyState === 1) { P.last = text; ws.send(JSON.stringify({ type: "state", state: JSON.parse(text) })); }
    }, RATE_MS);
  };
  ws.onclose = () => { clearInterval(P.timer); status("presentation ended"); };
  const link = `${location.origin}${location.pathname}?join=${r.code}`;
  status(`presenting: code ${r.code}, ${link}`);
  $("#presenter-status").dataset.code = r.code;
  say(`Trainees join with the code ${r.code}: ${link}`, "ok");
}

function showTally(m) {
  const box = $("#presenter-tally");
  if (!box) return;
  box.hidden = !m.id;
  box.textContent = `answers (${m.followers} following): ${m.counts.map((n, i) => `${String.fromCharCode(65 + i)} ${n}`).join(", ")}`;
  box.dataset.counts = m.counts.join(",");
}

/** The trainer's step with a question: open it for the trainees. */
document.addEventListener("lesson-step", (ev) => {
  const q = ev.detail.question;
  if (P.role === "presenter" && q && P.ws?.readyState === 1) P.ws.send(JSON.stringify({ type: "question", id: `${S.lessonId}:${S.demo}`, choices: q.choices.length }));
});

/** A trainee's answer goes to the trainer's tally. */
document.addEventListener("lesson-answer", (ev) => {
  if (P.role === "follower" && P.ws?.readyState === 1) P.ws.send(JSON.stringify({ type: "answer", id: `${S.lessonId}:${ev.detail.step}`, choice: ev.detail.choice }));
});

function setFollowing(on) {
  P.following = on;
  document.body.classList.toggle("following", on);
  for (const el of document.querySelectorAll("#panel, header, #demo .demo-buttons, #lesson-pick, #lesson-file")) el.inert = on;
  $("#presenter-follow").textContent = on ? "Detach" : "Follow";
  if (on && P.latest) { P.applied = ""; apply(P.latest); } // back to the trainer's state, whole
}

/** A trainee: follow presentation ``code`` read-only. */
export async function join(code) {
  await loadPageState();
  Object.assign(P, { code, role: "follower" });
  const ws = new WebSocket(wsUrl(code));
  P.ws = ws;
  ws.onmessage = async (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "state") { P.latest = m.state; if (P.following) await apply(m.state); document.body.dataset.followSeq = String(m.seq); }
    else if (m.type === "joined") status(`following ${m.code}`);
    else if (m.type === "ended") { status("the presentation ended"); setFollowing(false); }
    else if (m.type === "error") say(m.detail.map((d) => d.msg).join("; "), "error");
  };
  $("#presenter-follow").hidden = false;
  setFollowing(true);
}

/** The join code of this page's address (?join=CODE), or null. */
export function joinCode() {
  const code = new URLSearchParams(location.search).get("join");
  return code ? code.trim().toUpperCase() : null;
}

/** Join presentation ``code`` before the page loads anything: with a server token set, the answer
 * sets the follower cookie that admits a follower page's reads. A wrong or ended code is said. */
export async function admit(code) {
  try {
    const r = await api(`/api/presentations/${encodeURIComponent(code)}/join`, null);
    P.rights = r.rights;
    return r;
  } catch (e) { say(`Cannot join the presentation ${code}: ${e.message}`, "error"); return null; }
}

/** The presenter controls in the demo card's lesson bar, and ?join=CODE on load. */
export async function setupPresenter() {
  const bar = $(".lesson-bar");
  if (bar) {
    const b = document.createElement("button");
    b.id = "presenter-start"; b.textContent = "Present"; b.title = "Start a presentation that trainees follow";
    b.addEventListener("click", present);
    const f = document.createElement("button");
    f.id = "presenter-follow"; f.hidden = true; f.textContent = "Detach";
    f.addEventListener("click", () => setFollowing(!P.following));
    const s = document.createElement("span"); s.id = "presenter-status"; s.className = "mono";
    bar.append(b, f, s);
    const t = document.createElement("p"); t.id = "presenter-tally"; t.className = "hint"; t.hidden = true;
    $("#demo").appendChild(t);
  }
  const code = joinCode();
  if (code) { $("#demo").hidden = false; await join(code); }
}
