// fivebar console page: one WebSocket to the console, views switched by the URL's #hash
// (one page, so moving between views never closes the WebSocket that keeps control).
"use strict";

const $ = (id) => document.getElementById(id);
const HISTORY_S = 10;          // seconds of history in the live plots

const ui = {
  ws: null, status: null, role: "view", nextId: 1, pending: {},
  patient: null, program: null, programs: [], patients: [],
  hist: { t: [], sp1: [], pos1: [], sp2: [], pos2: [], i1: [], i2: [], fx: [], fz: [] },
  rateT0: performance.now(), rateN: 0,
};
// read by the tests and the benchmarks: counters of what the page received and drew
window.fivebarConsole = { frames: 0, rendered: 0, opens: 0, closes: 0, rateHz: 0, lastSeq: 0, seqGaps: 0 };

function setMsg(text, isError) {
  const m = $("msg");
  m.textContent = text || "";
  m.className = "msg" + (isError ? " error" : "");
}

// ---------------------------------------------------------------- WebSocket --
function connectWs() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const ws = new WebSocket(`${proto}//${location.host}/ws`);
  ui.ws = ws;
  ws.onopen = () => { window.fivebarConsole.opens += 1; };
  ws.onclose = () => {
    window.fivebarConsole.closes += 1;
    ui.role = "view";
    document.body.classList.add("readonly");
    $("role").textContent = "disconnected from the console: reconnecting…";
    $("role").className = "view";
    updateButtons();
    setTimeout(connectWs, 1000);
  };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.t === "live") {
      ws.send('{"t":"ack"}');            // the console's proof that this page is alive
      onLive(msg);
    } else if (msg.t === "status") {
      ws.send('{"t":"ack"}');
      onStatus(msg);
    } else if (msg.t === "reply") {
      onReply(msg);
    }
  };
}

function command(name, args) {
  if (!ui.ws || ui.ws.readyState !== WebSocket.OPEN) { setMsg("not connected to the console", true); return; }
  const id = ui.nextId++;
  ui.ws.send(JSON.stringify({ t: "cmd", id, name, args: args || {} }));
  if (name !== "estop") setMsg(`${name.replace("_", " ")}…`);
}

function onReply(msg) {
  setMsg(msg.msg, !msg.ok);
  if (msg.ok && msg.name === "add_patient") { loadPatients(); $("patient-form").reset(); }
}

// ------------------------------------------------------------------ status --
function txt(id, v) { $(id).textContent = (v === null || v === undefined || v === "") ? "–" : String(v); }

function onStatus(st) {
  const prev = ui.status;
  ui.status = st;
  ui.role = st.role;
  document.body.classList.toggle("readonly", st.role !== "control");
  const role = $("role");
  if (st.role === "control") { role.textContent = "this page controls the device"; role.className = "control"; }
  else {
    role.textContent = st.controller_present ? "read-only: another page controls the device"
      : "read-only: no page controls the device";
    role.className = "view";
  }
  $("take-control").hidden = !(st.role !== "control" && !st.controller_present);
  const d = st.device;
  $("devline").textContent = st.connected
    ? `${st.simulator ? "simulator" : st.port} · ${d ? d.board + " fw " + d.fw_version : ""} · ${st.state || "?"}`
      + (st.zeroed ? " · zeroed" : " · not zeroed")
    : (st.error ? `not connected (${st.error})` : "not connected");
  txt("d-port", st.connected ? (st.simulator ? `simulator (${st.port})` : st.port) : null);
  txt("d-board", d && d.board);
  txt("d-fw", d && d.fw_version);
  txt("d-schema", d && d.schema_hash);
  txt("d-hschema", st.host_schema_hash);
  txt("d-tick", d && `${d.tick_hz} Hz`);
  txt("d-reset", d && d.reset_cause);
  txt("d-state", st.state);
  txt("h-state", st.state);
  txt("h-zeroed", st.connected ? (st.zeroed ? "yes" : "no") : null);
  txt("h-homed", st.connected ? (st.homed ? "yes" : "no") : null);
  txt("p-state", st.state);
  // faults: by name, what happened, what to do next
  const fl = $("fault-list");
  fl.textContent = "";
  for (const f of st.faults || []) {
    const li = document.createElement("li");
    li.className = "fault";
    li.dataset.name = f.name;
    const n = document.createElement("span"); n.className = "fname"; n.textContent = f.name;
    const w = document.createElement("span"); w.textContent = f.what + " ";
    const x = document.createElement("b"); x.textContent = "Next: "; 
    const t = document.createElement("span"); t.textContent = f.next;
    li.append(n, w, x, t);
    fl.append(li);
  }
  $("faults").hidden = !(st.faults && st.faults.length);
  const s = st.session;
  if (s) {
    if (s.meta && s.meta.patient) txt("r-patient", s.meta.patient);
    if (s.meta && s.meta.program) txt("r-program", s.meta.program);
    showProgress(s.progress, s.phase);
    const wasActive = prev && prev.session && prev.session.phase !== "finished";
    if (s.phase === "finished" && wasActive) {
      setMsg(`session ${s.outcome}${s.detail ? ": " + s.detail : ""}`, s.outcome !== "completed");
      if (currentView() === "sessions") loadSessions();
    }
  }
  updateButtons();
}

