/* The page's state as one versioned object: the share link, the session file and (later) the
 * presenter's sync and lesson steps all carry it. Schema (docs/dashboard.md, "Page state"):
 *
 *   { "schema": "apu-servo/page-state", "version": 1,
 *     "format_version": 1, "model_version": 2,         // the server's, when it was captured
 *     "run":  <request> | null,                        // the run on screen: POST /api/simulate's body
 *     "kept": [{ "request": <request>, "name": null | "...", "color": "#1f6feb", "hidden": false }],
 *     "view": { "signals": ["p2", ...] | null, "xy": {"x", "y"} | null, "zoom": {"min", "max"} | null,
 *               "marks": [t, t], "t": 0.42, "diff": [i, j | "run"] | null, "diff_key": "p2" | null } }
 *
 * Runs travel as their requests and are re-run on open (a run costs about a millisecond). */
import { $, COLORS, S } from "./state.js";
import { api, say } from "./api.js";
import { applyQuery, controllerDefs, paramRows, resetController } from "./panel.js";
import { drawPlots, resetZoom } from "./plots.js";
import { download, relabel, renderTable, runNow } from "./runs.js";
import { setTime } from "./playback.js";
import { showFaults } from "./lessons.js";

export const PAGE_STATE_VERSION = 1;
export const PAGE_STATE_SCHEMA = "apu-servo/page-state";

function strip(v, unit) {
  const s = String(v);
  return unit && s.endsWith(` ${unit}`) ? s.slice(0, -unit.length - 1) : s;
}

/** A request as the legacy link's query (?kind=angle_step&target=80&p.d1=0.75): readable, and
 * what panel.applyQuery reads. */
export function bodyQuery(body) {
  const q = new URLSearchParams();
  const v = S.meta.versions;
  q.set("v", `${v.format_version}.${v.model_version}`);
  q.set("preset", body.preset || "paper");
  const sc = body.scenario || {};
  q.set("kind", sc.kind);
  if (sc.kind === "current_step") q.set("current", strip(sc.current, "mA")); else q.set("target", strip(sc.target, "deg"));
  q.set("t_end", String(sc.t_end));
  if (sc.start && sc.start !== "unpressurised") q.set("start", sc.start);
  const rows = Object.fromEntries(paramRows().map((r) => [r.name, r]));
  for (const [k, val] of Object.entries(body.params || {})) q.set(`p.${k}`, strip(val, rows[k]?.display_unit));
  const defs = Object.fromEntries(controllerDefs().map((d) => [d.name, d]));
  for (const [k, val] of Object.entries(sc.controller || {})) q.set(`c.${k}`, strip(val, defs[k]?.display_unit));
  return q;
}

export function runUrl(body) { return `${location.pathname}?${bodyQuery(body).toString()}`; }

export function capturePageState() {
  const v = S.meta.versions;
  return {
    schema: PAGE_STATE_SCHEMA, version: PAGE_STATE_VERSION,
    format_version: v.format_version, model_version: v.model_version,
    run: S.runBody || null,
    kept: S.kept.map((k) => ({ request: k.body, name: k.name || null, color: k.color, hidden: !!k.hidden })),
    view: { signals: S.signals, xy: S.xy, zoom: S.zoom, marks: S.marks.slice(), t: S.t, diff: S.diff, diff_key: S.diffKey },
  };
}

/** An older or foreign state made current: the state and the notes on what changed; throws on
 * what cannot be read. */
export function migratePageState(state) {
  const notes = [];
  if (!state || typeof state !== "object") throw new Error("not a page state (a JSON object)");
  let st = state;
  if (st.schema !== PAGE_STATE_SCHEMA) {
    // a bare request (a run's JSON export or POST /api/simulate's body): the run on screen
    if (st.scenario || st.request) st = { schema: PAGE_STATE_SCHEMA, version: 1, run: st.request || st, kept: [] };
    else throw new Error(`not a page state (no "schema": "${PAGE_STATE_SCHEMA}")`);
    notes.push("read as a single run (no page state)");
  }
  if (st.version > PAGE_STATE_VERSION) {
    throw new Error(`made by a newer page (page state version ${st.version}; this page reads up to ${PAGE_STATE_VERSION})`);
  }
  const now = S.meta.versions.model_version;
  if (st.model_version != null && st.model_version !== now) {
    notes.push(`made with model version ${st.model_version}; the server runs version ${now}, so the re-run results may differ (see the CHANGELOG)`);
  }
  return { state: { run: null, kept: [], view: {}, ...st }, notes };
}

