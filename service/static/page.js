// The page of `segsim serve`: one static page routed by its URL's hash, drawn from the
// API's own JSON (no build step, no network beyond this service):
//   #/              the cases and sweeps, with their states
//   #/new           a new case: a shipped case and the fields set on it (POST /cases)
//   #/new-sweep     a new sweep: a base, fields set, axes of values (POST /sweeps)
//   #/cases/{id}    a case: progress, cancel/resume, its metrics drawn as they come
//   #/sweeps/{id}   a sweep: its table of cases (sortable), a metric against an axis
"use strict";

const TOKEN_KEY = "segsim.token";
const $ = sel => document.querySelector(sel);

function esc(s) {
  return String(s ?? "").replace(/[&<>"']/g, c => ({"&": "&amp;", "<": "&lt;", ">": "&gt;",
    '"': "&quot;", "'": "&#39;"}[c]));
}
function num(v, digits = 3) {
  if (v == null || !Number.isFinite(v)) return "–";
  const a = Math.abs(v);
  return a !== 0 && (a >= 1e5 || a < 1e-3) ? v.toExponential(digits - 1)
                                           : Number(v.toPrecision(digits)).toString();
}

// ---------------------------------------------------------------- the API, with its token
// A 401 asks for the token once (concurrent calls wait for the same answer), keeps it for
// this tab (sessionStorage: gone when the tab closes), and the call is made again.
let asking = null;
function askToken(again) {
  if (!asking) {
    asking = new Promise(resolve => {
      const box = $("#token");
      $("#token-why").textContent = again ? "The service refused that token; try again."
                                          : "This service needs its token (SEGSIM_API_TOKEN).";
      box.hidden = false;
      $("#token-input").value = "";
      $("#token-input").focus();
      $("#token-form").onsubmit = ev => {
        ev.preventDefault();
        sessionStorage.setItem(TOKEN_KEY, $("#token-input").value.trim());
        box.hidden = true;
        asking = null;
        resolve();
      };
    });
  }
  return asking;
}

async function api(path, {method = "GET", json} = {}) {
  for (;;) {
    const headers = {};
    const token = sessionStorage.getItem(TOKEN_KEY);
    if (token) headers.Authorization = `Bearer ${token}`;
    if (json !== undefined) headers["Content-Type"] = "application/json";
    const r = await fetch(path, {method, headers,
                                 body: json === undefined ? undefined : JSON.stringify(json)});
    if (r.status === 401) {
      await askToken(Boolean(token));
      continue;
    }
    let body = null;
    try { body = await r.json(); } catch { /* a body that is not JSON */ }
    return {status: r.status, ok: r.ok, body};
  }
}
// A link to a file the browser fetches itself (a zip, a PNG): with a token it cannot
// send the header, so the file is fetched here and handed over as a blob.
async function openWithToken(ev) {
  if (!sessionStorage.getItem(TOKEN_KEY)) return;   // no token: the plain link works
  ev.preventDefault();
  const a = ev.currentTarget;
  const r = await fetch(a.href, {headers: {Authorization:
                                           `Bearer ${sessionStorage.getItem(TOKEN_KEY)}`}});
  const url = URL.createObjectURL(await r.blob());
  const out = document.createElement("a");
  out.href = url;
  out.download = a.getAttribute("download") || "";
  out.target = "_blank";
  out.click();
}

let schemaCache = null;
async function openapi() {
  if (!schemaCache) schemaCache = (await api("/openapi.json")).body;
  return schemaCache;
}

