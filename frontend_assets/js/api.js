/* Talking to the server's REST API, and the message bar. */
import { $, $$ } from "./state.js";
import { showLogin } from "./login.js";

export function say(text, kind = "info") {
  const m = $("#message");
  m.hidden = !text;
  m.textContent = text || "";
  m.className = `message ${kind}`;
  delete m.dataset.source;
}

export function errorText(status, body) {
  if (body && Array.isArray(body.detail)) {
    return body.detail.map((d) => d.msg || JSON.stringify(d)).join("; ");
  }
  if (body && typeof body.detail === "string") return body.detail;
  return `the server answered ${status}`;
}

export async function api(path, body, { method = "POST" } = {}) {
  let res;
  try {
    res = await fetch(path, {
      method, headers: body ? { "Content-Type": "application/json" } : {},
      body: body ? JSON.stringify(body) : undefined,
    });
  } catch (e) {
    throw Object.assign(new Error(`The server cannot be reached: is it running? (${e.message})`), { status: 0 });
  }
  let data = null;
  const text = await res.text();
  try { data = text ? JSON.parse(text) : null; } catch { data = null; }
  if (res.status === 401) showLogin();  // the server has a token: log in, then the page reloads
  if (!res.ok) {
    const prefix = res.status === 422 ? "Bad value: " : res.status >= 500 ? `Server error (${res.status}): ` : `Error ${res.status}: `;
    const err = new Error(prefix + errorText(res.status, data ?? text.slice(0, 200)));
    err.status = res.status; err.body = data;
    throw err;
  }
  return data;
}

export function markBad(err) {
  for (const el of $$(".prow input.bad, fieldset input.bad")) { el.classList.remove("bad"); el.removeAttribute("title"); }
  const items = (err?.body && Array.isArray(err.body.detail)) ? err.body.detail : [];
  for (const d of items) {
    const loc = d.loc || [];
    const name = loc[loc.length - 1];
    const el = document.querySelector(`[data-param="${name}"]`) || document.querySelector(`[data-scenario="${name}"]`);
    if (el) { el.classList.add("bad"); el.title = d.msg || ""; }  // the server's message, at the field
  }
}