function updateButtons() {
  const st = ui.status || {};
  const ctl = ui.role === "control";
  const conn = !!st.connected;
  const s = st.session;
  const active = s && s.phase !== "finished";
  const faulted = st.faults && st.faults.length > 0;
  const en = {
    connect: ctl && !conn, disconnect: ctl && conn && !active,
    home: ctl && conn && !active && !faulted, zero: ctl && conn && !active && !faulted,
    start: ctl && conn && !active && !faulted && !!ui.patient && !!ui.program,
    pause: ctl && active && ["running", "rest", "starting"].includes(s.phase),
    resume: ctl && active && ["paused", "pausing"].includes(s.phase),
    "stop-session": ctl && active && s.phase !== "stopping",
    "clear-fault": ctl && conn && faulted,
    stop: ctl && conn,
    "np-add": ctl,
  };
  for (const [id, on] of Object.entries(en)) { const b = $(id); if (b) b.disabled = !on; }
}

// -------------------------------------------------------------------- live --
function push(arr, v) { arr.push(v); }

function onLive(f) {
  const c = window.fivebarConsole;
  if (c.lastSeq && f.seq !== c.lastSeq + 1) c.seqGaps += 1;
  c.lastSeq = f.seq;
  c.frames += 1;
  ui.rateN += 1;
  const now = performance.now();
  if (now - ui.rateT0 >= 1000) {
    c.rateHz = ui.rateN * 1000 / (now - ui.rateT0);
    ui.rateN = 0; ui.rateT0 = now;
    $("p-rate").textContent = c.rateHz.toFixed(0);
  }
  const h = ui.hist;
  const t = f.tick / 1000;
  if (h.t.length && t < h.t[h.t.length - 1]) for (const k in h) h[k].length = 0;  // device restarted
  push(h.t, t);
  push(h.sp1, f.sp_deg[0]); push(h.pos1, f.pos_deg[0]);
  push(h.sp2, f.sp_deg[1]); push(h.pos2, f.pos_deg[1]);
  push(h.i1, f.current_mA[0]); push(h.i2, f.current_mA[1]);
  push(h.fx, f.force_N ? f.force_N[0] : null); push(h.fz, f.force_N ? f.force_N[1] : null);
  while (h.t.length && h.t[0] < t - HISTORY_S) for (const k in h) h[k].shift();
  txt("p-state", f.state);
  if (f.progress) showProgress(f.progress, null);
  if (currentView() === "run") {
    drawLinkage($("c-linkage"), f.linkage_mm);
    plot($("c-j1"), h.t, [[h.sp1, "#9aa7b4", "setpoint"], [h.pos1, "#2d6cb5", "measured"]]);
    plot($("c-j2"), h.t, [[h.sp2, "#9aa7b4", "setpoint"], [h.pos2, "#d0741b", "measured"]]);
    plot($("c-cur"), h.t, [[h.i1, "#2d6cb5", "joint 1"], [h.i2, "#d0741b", "joint 2"]]);
    plot($("c-force"), h.t, [[h.fx, "#5b8c2a", "x"], [h.fz, "#8c2a76", "z"]]);
    $("force-note").textContent = f.force_N ? "" : "no estimate now (motors off, a gap in the telemetry, or near a singular pose)";
    c.rendered += 1;
  }
}