/** Put a page state on screen: the panel from its run, its kept runs re-run, its view. */
export async function applyPageState(input) {
  const { state, notes } = migratePageState(input);
  const view = state.view || {};
  S.kept = [];
  S.signals = Array.isArray(view.signals) ? view.signals : null;
  S.xy = view.xy?.x && view.xy?.y ? { x: view.xy.x, y: view.xy.y } : null;
  S.diffKey = view.diff_key || null;
  const failed = [];
  for (const [i, k] of (state.kept || []).entries()) {
    try {
      const res = await api("/api/simulate", k.request);
      S.runCount += 1;
      S.kept.push({ res, body: k.request, n: S.runCount, name: k.name || null, color: k.color || COLORS[i % COLORS.length], hidden: !!k.hidden });
    } catch (e) { failed.push(`kept run ${i + 1}: ${e.message}`); }
  }
  S.diff = Array.isArray(view.diff) ? view.diff : null;
  // the run's faults too (the panel's query has none): the re-run is the run that was captured
  if (state.run) { resetController(); applyQuery(bodyQuery(state.run)); showFaults(state.run.scenario?.faults || []); }
  relabel();
  if (state.run) await runNow({ play: false });
  else { drawPlots(); renderTable(); }
  S.marks = Array.isArray(view.marks) ? view.marks.filter(Number.isFinite).slice(0, 2) : [];
  if (view.zoom && Number.isFinite(view.zoom.min) && Number.isFinite(view.zoom.max)) {
    S.zoom = { min: view.zoom.min, max: view.zoom.max };
    drawPlots();
  } else resetZoom();
  if (Number.isFinite(view.t)) setTime(view.t);
  S.signalsChanged?.();
  const all = [...notes, ...failed];
  if (all.length) say(`Page state: ${all.join("; ")}.`, failed.length ? "error" : "info");
  return all;
}

function b64url(text) {
  const bytes = new TextEncoder().encode(text);
  let bin = ""; for (const b of bytes) bin += String.fromCharCode(b);
  return btoa(bin).replace(/\+/g, "-").replace(/\//g, "_").replace(/=+$/, "");
}

function unb64url(s) {
  const bin = atob(s.replace(/-/g, "+").replace(/_/g, "/"));
  return new TextDecoder().decode(Uint8Array.from(bin, (c) => c.charCodeAt(0)));
}

/** The share link: the run on screen, readable, and the whole page state (kept runs too). */
export function shareUrl() {
  if (!S.runBody) return null;
  const q = bodyQuery(S.runBody);
  q.set("state", b64url(JSON.stringify(capturePageState())));
  return `${location.origin}${location.pathname}?${q.toString()}`;
}

/** A link's page state, or null (a legacy link: panel.applyQuery reads it). */
export function linkState(q) {
  const s = q.get("state");
  if (!s) return null;
  try { return JSON.parse(unb64url(s)); } catch (e) { say(`The link's page state cannot be read: ${e.message}`, "error"); return null; }
}

export function saveSession() {
  if (!S.runBody) { say("Run something first.", "error"); return; }
  download("apu-servo-session.json", new Blob([JSON.stringify(capturePageState(), null, 1)], { type: "application/json" }));
  say("Session saved: the parameters, the kept runs and the view (runs re-run on load).", "ok");
}

export async function loadSession(file) {
  try {
    const state = JSON.parse(await file.text());
    await applyPageState(state);
    if (!$("#message").classList.contains("error")) say(`Session loaded: ${S.kept.length} kept run(s) and the run on screen.`, "ok");
  } catch (e) { say(`Cannot load the session: ${e.message}`, "error"); }
}
