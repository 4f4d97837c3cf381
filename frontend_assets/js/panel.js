/* The parameter panel, the scenario and controller forms, the share link. */
import { $, $$, S, fmt, fromDisplay, toDisplay } from "./state.js";
import { autoRun } from "./runs.js";
import { liveParam } from "./live.js";

/** What goes to the server for a typed value: a plain number in the display unit (as a unit
 *  string), or the text as typed ("0.75mm", "1,5"): the server parses it or says why not. */
export function withUnit(value, disp, unit) {
  const v = String(value).trim();
  if (v === "" || !Number.isFinite(Number(v))) return v;
  if (!disp || disp === "1" || disp === unit) return Number(v);
  return `${v} ${disp}`;
}

/** A parameter was edited: during a live session it is applied live, otherwise the case re-runs. */
function paramEdited(name, input) {
  markChanged(); input.classList.remove("bad"); input.removeAttribute("title");
  if (S.live) {
    const r = paramRows().find((x) => x.name === name);
    const v = r.choices?.length ? input.value : input.value.trim() === "" && r.nullable ? null : withUnit(input.value, r.display_unit, r.unit);
    liveParam(name, v);
  } else autoRun();
}

/** The parameter filter: rows whose name or description matches, and only the groups with one. */
export function filterParams(text) {
  const q = text.trim().toLowerCase();
  for (const g of $$("#params .group")) {
    let any = false;
    for (const r of g.querySelectorAll(".prow")) {
      r.hidden = !!q && !(r.dataset.name.toLowerCase().includes(q) || (r.title || "").toLowerCase().includes(q));
      any ||= !r.hidden;
    }
    g.hidden = !any;
  }
}

export function paramRows() { return S.meta ? S.meta.parameters : []; }

export function presetValues(name) { return (S.meta.presets[name] || S.meta.presets.paper).values; }