function fmtTime(s) {
  if (s === null || s === undefined) return "–";
  const m = Math.floor(s / 60), r = Math.round(s - 60 * m);
  return `${m}:${String(r).padStart(2, "0")}`;
}

function showProgress(p, phaseText) {
  if (!p) return;
  txt("p-block", `${p.block} of ${p.blocks}`);
  txt("p-rep", `${p.repetition} of ${p.repetitions}`);
  txt("p-cycle", p.cycle_s ? `${p.rep_elapsed_s.toFixed(1)} of ${p.cycle_s} s` : null);
  txt("p-left", fmtTime(p.time_left_s));
  const s = ui.status && ui.status.session;
  txt("p-phase", p.phase === "finished" && s ? `finished: ${s.outcome}` : (phaseText || p.phase));
}

// ------------------------------------------------------------------ drawing --
function drawLinkage(cv, pts) {
  const g = cv.getContext("2d");
  g.clearRect(0, 0, cv.width, cv.height);
  if (!pts) return;
  const ok = pts.filter((p) => p);
  let xmin = Math.min(...ok.map((p) => p[0])), xmax = Math.max(...ok.map((p) => p[0]));
  let zmin = Math.min(...ok.map((p) => p[1])), zmax = Math.max(...ok.map((p) => p[1]));
  const span = Math.max(xmax - xmin, zmax - zmin, 1) * 1.25;
  const cx = (xmin + xmax) / 2, cz = (zmin + zmax) / 2;
  const s = Math.min(cv.width, cv.height) / span;
  const X = (p) => cv.width / 2 + (p[0] - cx) * s, Z = (p) => cv.height / 2 - (p[1] - cz) * s;
  // ground
  g.strokeStyle = "#7d8a96"; g.lineWidth = 3;
  g.beginPath(); g.moveTo(X(pts[0]), Z(pts[0])); g.lineTo(X(pts[4]), Z(pts[4])); g.stroke();
  const [A, B, C, D, E] = pts;
  g.lineWidth = 7; g.lineCap = "round";
  const seg = (p, q, col) => { if (!p || !q) return; g.strokeStyle = col; g.beginPath(); g.moveTo(X(p), Z(p)); g.lineTo(X(q), Z(q)); g.stroke(); };
  seg(A, B, "#2d6cb5"); seg(E, D, "#d0741b"); seg(B, C, "#5d9be0"); seg(D, C, "#eba35c");
  for (const p of [A, B, C, D, E]) {
    if (!p) continue;
    g.fillStyle = p === C ? "#c9161d" : "#22303c";
    g.beginPath(); g.arc(X(p), Z(p), p === C ? 7 : 5, 0, 2 * Math.PI); g.fill();
  }
  g.fillStyle = "#52616e"; g.font = "12px sans-serif";
  if (C) g.fillText(`fingertip ${C[0].toFixed(1)}, ${C[1].toFixed(1)} mm`, 8, 16);
}

function plot(cv, t, series) {
  const g = cv.getContext("2d");
  const W = cv.width, H = cv.height, L = 44, R = 8, T = 8, B = 18;
  g.clearRect(0, 0, W, H);
  let lo = Infinity, hi = -Infinity;
  for (const [d] of series) for (const v of d) if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  if (!t.length || lo === Infinity) { g.fillStyle = "#9aa7b4"; g.font = "12px sans-serif"; g.fillText("no data", L, H / 2); return; }
  if (hi - lo < 1e-6) { hi += 1; lo -= 1; }
  const pad = (hi - lo) * 0.08; lo -= pad; hi += pad;
  const t1 = t[t.length - 1], t0 = t1 - HISTORY_S;
  const X = (x) => L + (x - t0) / HISTORY_S * (W - L - R), Y = (y) => T + (hi - y) / (hi - lo) * (H - T - B);
  g.strokeStyle = "#e1e6ea"; g.lineWidth = 1; g.fillStyle = "#52616e"; g.font = "11px sans-serif";
  for (let k = 0; k <= 2; k++) {
    const v = lo + (hi - lo) * k / 2, y = Y(v);
    g.beginPath(); g.moveTo(L, y); g.lineTo(W - R, y); g.stroke();
    g.fillText(v.toFixed(Math.abs(hi - lo) < 10 ? 1 : 0), 2, y + 4);
  }
  g.fillText(`last ${HISTORY_S} s`, W - R - 60, H - 4);
  let lx = L + 4;
  for (const [d, col, name] of series) {
    g.strokeStyle = col; g.lineWidth = name === "setpoint" ? 5 : 2; g.beginPath();
    let started = false;
    for (let i = 0; i < t.length; i++) {
      if (d[i] === null) { started = false; continue; }
      const x = X(t[i]), y = Y(d[i]);
      if (!started) { g.moveTo(x, y); started = true; } else g.lineTo(x, y);
    }
    g.stroke();
    g.fillStyle = col; g.fillText(name, lx, H - 4); lx += g.measureText(name).width + 14;
  }
}

