// millstab dashboard: pick or paste a request, edit its key fields, run it, follow it, plot it.
"use strict";

const $ = (sel) => document.querySelector(sel);
const DEFAULT_LOBES = {
  system: {
    tool: { diameter_mm: 10.0, flutes: 2 },
    cutting: { kt_n_per_mm2: 600.0, kr_n_per_mm2: 200.0 },
    machine: { modes: [{ frequency_hz: 922.0, damping_ratio: 0.011, stiffness_n_per_m: 1340049.6, direction: "x" }] },
  },
  operation: { radial_depth_mm: 0.5, feed_per_tooth_mm: 0.1, milling: "down" },
  spindle_speed_rpm: { start: 5000, stop: 25000, count: 201 },
  max_axial_depth_mm: 10.0,
  method: "zoa",
};
// the route each kind of request is submitted to
const SUBMIT_URLS = { lobes: "/v1/lobes", simulate: "/v1/simulations", atlas: "/v1/atlases" };
const state = { doc: structuredClone(DEFAULT_LOBES), kind: "lobes" };
window.millstab = { state: "idle", result: null, figure: null, figures: [], jobId: null, campaignId: null,
                    outputTab: null };

function currentTab() { return document.querySelector(".tab.active").dataset.tab; }

// The result area belongs to the tab whose job drew it: hidden in the other tab, emptied when a
// new job starts.
function clearOutput() {
  Plotly.purge("chart");
  const more = $("#more-charts");
  more.querySelectorAll(".more-chart").forEach((d) => Plotly.purge(d));
  more.innerHTML = "";
  $("#result-warnings").hidden = true;
  $("#result-warnings").textContent = "";
  $("#download").hidden = true;
  window.millstab.outputTab = currentTab();
  window.millstab.chartNames = [];
  $("#output").classList.remove("hidden");
}

function headers(extra = {}) {
  const h = { ...extra };
  const key = $("#api-key").value.trim();
  if (key) h["X-API-Key"] = key;
  return h;
}

function getPath(obj, path) {
  return path.split(".").reduce((o, k) => (o == null ? undefined : o[k]), obj);
}

function setPath(obj, path, value) {
  const keys = path.split(".");
  let o = obj;
  for (let i = 0; i < keys.length - 1; i++) {
    const k = keys[i];
    if (o[k] == null || typeof o[k] !== "object") o[k] = /^\d+$/.test(keys[i + 1]) ? [] : {};
    o = o[k];
  }
  const last = keys[keys.length - 1];
  if (value === undefined) delete o[last]; else o[last] = value;
}

function inputs() { return Array.from(document.querySelectorAll("#form [data-path]")); }

// Form parts marked data-kinds="lobes atlas" belong to those kinds of request only.
function forKind(el, kind) { return el.dataset.kinds.split(" ").includes(kind); }

function visible(el) {
  const part = el.closest("[data-kinds]");
  return !part || forKind(part, state.kind);
}

function fillForm() {
  for (const el of inputs()) {
    if (!visible(el)) continue;
    const v = getPath(state.doc, el.dataset.path);
    el.value = v == null || typeof v === "object" ? "" : String(v);
  }
  $("#json").value = JSON.stringify(state.doc, null, 1);
}

function setKind(kind) {
  state.kind = kind;
  $("#kind").value = kind;
  document.querySelectorAll("#form [data-kinds]").forEach((e) => e.classList.toggle("hidden", !forKind(e, kind)));
  fillForm();
}

function onFieldInput(ev) {
  const el = ev.target;
  const raw = el.value.trim();
  let value;
  if (el.tagName === "SELECT") value = raw;
  else if (raw === "") value = undefined;
  else value = Number(raw);  // a non-number is sent as is, so that the server names the field
  if (typeof value === "number" && Number.isNaN(value)) value = raw;
  setPath(state.doc, el.dataset.path, value);
  clearField(el);
  $("#json").value = JSON.stringify(state.doc, null, 1);
}

function onJsonInput() {
  try {
    state.doc = JSON.parse($("#json").value);
    $("#status").textContent = "";
    fillFormOnly();
  } catch (e) {
    $("#status").textContent = "JSON: " + e.message;
  }
}

function fillFormOnly() {
  for (const el of inputs()) {
    const v = getPath(state.doc, el.dataset.path);
    el.value = v == null || typeof v === "object" ? "" : String(v);
  }
}

function loadDoc(doc, kind) {
  state.doc = doc;
  $("#progress").value = 0;  // a new request: the bar of the last job no longer applies
  $("#status").textContent = "";
  if (!kind) kind = typeof doc.spindle_speed_rpm === "number" || "axial_depth_mm" in doc ? "simulate"
    : "toolpath" in doc ? "atlas" : "lobes";
  clearMessages();
  setKind(kind);
}