export function buildPanel() {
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
      if (r.choices?.length) {
        input = document.createElement("select");
        for (const c of r.choices) { const o = document.createElement("option"); o.value = c; o.textContent = c; input.appendChild(o); }
      } else {
        input = document.createElement("input"); input.type = "text"; input.inputMode = "decimal";
        if (r.nullable) input.placeholder = "auto";
      }
      input.dataset.param = n; input.id = `p-${n}`;
      input.addEventListener("change", () => paramEdited(n, input));
      const unit = r.display_unit && r.display_unit !== "1" ? r.display_unit : "";
      row.innerHTML = `<label class="pname" for="p-${n}">${n}</label>`;
      row.appendChild(input);
      const u = document.createElement("span"); u.className = "punit"; u.textContent = unit; row.appendChild(u);
      const d = document.createElement("div"); d.className = "pdesc"; d.textContent = `${(r.description || "").split(". ")[0]}${range ? ` (${range})` : ""}`;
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
export function controllerDefs() {
  return (S.meta.controller || []).map((d) => ({ ...d, type: typeof d.default === "boolean" ? "boolean" : "number" }));
}

export function buildController() {
  const box = $("#ctrl-fields");
  box.innerHTML = "";
  for (const d of controllerDefs()) {
    const row = document.createElement("div"); row.className = "prow"; row.dataset.name = `c.${d.name}`;
    row.title = `${d.description || ""}${d.display_range ? ` allowed ${d.display_range[0]} .. ${d.display_range[1]} ${d.display_unit}` : ""}`;
    let input;
    if (d.type === "boolean") { input = document.createElement("input"); input.type = "checkbox"; input.checked = !!d.default; }
    else { input = document.createElement("input"); input.type = "text"; input.value = fmt(toDisplay(d.default, d), 4); }
    input.id = `c-${d.name}`; input.dataset.scenario = d.name; input.dataset.default = d.type === "boolean" ? String(!!d.default) : input.value;
    input.addEventListener("change", () => { input.classList.remove("bad"); input.classList.toggle("changed", ctrlValue(input) !== input.dataset.default); autoRun(); });
    row.innerHTML = `<label class="pname" for="c-${d.name}">${d.name}</label>`;
    row.appendChild(input);
    const u = document.createElement("span"); u.className = "punit"; u.textContent = d.display_unit || ""; row.appendChild(u);
    box.appendChild(row);
  }
}

function ctrlValue(el) { return el.type === "checkbox" ? String(el.checked) : el.value.trim(); }

export function controller() {
  const out = {};
  for (const d of controllerDefs()) {
    const el = document.getElementById(`c-${d.name}`);
    if (!el || ctrlValue(el) === el.dataset.default) continue;
    if (el.type === "checkbox") { out[d.name] = el.checked; continue; }
    out[d.name] = withUnit(el.value, d.display_unit, d.unit);
  }
  return out;
}

export function resetController() {
  for (const d of controllerDefs()) {
    const el = document.getElementById(`c-${d.name}`);
    if (!el) continue;
    if (el.type === "checkbox") el.checked = el.dataset.default === "true"; else el.value = el.dataset.default;
    el.classList.remove("changed", "bad");
  }
}

export function displayValueOf(r, si) {
  if (r.choices?.length) return si ?? "";
  if (si === null || si === undefined) return "";
  return fmt(toDisplay(si, r), 6);
}

export function setPreset(name) {
  $("#preset").value = name;
  $("#preset-desc").textContent = S.meta.presets[name]?.description || "";
  const vals = presetValues(name);
  for (const r of paramRows()) {
    const el = document.getElementById(`p-${r.name}`);
    if (el) { el.value = displayValueOf(r, vals[r.name]); el.classList.remove("bad"); }
  }
  markChanged();
}

export function markChanged() {
  const vals = presetValues($("#preset").value);
  for (const r of paramRows()) {
    const el = document.getElementById(`p-${r.name}`);
    if (el) el.classList.toggle("changed", el.value !== displayValueOf(r, vals[r.name]));
  }
}

export function setParam(name, displayValue) {
  const el = document.getElementById(`p-${name}`);
  if (!el) return;
  el.value = String(displayValue);
  markChanged();
}

/** The parameter overrides that differ from the preset: unit strings, or the text as typed (the
 *  server reads "0.75mm" and names the field of anything it cannot read). */
export function overrides() {
  const vals = presetValues($("#preset").value);
  const out = {};
  for (const r of paramRows()) {
    const el = document.getElementById(`p-${r.name}`);
    if (!el) continue;
    if (el.value === displayValueOf(r, vals[r.name])) continue;
    if (r.choices?.length) { out[r.name] = el.value; continue; }
    const txt = el.value.trim();
    if (txt === "" && r.nullable) continue;
    out[r.name] = withUnit(txt, r.display_unit, r.unit);
  }
  return out;
}

export function scenario() {
  const kind = $("#sc-kind").value;
  const sc = { kind, t_end: withUnit($("#sc-tend").value, "s", "s"), start: $("#sc-start").value };
  if (kind === "current_step") sc.current = withUnit($("#sc-current").value, "mA", "A");
  else sc.target = withUnit($("#sc-target").value, "deg", "rad");
  const c = kind === "angle_step" ? controller() : {};
  if (Object.keys(c).length) sc.controller = c;
  if (S.faults?.length) sc.faults = S.faults; // the faults box (lessons.js)
  return sc;
}

export function scenarioChanged() {
  const k = $("#sc-kind").value;
  $("#sc-target-row").hidden = k === "current_step";
  $("#sc-current-row").hidden = k !== "current_step";
  $("#controller").hidden = k !== "angle_step";
}

/** A note when a link was made under another model version (null when it matches or is unversioned). */
export function versionNote(q) {
  const v = q.get("v");
  if (!v) return null;
  const model = Number(v.split(".")[1]);
  const now = S.meta.versions.model_version;
  return model === now ? null : `This link was made with model version ${model}; the server runs version ${now}, so its results may differ (see the CHANGELOG).`;
}

export function applyQuery(q) {
  if (q.get("preset") && S.meta.presets[q.get("preset")]) setPreset(q.get("preset"));
  if (q.get("kind")) $("#sc-kind").value = q.get("kind");
  if (q.get("target")) $("#sc-target").value = q.get("target");
  if (q.get("current")) $("#sc-current").value = q.get("current");
  if (q.get("t_end")) $("#sc-tend").value = q.get("t_end");
  if (q.get("start")) $("#sc-start").value = q.get("start");
  for (const [k, v] of q.entries()) {
    if (k.startsWith("p.")) setParam(k.slice(2), v);
    if (k.startsWith("c.")) {
      const el = document.getElementById(`c-${k.slice(2)}`);
      if (el && el.type === "checkbox") el.checked = v === "true"; else if (el) el.value = v;
      if (el) el.classList.toggle("changed", ctrlValue(el) !== el.dataset.default);
    }
  }
  scenarioChanged();
  return [...q.keys()].length > 0;
}

/** The live run's parameters in SI: the preset's values with the typed overrides read back. */
export function paramsSI(overridesDisplay) {
  const out = { ...presetValues($("#preset").value) };
  for (const r of paramRows()) {
    const el = document.getElementById(`p-${r.name}`);
    const v = el ? Number(el.value) : Number.NaN;  // a unit string keeps the preset's (display only)
    if (el && r.name in overridesDisplay && !(r.choices?.length) && Number.isFinite(v)) out[r.name] = fromDisplay(v, r);
  }
  return out;
}

export function setScenario(kind, value, tEnd) {
  $("#sc-kind").value = kind;
  if (kind === "current_step") $("#sc-current").value = String(value); else $("#sc-target").value = String(value);
  $("#sc-tend").value = String(tEnd);
  scenarioChanged();
}