function barPlot(cv, labels, values, color, unit) {
  const g = cv.getContext("2d");
  const W = cv.width, H = cv.height, L = 44, B = 20, T = 14;
  g.clearRect(0, 0, W, H);
  cv.dataset.values = JSON.stringify(values.map((v) => (v === undefined ? null : v)));
  const vals = values.filter((v) => v !== null && v !== undefined);
  g.font = "11px sans-serif";
  if (!values.length) { g.fillStyle = "#9aa7b4"; g.fillText("no sessions yet", L, H / 2); return; }
  if (!vals.length) { g.fillStyle = "#9aa7b4"; g.fillText("not measured in these sessions", L, H / 2); }
  const hi = Math.max(...vals.map(Math.abs), 0) * 1.15 || 1;
  const n = values.length, w = (W - L - 8) / n;
  g.fillStyle = "#52616e";
  g.fillText(`${hi.toFixed(2)} ${unit}`, 2, T + 8); g.fillText("0", 2, H - B);
  values.forEach((v, i) => {
    const x = L + i * w + w * 0.15;
    if (v !== null && v !== undefined) {
      const h = (Math.abs(v) / hi) * (H - T - B);
      g.fillStyle = color; g.fillRect(x, H - B - h, w * 0.7, h);
      if (w >= 28) { g.fillStyle = "#1d2630"; g.fillText(v.toPrecision(3), x, H - B - h - 3); }
    } else {
      g.fillStyle = "#9aa7b4"; g.fillText("\u2013", x + w * 0.3, H - B - 3);
    }
    g.fillStyle = "#52616e"; g.fillText(labels[i], x, H - 5);
  });
}

// -------------------------------------------------------------------- views --
const VIEWS = ["connect", "home", "patient", "run", "sessions", "report", "progress"];
function currentView() {
  const v = (location.hash || "#connect").slice(1).split("/")[0];
  return VIEWS.includes(v) ? v : "connect";
}

function showView() {
  const v = currentView();
  for (const name of VIEWS) $(`view-${name}`).hidden = name !== v;
  for (const a of document.querySelectorAll("nav a")) a.classList.toggle("active", a.dataset.view === v);
  if (v === "patient") { loadPatients(); loadPrograms(); }
  if (v === "sessions") loadSessions();
  if (v === "report") loadReport(location.hash.split("/")[1]);
  if (v === "progress") loadProgressPatients();
  if (v === "connect") loadPorts();
}

async function getJson(url) {
  const r = await fetch(url, { credentials: "same-origin" });
  const data = await r.json();
  if (!r.ok) throw new Error(data.error || r.statusText);
  return data;
}

async function loadPorts() {
  try {
    const ports = await getJson("/api/ports");
    const dl = $("ports"); dl.textContent = "";
    for (const p of ports) { const o = document.createElement("option"); o.value = p.device; o.label = p.description; dl.append(o); }
  } catch (e) { /* no serial ports: the simulator still works */ }
}

async function loadPatients() {
  try { ui.patients = await getJson("/api/patients"); } catch (e) { setMsg(e.message, true); return; }
  const sel = $("patient-select"); sel.textContent = "";
  for (const p of ui.patients) {
    const o = document.createElement("option");
    o.value = p.pseudonym;
    o.textContent = `${p.pseudonym} · ${p.hand} ${p.finger} · MCP ${p.rom_deg.mcp[0]}–${p.rom_deg.mcp[1]}°, PIP ${p.rom_deg.pip[0]}–${p.rom_deg.pip[1]}°`;
    if (p.pseudonym === ui.patient) o.selected = true;
    sel.append(o);
  }
}