async function loadExamples() {
  const r = await fetch("/v1/examples");
  if (!r.ok) return;
  for (const ex of await r.json()) {
    const o = document.createElement("option");
    o.value = ex.url; o.textContent = ex.name; o.dataset.kind = ex.kind;
    $("#example").appendChild(o);
  }
}

function clearField(el) {
  const f = el.closest(".field");
  f.classList.remove("invalid");
  f.querySelector(".msg").textContent = "";
}

function clearMessages() {
  inputs().forEach(clearField);
  $("#errors").innerHTML = "";
}

function showProblem(p) {
  clearMessages();
  const errs = p.errors || [];
  let placed = 0;
  for (const e of errs) {
    const el = inputs().find((i) => i.dataset.path === e.field && visible(i));
    if (el) {
      const f = el.closest(".field");
      f.classList.add("invalid");
      f.querySelector(".msg").textContent = e.message;
      placed++;
    } else {
      const li = document.createElement("li");
      li.textContent = `${e.field}: ${e.message}`;
      $("#errors").appendChild(li);
    }
  }
  if (!errs.length) {
    const li = document.createElement("li");
    li.textContent = `${p.title}: ${p.detail || ""}`;
    $("#errors").appendChild(li);
  }
  $("#status").textContent = placed || errs.length ? "Invalid request" : p.title;
}

async function follow(jobUrl, progressEl = $("#progress"), statusEl = $("#status")) {
  // server-sent events read through fetch, so that the API key header can be sent
  const r = await fetch(jobUrl + "/events", { headers: headers() });
  const reader = r.body.getReader();
  const dec = new TextDecoder();
  let buf = "", last = null;
  for (;;) {
    const { value, done } = await reader.read();
    if (done) break;
    buf += dec.decode(value, { stream: true });
    let i;
    while ((i = buf.indexOf("\n\n")) >= 0) {
      const block = buf.slice(0, i); buf = buf.slice(i + 2);
      const data = block.split("\n").filter((l) => l.startsWith("data: ")).map((l) => l.slice(6)).join("\n");
      if (!data || data === "null") continue;
      last = JSON.parse(data);
      progressEl.value = last.progress;
      statusEl.textContent = `${last.state} ${(100 * last.progress).toFixed(0)} %` +
        (last.chunks.total > 1 ? ` (${last.chunks.done}/${last.chunks.total} chunks)` : "");
    }
  }
  return last;
}

function fallbackFigure(kind, result) {
  const boundary = (b, name) => ({ type: "scatter", mode: "lines", name, x: b.map((p) => p.spindle_speed_rpm),
                                   y: b.map((p) => p.axial_depth_limit_mm) });
  const lobeLayout = { xaxis: { title: { text: "spindle speed [rpm]" } },
                       yaxis: { title: { text: "axial depth limit [mm]" } } };
  if (kind === "lobes") return { data: [boundary(result.boundary, "boundary")], layout: lobeLayout };
  if (kind === "atlas") {
    return { data: result.stations.map((s) => boundary(s.lobes.boundary, `pass ${s.pass} station ${s.index}`)),
             layout: lobeLayout };
  }
  const sig = result.signals || {};
  const data = Object.keys(sig).map((name) => ({
    type: "scatter", mode: "lines", name, y: sig[name],
    x: sig[name].map((_, i) => i / result.sample_rate_hz),
  }));
  return { data, layout: { xaxis: { title: { text: "time [s]" } } } };
}

// Every figure of a finished job: the first in #chart, the others (simulation spectrum, chip
// thickness, surface; identification FRFs, coefficients; diagnosis conditions, hypotheses) below it.
async function showResult(job, loc) {
  const result = await (await fetch(loc + "/result", { headers: headers() })).json();
  const cr = await fetch(loc + "/chart", { headers: headers() });
  const fig = cr.ok ? await cr.json() : fallbackFigure(job.kind, result);
  const names = cr.ok ? (cr.headers.get("X-Chart-Figures") || "").split(",").filter(Boolean) : [];
  await Plotly.newPlot("chart", fig.data, fig.layout || {}, { responsive: true });
  const more = $("#more-charts");
  more.querySelectorAll(".more-chart").forEach((d) => Plotly.purge(d));
  more.innerHTML = "";
  const figures = [fig];
  for (const name of names.slice(1)) {
    const r = await fetch(`${loc}/chart?figure=${encodeURIComponent(name)}`, { headers: headers() });
    if (!r.ok) continue;
    const f = await r.json();
    const div = document.createElement("div");
    div.className = "more-chart";
    div.id = `chart-${name}`;
    more.appendChild(div);
    await Plotly.newPlot(div, f.data, f.layout || {}, { responsive: true });
    figures.push(f);
  }
  const warnings = $("#result-warnings");
  warnings.textContent = (result.warnings || []).map((w) => `warning: ${w}`).join("\n");
  warnings.hidden = !(result.warnings || []).length;
  const blob = new Blob([JSON.stringify(result, null, 1)], { type: "application/json" });
  const a = $("#download");
  a.href = URL.createObjectURL(blob);
  a.download = `${job.kind}-${job.id}.json`;
  a.hidden = false;
  window.millstab.result = result;
  window.millstab.figure = fig;
  window.millstab.figures = figures;
  window.millstab.chartNames = names;
}