// ---------------------------------------------------------------- routing and refreshing
let timer = null, generation = 0;
function every(ms, fn) {   // the current view's refresh; a new view stops the old one's
  const mine = generation;
  const tick = async () => {
    if (mine !== generation) return;
    try { await fn(); } catch (e) { console.error(e); }
    if (mine === generation) timer = setTimeout(tick, ms);
  };
  tick();
}
function route() {
  generation += 1;
  clearTimeout(timer);
  const h = location.hash.replace(/^#/, "") || "/";
  const view = $("#view");
  let m;
  document.querySelectorAll("nav a").forEach(a =>
    a.classList.toggle("here", a.getAttribute("href") === `#${h}`));
  if (h === "/new") return caseForm(view);
  if (h === "/new-sweep") return sweepForm(view);
  if ((m = h.match(/^\/cases\/([0-9a-f]{16})$/))) return caseView(view, m[1]);
  if ((m = h.match(/^\/sweeps\/([0-9a-f]{16})$/))) return sweepView(view, m[1]);
  return home(view);
}
window.addEventListener("hashchange", route);

async function health() {
  try {
    const h = (await api("/health")).body;
    $("#health").textContent =
      `scheduler ${h.scheduler} (${h.scheduler_reachable ? "reachable" : "unreachable"}), ` +
      `${h.workers} worker(s), ${h.mpi_slots} MPI slot(s), ` +
      `${(h.free_disk_bytes / 1e9).toFixed(1)} GB free`;
  } catch (e) {
    $("#health").textContent = `cannot reach the service: ${e}`;
  }
}

// ---------------------------------------------------------------- shared pieces
function stateBadge(s) { return `<span class="state ${esc(s)}">${esc(s)}</span>`; }
function bar(f) {
  return `<span class="bar"><span style="width:${(100 * Math.min(1, f)).toFixed(0)}%"></span></span>`;
}
function progressText(c, full) {
  const p = c.progress;
  if (p && c.state === "settling" && p.time_s != null) {   // the bed, before the run
    const eta = p.eta_s == null ? "" : `, ETA ${Math.round(p.eta_s)} s`;
    return bar(p.time_s / p.target_time_s) +
           `bed settle ${p.time_s.toFixed(2)} / ${p.target_time_s.toFixed(2)} s${eta}`;
  }
  if (!p || p.t_over_T == null) return "";
  const eta = p.eta_s == null ? "" : `, ETA ${Math.round(p.eta_s)} s`;
  const rate = full && p.steps_per_s != null ? `, ${num(p.steps_per_s)} steps/s` : "";
  return bar(p.t_over_T / p.target_t_over_T) +
         `t/T ${p.t_over_T.toFixed(2)} / ${p.target_t_over_T.toFixed(2)}${rate}${eta}`;
}
function thumbs(f) {
  const names = Object.keys(f || {}).filter(n => n === "segregation" ||
    n === "distribution_change" || n.startsWith("sweep_"));
  return names.map(n => `<a href="${esc(f[n])}" class="file"><img class="thumb" alt="${esc(n)}" ` +
                        `src="${esc(f[n])}"></a>`).join("");
}
function table(rows, head, cells) {
  if (!rows.length) return '<span class="none">none yet</span>';
  return `<table><tr>${head.map(h => `<th>${h}</th>`).join("")}</tr>` +
    rows.map(r => `<tr>${cells(r).map(c => `<td>${c}</td>`).join("")}</tr>`).join("") +
    "</table>";
}
// With a token, an <img> cannot send it either: each figure is fetched once with it and
// shown from a blob (kept, so that a refresh of the list does not fetch it again).
const blobs = new Map();
// Set an element's HTML only when it changed: a refresh then neither reloads the figures
// nor loses what was being looked at.
function setHTML(el, html) {
  if (el.dataset.html === html) return false;
  el.dataset.html = html;
  el.innerHTML = html;
  wireFileLinks(el);
  return true;
}
function wireFileLinks(root) {
  root.querySelectorAll("a.file").forEach(a => a.addEventListener("click", openWithToken));
  const token = sessionStorage.getItem(TOKEN_KEY);
  if (!token) return;
  root.querySelectorAll("img.thumb").forEach(img => {
    const src = img.getAttribute("src");
    if (src.startsWith("blob:")) return;
    img.removeAttribute("src");
    if (!blobs.has(src)) {
      blobs.set(src, fetch(src, {headers: {Authorization: `Bearer ${token}`}})
        .then(r => (r.ok ? r.blob() : null)).then(b => (b ? URL.createObjectURL(b) : ""))
        .catch(() => ""));
    }
    blobs.get(src).then(url => { if (url) img.src = url; });
  });
}

// ---------------------------------------------------------------- #/ : the lists
function home(view) {
  view.innerHTML = `<h2>Cases</h2><div id="cases"><span class="none">loading…</span></div>
    <h2>Sweeps</h2><div id="sweeps"><span class="none">loading…</span></div>
    <p class="sub">This list refreshes every 3 s.</p>`;
  every(3000, async () => {
    health();
    const [cases, sweeps] = await Promise.all([api("/cases?order=newest"),
                                               api("/sweeps?order=newest")]);
    if (!$("#cases")) return;
    setHTML($("#cases"), table(cases.body || [],
      ["id", "case", "state", "progress", "figures"],
      c => [`<a href="#/cases/${esc(c.id)}"><code>${esc(c.id)}</code></a>`, esc(c.name),
            stateBadge(c.state) + (c.reason ? `<br><small>${esc(c.reason)}</small>` : ""),
            progressText(c, false), thumbs(c.figures)]));
    setHTML($("#sweeps"), table(sweeps.body || [],
      ["id", "sweep", "state", "cases", "figures"],
      s => [`<a href="#/sweeps/${esc(s.id)}"><code>${esc(s.id)}</code></a>`, esc(s.name),
            stateBadge(s.state),
            s.cases.map(c => `<span class="${esc(c.state)}">${esc(c.state)}</span>`).join(", "),
            thumbs(s.figures)]));
  });
}

// ---------------------------------------------------------------- the schema, as fields
// The case schema the service publishes (/openapi.json's CaseSpec and its sections, with
// this service's limits and each number's units as x-units) walked into form fields.
function deref(schema, comps) {
  // a field's own schema: its $ref followed, the "or null" of an optional one set aside
  let s = schema, nullable = false;
  if (s.anyOf) {
    const rest = s.anyOf.filter(a => a.type !== "null");
    nullable = rest.length < s.anyOf.length;
    s = {...(rest.length === 1 ? rest[0] : {anyOf: rest}), ...schema, anyOf: undefined};
    if (rest.length === 1 && rest[0].$ref) s.$ref = rest[0].$ref;
  }
  if (s.$ref) {
    const name = s.$ref.split("/").pop();
    s = {...comps[name], ...s, $ref: undefined, component: name,
         type: comps[name].type || "object"};
  }
  return {s, nullable};
}
function bounds(s) {
  const b = v => (Math.abs(v) >= 1e5 ? v.toExponential().replace("+", "") : String(v));
  const parts = [];
  if (s.exclusiveMinimum != null) parts.push(`> ${b(s.exclusiveMinimum)}`);
  if (s.minimum != null) parts.push(`≥ ${b(s.minimum)}`);
  if (s.exclusiveMaximum != null) parts.push(`< ${b(s.exclusiveMaximum)}`);
  if (s.maximum != null) parts.push(`≤ ${b(s.maximum)}`);
  return parts.join(", ");
}
function getPath(obj, path) {   // "species[1].count" in the case's JSON
  let o = obj;
  for (const part of path.split(".")) {
    const m = part.match(/^([^[]+)(?:\[(\d+)\])?$/);
    o = o?.[m[1]];
    if (m[2] != null) o = o?.[Number(m[2])];
  }
  return o;
}
function shown(v) {
  if (v === undefined || v === null) return "";
  return typeof v === "object" ? JSON.stringify(v) : String(v);
}

// One field's row: name, input (the base case's value), units, description and bounds,
// and a place for the service's message about it.
function fieldRow(path, schema, comps, base) {
  const {s, nullable} = deref(schema, comps);
  const value = getPath(base, path);
  const dflt = s.default;
  const row = document.createElement("div");
  row.className = "field";
  row.dataset.field = path;
  let input;
  const type = s.const !== undefined ? "const" : s.enum ? "enum" : s.type;
  if (type === "boolean") {
    input = document.createElement("select");
    input.innerHTML = (nullable || dflt === undefined ? '<option value=""></option>' : "") +
      '<option value="true">true</option><option value="false">false</option>';
    input.value = shown(value ?? dflt);
  } else if (type === "enum" || type === "const") {
    input = document.createElement("select");
    const options = type === "const" ? [s.const] : s.enum;
    input.innerHTML = (nullable ? '<option value=""></option>' : "") +
      options.map(o => `<option>${esc(o)}</option>`).join("");
    input.value = shown(value ?? dflt ?? options[0]);
  } else {
    input = document.createElement("input");
    input.type = "text";
    input.value = shown(value);
    if (dflt !== undefined && dflt !== null) {
      input.placeholder = `default ${typeof dflt === "number" ? Number(dflt.toPrecision(6))
                                                              : shown(dflt)}`;
    }
    else if (nullable) input.placeholder = "none";
  }
  input.name = path;
  input.dataset.kind = type === "integer" || type === "number" ? "number"
    : type === "boolean" ? "boolean" : type === "array" ? "json" : "text";
  input.dataset.initial = input.value;
  input.dataset.nullable = nullable ? "1" : "";
  const units = s["x-units"];
  const unitText = units == null ? "" : units === "1" ? "–" : units;
  const desc = s.description || "";
  const b = bounds(s);
  const idOf = `f-${path.replace(/[^A-Za-z0-9]/g, "_")}`;
  input.id = idOf;
  row.innerHTML = `<label for="${idOf}"><code>${esc(path)}</code></label>` +
    `<span class="input"></span><span class="units" title="${units === "1" ?
      "dimensionless" : "units"}">${esc(unitText)}</span>` +
    `<span class="desc">${esc(desc)}${b ? ` <span class="bounds">(${esc(b)})</span>` : ""}` +
    `</span><span class="err" role="alert"></span>`;
  row.querySelector(".input").appendChild(input);
  return row;
}

function sectionBox(path, title, description) {
  const box = document.createElement("fieldset");
  box.dataset.field = path;
  box.innerHTML = `<legend>${esc(title)}</legend>` +
    // a section's docstring: its first paragraph, without reST's ``quotes``
    (description ? `<p class="desc">${esc(description.split("\n\n")[0]
      .replace(/\s+/g, " ").replace(/``/g, ""))}</p>` : "") +
    '<div class="err" role="alert"></div>';
  return box;
}

// The fields of an object schema, each section in a box of its own.
function fieldsOf(parent, prefix, schema, comps, base) {
  for (const [name, prop] of Object.entries(schema.properties || {})) {
    const path = prefix ? `${prefix}.${name}` : name;
    const {s} = deref(prop, comps);
    if (s.type === "object" && s.properties) {
      const box = sectionBox(path, path, s.description);
      fieldsOf(box, path, s, comps, base);
      parent.appendChild(box);
    } else if (s.type === "array" && s.items && deref(s.items, comps).s.properties) {
      // an array of tables (species): one box per entry the base case has
      const box = sectionBox(path, path, deref(s.items, comps).s.description);
      (getPath(base, path) || []).forEach((_, i) => {
        const entry = sectionBox(`${path}[${i}]`, `${path}[${i}]`, "");
        fieldsOf(entry, `${path}[${i}]`, deref(s.items, comps).s, comps, base);
        box.appendChild(entry);
      });
      parent.appendChild(box);
    } else {
      parent.appendChild(fieldRow(path, prop, comps, base));
    }
  }
}

// What the form sets: each field whose value differs from the base case's, typed as the
// schema says. A value that does not read as its type goes as typed, and the service's
// 422 says what is wrong with it (the page does not judge what the schema judges).
function changedFields(form) {
  const set = {};
  form.querySelectorAll("[data-initial]").forEach(input => {
    const text = input.value.trim();
    if (text === input.dataset.initial.trim()) return;
    if (text === "") { set[input.name] = null; return; }   // cleared: takes its default
    const kind = input.dataset.kind;
    if (kind === "number") set[input.name] = text !== "" && Number.isFinite(Number(text))
      ? Number(text) : text;
    else if (kind === "boolean") set[input.name] = text === "true";
    else if (kind === "json") {
      try { set[input.name] = JSON.parse(text); } catch { set[input.name] = text; }
    } else set[input.name] = text;
  });
  return set;
}

// A 422's messages, each beside its field: the body names fields by dotted path
// (["body", "species[0].diameter"], a set key as "set.drive.u0"); one no field of the
// form has goes to the nearest enclosing box, else to the top of the form.
function showErrors(form, detail, strip) {
  form.querySelectorAll(".err").forEach(e => { e.textContent = ""; });
  form.querySelectorAll(".invalid").forEach(e => e.classList.remove("invalid"));
  const top = form.querySelector(".form-errors");
  const messages = Array.isArray(detail) ? detail
    : [{loc: ["body"], msg: typeof detail === "string" ? detail : JSON.stringify(detail)}];
  let first = null;
  for (const d of messages) {
    let path = (d.loc || []).slice(d.loc?.[0] === "body" ? 1 : 0).join(".");
    for (const p of strip) path = path.startsWith(p) ? path.slice(p.length) : path;
    let target = null, key = path;
    while (key && !target) {
      target = [...form.querySelectorAll("[data-field]")].find(e => e.dataset.field === key);
      const cut = Math.max(key.lastIndexOf("."), key.lastIndexOf("["));
      key = cut > 0 ? key.slice(0, cut) : "";
    }
    const slot = target ? target.querySelector(":scope > .err") : top;
    const where = target && target.dataset.field === path ? "" : path ? `${path}: ` : "";
    slot.textContent = (slot.textContent ? `${slot.textContent}; ` : "") + where + d.msg;
    if (target) target.classList.add("invalid");
    first = first || target || top;
  }
  first?.scrollIntoView({block: "center"});
}

// The form's submit: POST its body to `path` (/cases or /sweeps); an accepted job (202, or
// 200: the same job was submitted before) opens its view, a refusal shows its messages by
// their fields (showErrors; `errors` turns the answer's detail into its messages).
function submitTo(form, path, body, result, errors) {
  form.onsubmit = async ev => {
    ev.preventDefault();
    result.textContent = "submitting…";
    const r = await api(path, {method: "POST", json: body()});
    if (r.status === 202 || r.status === 200) {
      location.hash = `#${path}/${r.body.id}`;
      return;
    }
    result.textContent = `refused (${r.status})`;
    errors(r.body?.detail ?? r.body);
  };
}

// ---------------------------------------------------------------- #/new : a new case
async function caseForm(view) {
  view.innerHTML = `<h2>New case</h2>
    <p class="sub">A shipped case with the fields you change set on it (the body
    <code>{"base": ..., "set": {...}}</code> of <code>POST /cases</code>). Each field shows the
    base case's value; an empty one takes the schema's default.</p>
    <form id="case-form" novalidate>
      <div class="field" data-field="base"><label for="base"><code>base</code></label>
        <span class="input"><select id="base" name="base-case"></select></span><span></span>
        <span class="desc" id="base-desc"></span><span class="err" role="alert"></span></div>
      <div class="form-errors err" role="alert"></div>
      <div id="case-fields"><span class="none">loading the schema…</span></div>
      <details><summary>the request this sends</summary><pre id="case-body"></pre></details>
      <p><button type="submit">Submit the case</button> <span id="case-result"></span></p>
    </form>`;
  const spec = await openapi();
  const comps = spec.components.schemas;
  const names = comps.CaseFromBase.properties.base.anyOf[0].enum;
  const select = $("#base");
  select.innerHTML = names.map(n => `<option>${esc(n)}</option>`).join("");
  select.value = names.includes("oscillating_pipe") ? "oscillating_pipe" : names[0];
  const form = $("#case-form");
  const body = () => ({base: select.value, set: changedFields(form)});
  async function load() {
    const shipped = (await api(`/shipped/${encodeURIComponent(select.value)}`)).body;
    $("#base-desc").textContent = shipped.description;
    const fields = $("#case-fields");
    fields.innerHTML = "";
    fieldsOf(fields, "", comps.CaseSpec, comps, shipped.case);
    $("#case-body").textContent = JSON.stringify(body(), null, 1);
  }
  select.onchange = () => load().catch(e => { $("#case-result").textContent = String(e); });
  form.oninput = () => { $("#case-body").textContent = JSON.stringify(body(), null, 1); };
  submitTo(form, "/cases", body, $("#case-result"),
           detail => showErrors(form, detail, ["set."]));
  await load();
}

// ---------------------------------------------------------------- #/new-sweep
function parseValue(text) {   // "0.3" -> 0.3, "true" -> true, "k-epsilon" -> "k-epsilon"
  const t = text.trim();
  try { return JSON.parse(t); } catch { return t; }
}

// A sweep's 422 names a case field (drive.u0) when a value set on its cases is wrong,
// and the sweep file's own fields inside a "sweep" message ("axis[0].values: ..."): each
// is put where the form asks for it, the axis whose field it is or the set box.
function sweepErrors(detail, sent) {
  if (!Array.isArray(detail)) return detail;
  return detail.map(d => {
    let path = (d.loc || []).slice(1).join("."), msg = d.msg;
    const inner = path === "sweep" && msg.match(/^([A-Za-z_][\w.[\]*]*): ([\s\S]*)$/);
    if (inner) [path, msg] = [inner[1], inner[2]];
    const i = sent.axis.findIndex(a => a.field === path);
    if (i >= 0) {
      return {...d, loc: ["body", `axis[${i}].${msg.startsWith("unknown field") ? "field"
                                                                                : "values"}`],
              msg: `${path}: ${msg}`};
    }
    if (sent.set && path in sent.set) return {...d, loc: ["body", "set"], msg: `${path}: ${msg}`};
    return {...d, loc: ["body", path], msg};
  });
}

async function sweepForm(view) {
  view.innerHTML = `<h2>New sweep</h2>
    <p class="sub">A base case, fields set on every case, and one axis per swept field with
    its values: the cases are every combination (the body of <code>POST /sweeps</code>,
    docs/sweeps.md).</p>
    <form id="sweep-form" novalidate>
      <div class="form-errors err" role="alert"></div>
      <fieldset data-field="sweep"><legend>sweep</legend><div class="err" role="alert"></div>
        <div class="field" data-field="sweep.name"><label for="sweep-name"><code>sweep.name
          </code></label><span class="input"><input id="sweep-name" value="my-sweep"></span>
          <span></span><span class="desc">the sweep's name</span>
          <span class="err" role="alert"></span></div>
        <div class="field" data-field="sweep.base"><label for="sweep-base"><code>sweep.base
          </code></label><span class="input"><select id="sweep-base"></select></span><span>
          </span><span class="desc">the shipped case every case starts from</span>
          <span class="err" role="alert"></span></div>
      </fieldset>
      <fieldset data-field="set"><legend>set</legend>
        <p class="desc">fields set on every case, one <code>field = value</code> a line
        (as <code>segsim run --set</code>)</p>
        <textarea id="sweep-set" rows="5" cols="60"></textarea>
        <div class="err" role="alert"></div></fieldset>
      <fieldset data-field="axis"><legend>axes</legend>
        <div class="err" role="alert"></div>
        <div id="axes"></div><button type="button" id="add-axis">add an axis</button>
      </fieldset>
      <datalist id="case-fields-list"></datalist>
      <details><summary>the request this sends</summary><pre id="sweep-body"></pre></details>
      <p><button type="submit">Submit the sweep</button> <span id="sweep-result"></span></p>
    </form>`;
  const spec = await openapi();
  const comps = spec.components.schemas;
  const names = comps.SweepSection.properties.base.enum;
  $("#sweep-base").innerHTML = names.map(n => `<option>${esc(n)}</option>`).join("");
  $("#sweep-base").value = names.includes("oscillating_pipe") ? "oscillating_pipe" : names[0];
  // the dotted fields the schema has, offered as the axes' fields
  const dotted = [];
  (function walk(schema, prefix) {
    for (const [name, prop] of Object.entries(schema.properties || {})) {
      const {s} = deref(prop, comps);
      const path = prefix ? `${prefix}.${name}` : name;
      if (s.type === "object" && s.properties) walk(s, path);
      else if (s.type === "array" && s.items?.$ref) walk(deref(s.items, comps).s, `${path}[*]`);
      else dotted.push(path);
    }
  })(comps.CaseSpec, "");
  dotted.push("mix.large_fraction");
  $("#case-fields-list").innerHTML = dotted.map(d => `<option value="${esc(d)}">`).join("");
  const axes = $("#axes");
  function addAxis(field = "", values = "") {
    const i = axes.children.length;
    const row = document.createElement("div");
    row.className = "axis";
    row.dataset.field = `axis[${i}]`;
    row.innerHTML = `<div class="field" data-field="axis[${i}].field">
        <label><code>axis[${i}].field</code></label><span class="input">
        <input class="axis-field" list="case-fields-list" value="${esc(field)}"
               placeholder="drive.u0"></span><span></span><span class="desc">a dotted case field
        </span><span class="err" role="alert"></span></div>
      <div class="field" data-field="axis[${i}].values">
        <label><code>axis[${i}].values</code></label><span class="input">
        <input class="axis-values" value="${esc(values)}" placeholder="0.3, 0.6"></span>
        <span></span><span class="desc">comma-separated</span>
        <span class="err" role="alert"></span></div><div class="err" role="alert"></div>`;
    axes.appendChild(row);
  }
  addAxis("drive.u0", "0.3, 0.6");
  $("#add-axis").onclick = () => addAxis();
  const form = $("#sweep-form");
  function body() {
    const set = {};
    for (const line of $("#sweep-set").value.split("\n")) {
      if (!line.trim()) continue;
      const at = line.indexOf("=");
      if (at < 0) set[line.trim()] = "";   // the service names it
      else set[line.slice(0, at).trim()] = parseValue(line.slice(at + 1));
    }
    const axis = [...axes.children].map(row => ({
      field: row.querySelector(".axis-field").value.trim(),
      values: row.querySelector(".axis-values").value.split(",").filter(v => v.trim())
        .map(parseValue)})).filter(a => a.field || a.values.length);
    const out = {sweep: {name: $("#sweep-name").value.trim(), base: $("#sweep-base").value},
                 axis};
    if (Object.keys(set).length) out.set = set;
    return out;
  }
  const show = () => { $("#sweep-body").textContent = JSON.stringify(body(), null, 1); };
  form.oninput = show;
  show();
  submitTo(form, "/sweeps", body, $("#sweep-result"),
           detail => showErrors(form, sweepErrors(detail, body()), []));
}

// ---------------------------------------------------------------- #/cases/{id}
const ACTIVE = ["queued", "settling", "running"];
const RESUMABLE = ["interrupted", "cancelled", "failed"];

// The metrics JSON (GET /cases/{id}/metrics): coords and variables, each with dims,
// units, long_name and data (nested lists, null for NaN) along time first.
function unitsOf(a) { return a.units && a.units !== "1" ? ` (${a.units})` : ""; }
function column(data, j) { return data.map(row => (row == null ? null : row[j])); }

function drawMetrics(box, m, at) {
  const c = m.coords, v = m.variables;
  const tt = c.t_over_T ? c.t_over_T.data : c.time.data;
  const tLabel = c.t_over_T ? "t/T" : "t (s)";
  const species = c.species ? c.species.data : [];
  const plots = [];
  const used = new Set();
  const timeSeries = (name, title) => {
    const a = v[name];
    if (!a) return;
    used.add(name);
    const series = a.dims.length === 1 ? [{name, x: tt, y: a.data}]
      : a.dims[1] === "species" && a.dims.length === 2
        ? species.map((s, j) => ({name: s, x: tt, y: column(a.data, j)})) : null;
    if (!series) return;
    plots.push(linePlot({title: title || a.long_name || name, xlabel: tLabel,
                         ylabel: name + unitsOf(a), series}));
  };
  timeSeries("segregation_index", "segregation index");
  timeSeries("mean_height", "mean height of each species");
  timeSeries("visible_fraction", "share of each species in the top view");
  // the vertical distributions at t = 0 and at the chosen time, and their change, over
  // the bands up to just above the highest grain (the bed fills the pipe's bottom only)
  const n = tt.length, k = Math.min(at ?? n - 1, n - 1);
  if (v.distribution && c.band && n) {
    used.add("distribution");
    used.add("distribution_change");
    const share = v.distribution.data;
    let top = 0;
    share[0].concat(share[k]).forEach(row => row.forEach((p, b) => { if (p > 0) top = Math.max(top, b); }));
    const upTo = a => a.slice(0, top + 2);
    const band = upTo(c.band.data);
    plots.push(linePlot({title: `vertical distribution, t = 0 (dashed) and t/T = ${num(tt[k])}`,
      xlabel: "share of the species' grains (%)", ylabel: `height${unitsOf(c.band)}`,
      series: species.flatMap((s, j) => [
        {name: `${s}, t/T ${num(tt[k])}`, x: upTo(share[k][j]), y: band, colour: COLOURS[j]},
        {name: `${s}, t = 0`, x: upTo(share[0][j]), y: band, dash: true,
         colour: COLOURS[j]}])}));
    if (v.distribution_change) {
      plots.push(linePlot({title: `change of the distribution since t = 0, at t/T ${num(tt[k])}`,
        xlabel: "percentage points", ylabel: `height${unitsOf(c.band)}`,
        series: species.map((s, j) => ({name: s, x: upTo(v.distribution_change.data[k][j]),
                                        y: band}))}));
    }
  }
  // every other variable, generically: a time series (per species if so), or a profile
  // along its other coordinate at the chosen time
  const rest = [];
  for (const [name, a] of Object.entries(v)) {
    if (used.has(name)) continue;
    const dims = a.dims.slice(1), title = a.long_name || name;
    let series = null, xlabel = tLabel;
    if (dims.length === 0) series = [{name, x: tt, y: a.data}];
    else if (dims.length === 1 && dims[0] === "species") {
      series = species.map((s, j) => ({name: s, x: tt, y: column(a.data, j)}));
    } else if (dims.length === 1 && c[dims[0]] && n) {
      xlabel = `${dims[0]}${unitsOf(c[dims[0]])}, at t/T ${num(tt[k])}`;
      series = [{name, x: c[dims[0]].data, y: a.data[k]}];
    } else if (dims.length === 2 && dims[0] === "species" && c[dims[1]] && n) {
      xlabel = `${dims[1]}${unitsOf(c[dims[1]])}, at t/T ${num(tt[k])}`;
      series = species.map((s, j) => ({name: s, x: c[dims[1]].data, y: a.data[k][j]}));
    }
    if (series) {
      rest.push(linePlot({title: title.length > 60 ? `${name}: ${title.slice(0, 57)}…`
                                                   : title,
                          xlabel, ylabel: name + unitsOf(a), series}));
    }
  }
  box.querySelector("#plots").replaceChildren(...plots);
  box.querySelector("#more-plots").replaceChildren(...rest);
  box.querySelector("#more-title").hidden = !rest.length;
}

function caseView(view, id) {
  view.innerHTML = `<h2>Case <code>${esc(id)}</code> <span id="c-name"></span></h2>
    <div id="c-head"></div>
    <p><button id="c-cancel" type="button">Cancel</button>
       <button id="c-resume" type="button">Resume</button> <span id="c-action"></span></p>
    <div id="c-links"></div>
    <h3>Metrics</h3>
    <p id="c-time" hidden>distributions at <input type="range" id="c-at" min="0" value="0">
       <span id="c-at-label"></span></p>
    <div id="c-metrics-note" class="none">no metrics yet</div>
    <div id="plots" class="plots"></div>
    <h3 id="more-title" hidden>The other quantities in the store</h3>
    <div id="more-plots" class="plots"></div>
    <h3>Figures</h3><div id="c-figures"><span class="none">none yet</span></div>`;
  let metrics = null, metricsState = null, at = null;
  const act = async (method, path) => {
    $("#c-action").textContent = "…";
    const r = await api(path, {method});
    $("#c-action").textContent = r.ok ? "" : `refused (${r.status}): ${r.body?.detail ?? ""}`;
    refresh();
  };
  $("#c-cancel").onclick = () => act("DELETE", `/cases/${id}`);
  $("#c-resume").onclick = () => act("POST", `/cases/${id}/resume`);
  $("#c-at").oninput = () => {
    at = Number($("#c-at").value);
    if (metrics) draw();
  };
  function draw() {
    const tt = metrics.coords.t_over_T?.data || metrics.coords.time.data;
    const slider = $("#c-at");
    slider.max = Math.max(0, tt.length - 1);
    if (at == null || at > tt.length - 1) slider.value = tt.length - 1;
    $("#c-at-label").textContent = `t/T = ${num(tt[Number(slider.value)])}`;
    $("#c-time").hidden = tt.length < 2;
    $("#c-metrics-note").textContent = `${tt.length} output time(s)`;
    drawMetrics(view, metrics, at);
  }
  async function refresh() {
    const r = await api(`/cases/${id}`);
    if (!$("#c-head")) return;
    if (!r.ok) { $("#c-head").textContent = `${r.status}: ${r.body?.detail ?? ""}`; return; }
    const c = r.body;
    $("#c-name").textContent = c.name || "";
    $("#c-head").innerHTML = `<p>${stateBadge(c.state)} ${c.reason ? esc(c.reason) : ""}</p>
      <p class="progress">${progressText(c, true) ||
        (c.state === "queued" ? "waiting for MPI slots" : "")}</p>
      <table class="facts"><tr><th>ranks</th><td>${esc(c.ranks)}</td><th>host</th>
        <td>${esc(c.host)}</td><th>submitted</th><td>${esc(c.submitted)}</td>
        <th>updated</th><td>${esc(c.updated)}</td><th>wall time</th>
        <td>${c.wall_s == null ? "" : `${num(c.wall_s)} s`}</td></tr></table>`;
    $("#c-cancel").disabled = !ACTIVE.includes(c.state);
    $("#c-resume").disabled = !RESUMABLE.includes(c.state);
    setHTML($("#c-links"), "files: " + (Object.entries(c.links).filter(([k]) => k !== "self")
      .map(([k, u]) => `<a class="file" href="${esc(u)}"${k.endsWith(".zip") ? " download" : ""}>${esc(k)}</a>`)
      .join(" · ") || "none yet"));
    setHTML($("#c-figures"), Object.entries(c.figures).map(([n, u]) =>
      `<a class="file" href="${esc(u)}"><img class="thumb" alt="${esc(n)}" title="${esc(n)}"
         src="${esc(u)}"></a>`).join("") || '<span class="none">none yet</span>');
    // the metrics again while it runs; once it has ended, once more and no more
    if (c.links.metrics && (ACTIVE.includes(c.state) || metricsState !== c.state)) {
      const m = await api(c.links.metrics);
      if (m.ok) { metrics = m.body; metricsState = c.state; draw(); }
    }
  }
  every(1500, async () => { health(); await refresh(); });
}

// ---------------------------------------------------------------- #/sweeps/{id}
function flat(data, depth) {   // nested lists over the sweep's dims, in row-major order
  return depth === 0 ? [data] : data.flatMap(d => flat(d, depth - 1));
}

function sweepView(view, id) {
  view.innerHTML = `<h2>Sweep <code>${esc(id)}</code> <span id="s-name"></span></h2>
    <div id="s-head"></div>
    <p><button id="s-cancel" type="button">Cancel</button>
       <button id="s-resume" type="button">Resume</button> <span id="s-action"></span></p>
    <h3>Cases</h3><p class="sub">click a column's header to sort by it</p>
    <div id="s-table" class="scroll"><span class="none">no table yet</span></div>
    <h3>A metric against an axis</h3>
    <p>plot <select id="s-metric"></select> against <select id="s-axis"></select>
       <span class="sub">(a line for each value of the other axes)</span></p>
    <div id="s-plot" class="plots"></div>
    <h3>Figures</h3><div id="s-figures"><span class="none">none yet</span></div>`;
  let sort = {key: null, dir: 1}, rows = [], columns = [], axes = [], ended = null;
  const act = async (method, path) => {
    const r = await api(path, {method});
    $("#s-action").textContent = r.ok ? "" : `refused (${r.status}): ${r.body?.detail ?? ""}`;
    refresh();
  };
  $("#s-cancel").onclick = () => act("DELETE", `/sweeps/${id}`);
  $("#s-resume").onclick = () => act("POST", `/sweeps/${id}/resume`);
  $("#s-metric").onchange = $("#s-axis").onchange = () => plot();

  function renderTable() {
    const sorted = [...rows];
    if (sort.key) {
      sorted.sort((a, b) => {
        const x = a[sort.key], y = b[sort.key];
        if (x == null || y == null) return (x == null) - (y == null);   // blanks last
        return (typeof x === "number" && typeof y === "number" ? x - y
                : String(x).localeCompare(String(y))) * sort.dir;
      });
    }
    const head = columns.map(col => `<th data-key="${esc(col.key)}" title="${esc(col.title)}"
      class="sortable${sort.key === col.key ? (sort.dir > 0 ? " asc" : " desc") : ""}">${
      esc(col.label)}</th>`).join("");
    $("#s-table").innerHTML = `<table id="sweep-table" class="wide"><thead><tr>${head}</tr></thead><tbody>${
      sorted.map(r => `<tr>${columns.map(col => `<td>${col.cell(r)}</td>`).join("")}</tr>`)
        .join("")}</tbody></table>`;
    $("#s-table").querySelectorAll("th").forEach(th => th.addEventListener("click", () => {
      sort = {key: th.dataset.key, dir: sort.key === th.dataset.key ? -sort.dir : 1};
      renderTable();
    }));
  }

  function plot() {
    const metric = $("#s-metric").value, x = $("#s-axis").value;
    if (!metric || !x) { $("#s-plot").replaceChildren(); return; }
    const others = axes.filter(a => a !== x && a !== "point");
    const lines = new Map();
    for (const r of rows) {
      const label = others.map(a => `${a} = ${r[a]}`).join(", ") || metric;
      if (!lines.has(label)) lines.set(label, []);
      lines.get(label).push([r[x], r[metric]]);
    }
    const series = [...lines].map(([name, pts]) => {
      pts.sort((a, b) => a[0] - b[0]);
      return {name, x: pts.map(p => p[0]), y: pts.map(p => p[1])};
    });
    const col = columns.find(c => c.key === metric), ax = columns.find(c => c.key === x);
    $("#s-plot").replaceChildren(linePlot({title: `${col.label} against ${x}`,
      xlabel: ax.label, ylabel: col.label, series, points: true, width: 520, height: 300}));
  }

  async function refresh() {
    const r = await api(`/sweeps/${id}`);
    if (!$("#s-head")) return;
    if (!r.ok) { $("#s-head").textContent = `${r.status}: ${r.body?.detail ?? ""}`; return; }
    const s = r.body;
    $("#s-name").textContent = s.name || "";
    const done = s.cases.filter(c => c.state === "finished").length;
    $("#s-head").innerHTML = `<p>${stateBadge(s.state)} ${esc(s.reason || "")}
      ${s.cases.length ? bar(done / s.cases.length) : ""} ${done} of ${s.n_cases ?? "?"}
      case(s) finished; dimensions: ${esc(s.dims.join(", "))}</p>`;
    $("#s-cancel").disabled = !["queued", "running", "settling"].includes(s.state);
    $("#s-resume").disabled = !RESUMABLE.includes(s.state);
    setHTML($("#s-figures"), Object.entries(s.figures).map(([n, u]) =>
      `<a class="file" href="${esc(u)}"><img class="thumb" alt="${esc(n)}" title="${esc(n)}"
         src="${esc(u)}"></a>`).join("") || '<span class="none">none yet</span>');
    // an ended sweep's table no longer changes: read it once more, then no more
    if (!s.cases.length || (ended === s.state && !ACTIVE.includes(s.state))) return;
    ended = s.state;
    // the table: each case's axis values, state, and its final metrics from the sweep's
    // store (one number per case, or one per case and species)
    const m = await api(s.links.metrics);
    axes = Object.keys(s.cases[0].values);
    rows = s.cases.map(c => ({...c.values, case_id: c.case_id, state: c.state,
                              segregation_index: c.segregation_index}));
    columns = [
      {key: "case_id", label: "case", title: "the case's id",
       cell: r => `<a href="#/cases/${esc(r.case_id)}"><code>${esc(r.case_id)}</code></a>`},
      ...axes.map(a => ({key: a, axis: true,
                         label: a + (m.ok && m.body.coords[a] ? unitsOf(m.body.coords[a]) : ""),
                         title: m.ok ? `${m.body.coords[a]?.long_name ?? a}` : a,
                         cell: r => esc(r[a])})),
      {key: "state", label: "state", title: "", cell: r => stateBadge(r.state)}];
    const metricCols = [];
    if (m.ok) {
      const dims = s.dims, species = m.body.coords.species?.data || [];
      for (const [name, a] of Object.entries(m.body.variables)) {
        const numeric = a.dtype && /^[fiu]/.test(a.dtype);
        if (!numeric) continue;
        const same = a.dims.length === dims.length && a.dims.every((d, i) => d === dims[i]);
        const perSpecies = a.dims.length === dims.length + 1 && a.dims.at(-1) === "species";
        if (same) {
          const values = flat(a.data, dims.length);
          rows.forEach((r, i) => { r[name] = values[i]; });
          metricCols.push({key: name, label: name + unitsOf(a), title: a.long_name || ""});
        } else if (perSpecies) {
          const values = flat(a.data, dims.length);
          species.forEach((sp, j) => {
            const key = `${name}[${sp}]`;
            rows.forEach((r, i) => { r[key] = values[i]?.[j] ?? null; });
            metricCols.push({key, label: `${name} ${sp}${unitsOf(a)}`,
                             title: `${a.long_name || ""} (${sp})`});
          });
        }
      }
    } else {
      metricCols.push({key: "segregation_index", label: "segregation_index",
                       title: "at the case's end"});
    }
    // the segregation metrics first, the run's bookkeeping (wall_s, time_final) last
    const order = ["segregation_index", "mean_height", "visible_fraction",
                   "visible_area_fraction"];
    const rank = col => {
      const i = order.findIndex(o => col.key === o || col.key.startsWith(`${o}[`) ||
                                     col.key.startsWith(`${o}_initial`));
      return i < 0 ? order.length : i;
    };
    metricCols.sort((a, b) => rank(a) - rank(b));
    for (const col of metricCols) col.cell = r => esc(num(r[col.key], 4));
    columns.push(...metricCols);
    renderTable();
    // keep what was chosen to plot across refreshes
    const keep = (sel, options, fallback) => {
      const was = sel.value;
      sel.innerHTML = options.map(o => `<option value="${esc(o.key)}">${esc(o.label)}</option>`)
        .join("");
      sel.value = options.some(o => o.key === was) ? was : fallback;
    };
    keep($("#s-metric"), metricCols, "segregation_index");
    keep($("#s-axis"), columns.filter(c => c.axis), axes[0]);
    plot();
  }
  every(3000, async () => { health(); await refresh(); });
}

route();