async function loadPrograms() {
  try { ui.programs = await getJson("/api/programs"); } catch (e) { setMsg(e.message, true); return; }
  const sel = $("program-select"); sel.textContent = "";
  for (const p of ui.programs) {
    const o = document.createElement("option");
    o.value = p.name; o.textContent = `${p.name} · ${p.blocks.length} block(s), ${fmtTime(p.duration_s)}`;
    if (p.name === ui.program) o.selected = true;
    sel.append(o);
  }
  showProgramBlocks();
}

function showProgramBlocks() {
  const p = ui.programs.find((x) => x.name === ui.program);
  const tb = $("program-blocks"); tb.textContent = "";
  if (!ui.programs.length) { $("program-desc").textContent = "No programs yet: add one with 'fivebar-host program add FILE.toml'."; return; }
  if (!p) return;
  const head = document.createElement("tr");
  $("program-desc").textContent = p.description || "";
  for (const h of ["Block", "Amplitude (of the ROM)", "Cycle (s)", "Repetitions", "Rest after (s)"]) {
    const th = document.createElement("th"); th.textContent = h; head.append(th);
  }
  tb.append(head);
  p.blocks.forEach((b, i) => {
    const tr = document.createElement("tr");
    for (const v of [i + 1, `${Math.round(b.amplitude * 100)} %`, b.cycle_s, b.repetitions, b.rest_s]) {
      const td = document.createElement("td"); td.textContent = v; tr.append(td);
    }
    tb.append(tr);
  });
}

async function loadSessions() {
  let rows;
  try { rows = await getJson("/api/sessions"); } catch (e) { setMsg(e.message, true); return; }
  const tb = $("session-table").querySelector("tbody"); tb.textContent = "";
  for (const s of rows) {
    const tr = document.createElement("tr");
    for (const v of [s.id, s.started_at.replace("T", " ").slice(0, 19), s.patient, s.program,
                     s.status + (s.error ? ` (${s.error})` : ""), s.repetitions_done,
                     s.duration_s === null || s.duration_s === undefined ? "–" : `${s.duration_s.toFixed(1)} s`]) {
      const td = document.createElement("td"); td.textContent = v; tr.append(td);
    }
    const td = document.createElement("td");
    const a = document.createElement("a"); a.href = `#report/${s.id}`; a.textContent = "Report";
    td.append(a); tr.append(td); tb.append(tr);
  }
}

async function loadReport(id) {
  if (!id) return;
  $("rep-id").textContent = `#${id}`;
  let s;
  try { s = await getJson(`/api/sessions/${id}`); } catch (e) { setMsg(e.message, true); return; }
  const tb = $("rep-table"); tb.textContent = "";
  const m = s.metrics || {};
  const f = (v, d, u) => (v === null || v === undefined) ? "–" : `${Number(v).toFixed(d)} ${u}`;
  const joint = (m.blocks || []).map((b) => b.tracking && b.tracking.rms_joint_error_deg
    ? `block ${b.block}: ${b.tracking.rms_joint_error_deg.map((v) => v.toFixed(3)).join(" / ")} deg` : null).filter((x) => x);
  const rows = [["Patient", s.patient], ["Program", s.program], ["Started (UTC)", s.started_at],
    ["Finished (UTC)", s.finished_at], ["Outcome", s.status + (s.error ? ` (${s.error})` : "")],
    ["Device", s.device_id], ["Repetitions done", s.repetitions_done],
    ["Duration", f(s.duration_s, 1, "s")], ["Amplitude scale", f(s.amplitude_scale, 3, "")],
    ["Range of motion MCP / PIP", `${f(s.rom_mcp_deg, 1, "deg")} / ${f(s.rom_pip_deg, 1, "deg")}`],
    ["Path tracking error, RMS", f(s.tracking_rms_mm, 3, "mm")],
    ["Joint tracking error, RMS (joint 1 / 2)", joint.join("; ") || "–"],
    ["Effort, RMS duty", f(s.effort_rms_duty, 3, "")], ["Fingertip force, mean", f(s.force_mean_n, 2, "N")],
    ["Zeta error, RMS", f(s.zeta_rms_deg, 2, "deg")],
    ["Log", s.log_path], ["Log sha256", s.log_sha256], ["Report", s.report]];
  for (const [k, v] of rows) {
    const r = document.createElement("tr");
    const th = document.createElement("th"); th.textContent = k;
    const td = document.createElement("td"); td.textContent = v === undefined || v === null ? "–" : v;
    r.append(th, td); tb.append(r);
  }
  const figs = $("rep-figs"); figs.textContent = "";
  for (const f of s.figures || []) {
    const img = document.createElement("img"); img.src = `/api/sessions/${id}/files/${f}`; img.alt = f;
    figs.append(img);
  }
  if (s.report === "pending") setTimeout(() => { if (currentView() === "report") loadReport(id); }, 1000);
}