function showTab(name) {
  document.querySelectorAll(".tab").forEach((t) => t.classList.toggle("active", t.dataset.tab === name));
  document.querySelectorAll(".panel").forEach((p) => p.classList.toggle("hidden", p.id !== name));
  const mine = window.millstab.outputTab === null || window.millstab.outputTab === name;
  $("#output").classList.toggle("hidden", !mine);
  if (mine) document.querySelectorAll("#output .js-plotly-plot").forEach((d) => Plotly.Plots.resize(d));
}

function esc(s) {
  return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);
}

function showCampaign(c) {
  const labels = Object.entries(c.labels).map(([k, v]) => `${v} ${k}`).join(", ");
  const chans = Object.entries(c.channels).map(([k, v]) => `${k} (${v})`).join(", ") || "none";
  const rows = [
    ["title", c.title || "(untitled)"], ["cuts", `${c.cuts} (${labels}); with signals: ${c.cuts_with_signals}`],
    ["channels", chans], ["FRFs", null],
    ["workpieces", c.workpieces.join(", ") || "none"],
    ["temperatures", c.temperatures_degc.map((t) => `${t} °C`).join(", ") || "-"],
  ];
  $("#campaign-summary").innerHTML = "<table>" + rows.map(([k, v]) =>
    `<tr><td>${esc(k)}</td><td>${v === null ? (c.frfs.map(esc).join("<br>") || "none") : esc(v)}</td></tr>`).join("") +
    "</table>";
}

async function uploadCampaign() {
  const file = $("#campaign-file").files[0];
  $("#campaign-errors").innerHTML = "";
  $("#campaign-summary").innerHTML = "";
  $("#diagnosis-summary").innerHTML = "";
  setCampaignButtons(false);
  window.millstab.campaignId = null;
  $("#campaign-progress").value = 0;
  if (!file) { $("#campaign-status").textContent = "choose a campaign zip first"; return; }
  window.millstab.state = "uploading";
  $("#campaign-status").textContent = "checking…";
  const r = await fetch("/v1/campaigns", { method: "POST", body: file,
                                           headers: headers({ "Content-Type": "application/zip" }) });
  const body = await r.json();
  if (r.status !== 201) {
    for (const e of body.errors || [{ field: body.title, message: body.detail || "" }]) {
      const li = document.createElement("li");
      li.textContent = `${e.field}: ${e.message}`;
      $("#campaign-errors").appendChild(li);
    }
    $("#campaign-status").textContent = `${body.title} (${(body.errors || []).length} problem(s))`;
    window.millstab.state = "invalid";
    return;
  }
  window.millstab.campaignId = body.id;
  showCampaign(body);
  setCampaignButtons(true);
  $("#campaign-status").textContent = "uploaded";
  window.millstab.state = "uploaded";
}

function setCampaignButtons(enabled) {
  $("#identify").disabled = !enabled;
  $("#diagnose").disabled = !enabled;
}

function num(v, digits = 3) { return v == null ? "n/a" : Number(v).toFixed(digits); }

// The summary of a diagnosis report: the selected effects, the fit before and after, the located
// mismatches (millstab.diagnosis/1).
function showDiagnosis(report) {
  const b = report.fit.before, a = report.fit.after;
  const rows = [["label accuracy", "label_accuracy"], ["force NRMSE", "force_nrmse"],
                ["negative log-likelihood [nats]", "negative_log_likelihood"]];
  const where = (report.where || []).map((w) =>
    `<li>${esc(w.what)}${w.significant === false ? " (within noise)" : ""}</li>`).join("") || "<li>nowhere</li>";
  $("#diagnosis-summary").innerHTML =
    `<p>Selected: <b id="diagnosis-selected">${esc(report.selected.join(", "))}</b>` +
    (report.mismatch_found ? "" : " (the nominal model explains the cuts)") + "</p>" +
    `<table id="diagnosis-fit"><tr><th></th><th>nominal (before)</th><th>corrected (after)</th></tr>` +
    rows.map(([name, k]) => `<tr><td>${esc(name)}</td><td>${num(b[k])}</td><td>${num(a[k])}</td></tr>`).join("") +
    "</table>" + `<p>Where the nominal model misses:</p><ul>${where}</ul>`;
}

