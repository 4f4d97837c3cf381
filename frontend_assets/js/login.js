/* The login form: shown when the server answers 401 (it has a token, APU_SERVO_API_TOKEN).
 *
 * POST /api/login with the token sets the login cookie (HttpOnly, so this page never reads it);
 * every request and websocket of the page then carries it, and the page reloads to start afresh.
 */
import { $ } from "./state.js";

/** Show the form (once; further 401s while it shows change nothing). */
export function showLogin() {
  const box = $("#login");
  if (!box?.hidden) return;
  box.hidden = false;
  $("#login-token").focus();
}

async function submit(ev) {
  ev.preventDefault();
  const out = $("#login-error");
  out.textContent = "";
  let res;
  try {
    res = await fetch("/api/login", {
      method: "POST", headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ token: $("#login-token").value }),
    });
  } catch (e) { out.textContent = `The server cannot be reached: ${e.message}`; return; }
  if (res.ok) { location.reload(); return; }
  let body = null;
  try { body = await res.json(); } catch { body = null; }
  const why = body && Array.isArray(body.detail) ? body.detail.map((d) => d.msg).join("; ") : `the server answered ${res.status}`;
  out.textContent = res.status === 401 ? "Wrong token." : why;
  $("#login-token").select();
}

$("#login-form")?.addEventListener("submit", submit);