async function loadProgressPatients() {
  try { ui.patients = await getJson("/api/patients"); } catch (e) { setMsg(e.message, true); return; }
  const sel = $("progress-patient"); const keep = sel.value || ui.patient; sel.textContent = "";
  for (const p of ui.patients) {
    const o = document.createElement("option"); o.value = p.pseudonym; o.textContent = p.pseudonym;
    if (p.pseudonym === keep) o.selected = true; sel.append(o);
  }
  loadProgress();
}

async function loadProgress() {
  const pid = $("progress-patient").value;
  const canv = [["c-prog-rom", "rom_pip_deg", "#5b8c2a", "deg"], ["c-prog-err", "tracking_rms_mm", "#2d6cb5", "mm"],
                ["c-prog-eff", "effort_rms_duty", "#d0741b", ""], ["c-prog-amp", "amplitude_scale", "#8c2a76", ""],
                ["c-prog-force", "force_mean_n", "#b5372d", "N"], ["c-prog-zeta", "zeta_rms_deg", "#2a8c84", "deg"]];
  let d = { sessions: [] };
  if (pid) {
    try { d = await getJson(`/api/progress/${encodeURIComponent(pid)}`); } catch (e) { setMsg(e.message, true); return; }
  }
  const labels = d.sessions.map((s) => `#${s.id}${s.status === "completed" ? "" : "*"}`);
  for (const [id, key, col, unit] of canv) barPlot($(id), labels, d.sessions.map((s) => s[key]), col, unit);
}

// ------------------------------------------------------------------ wiring --
function wire() {
  // the click's own time (epoch ms) goes along: the console logs it with the command's receipt
  $("stop").addEventListener("click", (e) => command("estop", { clicked_ms: performance.timeOrigin + e.timeStamp }));
  $("take-control").addEventListener("click", () => command("take_control"));
  $("clear-fault").addEventListener("click", () => command("clear_fault"));
  $("connect").addEventListener("click", () => {
    const sim = $("src-sim").checked;
    command("connect", sim ? { simulator: true } : { port: $("port").value });
  });
  $("disconnect").addEventListener("click", () => command("disconnect"));
  $("home").addEventListener("click", () => command("home"));
  $("zero").addEventListener("click", () => command("zero"));
  $("start").addEventListener("click", () => command("start", { patient: ui.patient, program: ui.program }));
  $("pause").addEventListener("click", () => command("pause"));
  $("resume").addEventListener("click", () => command("resume"));
  $("stop-session").addEventListener("click", () => command("stop"));
  $("patient-select").addEventListener("change", (e) => { ui.patient = e.target.value; txt("r-patient", ui.patient); updateButtons(); });
  $("program-select").addEventListener("change", (e) => { ui.program = e.target.value; txt("r-program", ui.program); showProgramBlocks(); updateButtons(); });
  $("patient-form").addEventListener("submit", (e) => {
    e.preventDefault();
    const num = (id) => Number($(id).value);
    command("add_patient", { id: $("np-id").value, hand: $("np-hand").value, finger: $("np-finger").value,
      phalanx_mm: [num("np-p1"), num("np-p2"), num("np-p3")], mcp_deg: [num("np-mcp0"), num("np-mcp1")],
      pip_deg: [num("np-pip0"), num("np-pip1")], notes: $("np-notes").value });
    ui.patient = $("np-id").value; txt("r-patient", ui.patient);
  });
  $("progress-patient").addEventListener("change", loadProgress);
  window.addEventListener("hashchange", showView);
}

wire();
showView();
connectWs();