// Runs a job on the uploaded campaign (identification or diagnosis) and shows its result.
async function campaignJob(url, kind) {
  setCampaignButtons(false);
  $("#campaign-progress").value = 0;
  clearOutput();
  $("#diagnosis-summary").innerHTML = "";
  window.millstab.state = "submitting";
  try {
    const r = await fetch(url, { method: "POST", headers: headers({ "Content-Type": "application/json" }),
                                 body: JSON.stringify({ campaign_id: window.millstab.campaignId }) });
    const job = await r.json();
    if (r.status !== 202) {
      $("#campaign-status").textContent = `${job.title}: ${job.detail || ""}`;
      window.millstab.state = "invalid";
      return;
    }
    const loc = r.headers.get("Location") || job.links.self;
    window.millstab.jobId = job.id;
    window.millstab.state = "running";
    const end = await follow(loc, $("#campaign-progress"), $("#campaign-status"));
    if (!end || end.state !== "succeeded") {
      $("#campaign-status").textContent = end ? `${end.state}${end.error ? ": " + end.error.detail : ""}` : "connection lost";
      window.millstab.state = end ? end.state : "error";
      return;
    }
    await showResult(job, loc);
    if (kind === "diagnose") showDiagnosis(window.millstab.result);
    $("#campaign-status").textContent = "succeeded";
    window.millstab.state = "done";
  } catch (e) {
    $("#campaign-status").textContent = "error: " + e.message;
    window.millstab.state = "error";
  } finally {
    setCampaignButtons(!!window.millstab.campaignId);
  }
}

const identify = () => campaignJob("/v1/identifications", "identify");
const diagnose = () => campaignJob("/v1/diagnoses", "diagnose");

async function run() {
  clearMessages();
  window.millstab.state = "submitting";
  $("#run").disabled = true;
  $("#progress").value = 0;
  clearOutput();
  try {
    const r = await fetch(SUBMIT_URLS[state.kind], {
      method: "POST", headers: headers({ "Content-Type": "application/json" }), body: JSON.stringify(state.doc) });
    if (r.status !== 202) {
      showProblem(await r.json());
      window.millstab.state = "invalid";
      return;
    }
    const job = await r.json();
    const loc = r.headers.get("Location") || job.links.self;
    window.millstab.jobId = job.id;
    window.millstab.state = "running";
    const end = await follow(loc);
    if (!end || end.state !== "succeeded") {
      if (end && end.error) showProblem(end.error);
      $("#status").textContent = end ? end.state : "connection lost";
      window.millstab.state = end ? end.state : "error";
      return;
    }
    await showResult(job, loc);
    $("#status").textContent = "succeeded";
    window.millstab.state = "done";
  } catch (e) {
    $("#status").textContent = "error: " + e.message;
    window.millstab.state = "error";
  } finally {
    $("#run").disabled = false;
  }
}

function init() {
  $("#api-key").value = localStorage.getItem("millstab-key") || "";
  $("#api-key").addEventListener("change", () => localStorage.setItem("millstab-key", $("#api-key").value));
  inputs().forEach((el) => el.addEventListener(el.tagName === "SELECT" ? "change" : "input", onFieldInput));
  $("#json").addEventListener("input", onJsonInput);
  $("#kind").addEventListener("change", (e) => setKind(e.target.value));
  $("#example").addEventListener("change", async (e) => {
    const opt = e.target.selectedOptions[0];
    if (!opt.value) return;
    const r = await fetch(opt.value);
    if (r.ok) loadDoc(await r.json(), opt.dataset.kind);
  });
  $("#upload").addEventListener("change", async (e) => {
    const file = e.target.files[0];
    if (!file) return;
    try { loadDoc(JSON.parse(await file.text())); } catch (err) { $("#status").textContent = "JSON: " + err.message; }
  });
  $("#run").addEventListener("click", run);
  document.querySelectorAll(".tab").forEach((t) => t.addEventListener("click", () => showTab(t.dataset.tab)));
  $("#campaign-upload").addEventListener("click", uploadCampaign);
  $("#identify").addEventListener("click", identify);
  $("#diagnose").addEventListener("click", diagnose);
  setKind("lobes");
  loadExamples();
  window.millstab.state = "ready";
}

init();
