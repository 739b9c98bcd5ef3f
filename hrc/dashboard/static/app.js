// hrc dashboard: one WebSocket, pushed at the display rate; canvas graphs, no dependencies.
"use strict";

const WINDOW_S = 30;          // seconds of each stream kept and drawn
const FINGERS = ["thumb", "index", "middle", "ring", "pinky"];
const COLOURS = ["#e6194b", "#3cb44b", "#ffe119", "#4363d8", "#f58231", "#911eb4", "#46f0f0", "#f032e6"];
const STATE_NAMES = ["seen", "extrapolated", "lost"];

// Everything the page knows; window.hrcDash lets a test (or a curious user) read it.
const S = { side: "", streams: {}, series: {}, events: [], lastEventSeq: 0, state: {},
            pushes: 0, rows: {}, now: 0, explanationN: 0, decisions: [], errors: 0 };
window.hrcDash = S;

const $ = (id) => document.getElementById(id);
const fmt = (v, d = 1) => (v === null || v === undefined || Number.isNaN(v)) ? "–" : Number(v).toFixed(d);

function addRows(name, rows) {
  let s = S.series[name];
  if (!s) {
    const cols = (S.streams[name] || { columns: [] }).columns;
    s = S.series[name] = { cols: cols, rows: [] };
  }
  const lastT = s.rows.length ? s.rows[s.rows.length - 1][0] : -Infinity;
  for (const r of rows) {
    if (r[0] > lastT) s.rows.push(r);  // the hello backlog and the first push may overlap
  }
  S.rows[name] = (S.rows[name] || 0) + rows.length;
  const newest = s.rows.length ? s.rows[s.rows.length - 1][0] : 0;
  let cut = 0;
  while (cut < s.rows.length && s.rows[cut][0] < newest - WINDOW_S) cut++;
  if (cut) s.rows.splice(0, cut);
}

function addEvents(events) {
  for (const e of events) {
    if (e.seq <= S.lastEventSeq) continue;
    S.lastEventSeq = e.seq;
    S.events.push(e);
    if (e.kind === "explanation" && e.data.event === "decision") S.decisions.push({ t: e.t, gesture: e.data.gesture });
    if (e.kind === "explanation") S.explanationN = e.data.n;
  }
  if (S.events.length > 200) S.events.splice(0, S.events.length - 200);
}

// -- drawing ----------------------------------------------------------------------

function ctxOf(canvas) {
  const c = canvas.getContext("2d");
  c.clearRect(0, 0, canvas.width, canvas.height);
  c.font = "11px system-ui, sans-serif";
  return c;
}

// Scrolling line graph of columns `cols` of stream `name` over the last WINDOW_S seconds.
function lineGraph(canvas, name, cols, opt = {}) {
  const c = ctxOf(canvas), W = canvas.width, H = canvas.height, L = 36, R = 90, T = 6, B = 16;
  const s = S.series[name];
  const tEnd = S.now, tStart = tEnd - WINDOW_S;
  let lo = opt.min, hi = opt.max;
  const idx = s ? cols.map((n) => s.cols.indexOf(n) + 1).filter((i) => i > 0) : [];
  if (s && (lo === undefined || hi === undefined)) {
    let a = Infinity, b = -Infinity;
    for (const r of s.rows) for (const i of idx) { const v = r[i]; if (v !== null) { a = Math.min(a, v); b = Math.max(b, v); } }
    if (a === Infinity) { a = 0; b = 1; }
    if (a === b) { a -= 1; b += 1; }
    if (lo === undefined) lo = a;
    if (hi === undefined) hi = b;
  }
  const x = (t) => L + (t - tStart) / WINDOW_S * (W - L - R);
  const y = (v) => T + (1 - (v - lo) / (hi - lo)) * (H - T - B);
  c.strokeStyle = "#2a313b"; c.fillStyle = "#889";
  for (let k = 0; k <= 4; k++) {
    const v = lo + (hi - lo) * k / 4;
    c.beginPath(); c.moveTo(L, y(v)); c.lineTo(W - R, y(v)); c.stroke();
    c.fillText(fmt(v, Math.abs(hi - lo) < 5 ? 2 : 0), 2, y(v) + 4);
  }
  for (let t = Math.ceil(tStart / 5) * 5; t <= tEnd; t += 5) c.fillText(`${Math.round(t - tEnd)} s`, x(t) - 10, H - 3);
  for (const h of opt.hlines || []) {
    c.strokeStyle = "#ccc"; c.setLineDash([4, 4]);
    c.beginPath(); c.moveTo(L, y(h.v)); c.lineTo(W - R, y(h.v)); c.stroke(); c.setLineDash([]);
    c.fillStyle = "#ccc"; c.fillText(h.label, W - R + 4, y(h.v) + 4);
  }
  for (const m of opt.marks || []) {
    if (m.t < tStart) continue;
    c.strokeStyle = "#fff"; c.beginPath(); c.moveTo(x(m.t), T); c.lineTo(x(m.t), H - B); c.stroke();
    c.fillStyle = "#fff"; c.fillText(m.label, x(m.t) + 3, T + 10);
  }
  if (!s) return;
  idx.forEach((i, k) => {
    c.strokeStyle = COLOURS[k % COLOURS.length]; c.lineWidth = 1.5; c.beginPath();
    let pen = false;
    for (const r of s.rows) {
      if (r[0] < tStart || r[i] === null) { pen = false; continue; }
      const px = x(r[0]), py = y(Math.min(hi, Math.max(lo, r[i])));
      if (pen) c.lineTo(px, py); else c.moveTo(px, py);
      pen = true;
    }
    c.stroke(); c.lineWidth = 1;
    c.fillStyle = COLOURS[k % COLOURS.length];
    c.fillText(s.cols[i - 1], W - R + 4, T + 12 + 13 * k);
  });
}

function drawTop() {
  const canvas = $("top"), c = ctxOf(canvas), W = canvas.width, H = canvas.height;
  const s = S.series.fingertips;
  const r = s && s.rows.length ? s.rows[s.rows.length - 1] : null;
  const span = 300;  // mm from the table centre shown at least; grows with the hand
  let ext = span;
  if (r) for (let f = 0; f < 5; f++) ext = Math.max(ext, Math.abs(r[1 + 3 * f]) * 1.1, Math.abs(r[2 + 3 * f]) * 1.1);
  const k = Math.min(W, H) / 2 / ext, cx = W / 2, cy = H / 2;
  c.strokeStyle = "#2a313b"; c.strokeRect(cx - span * k, cy - span * k, 2 * span * k, 2 * span * k);
  c.fillStyle = "#889"; c.fillText(`table (±${span} mm)`, 4, H - 4);
  c.beginPath(); c.moveTo(cx - 6, cy); c.lineTo(cx + 6, cy); c.moveTo(cx, cy - 6); c.lineTo(cx, cy + 6); c.stroke();
  if (!r) return;
  for (let f = 0; f < 5; f++) {
    const px = cx + r[1 + 3 * f] * k, py = cy - r[2 + 3 * f] * k, st = r[16 + f];
    c.strokeStyle = c.fillStyle = COLOURS[f];
    c.beginPath(); c.arc(px, py, 6, 0, 2 * Math.PI);
    if (st === 0) c.fill(); else c.stroke();
    if (st === 2) { c.beginPath(); c.moveTo(px - 8, py - 8); c.lineTo(px + 8, py + 8); c.moveTo(px + 8, py - 8); c.lineTo(px - 8, py + 8); c.stroke(); }
    c.fillText(`${FINGERS[f]}${st ? " (" + STATE_NAMES[st] + ")" : ""}`, px + 9, py + 4);
  }
}

// The haptic part: a hand whose fingers are coloured green (no pressure) to red (the largest).
function drawHand(colours) {
  const canvas = $("hand"), c = ctxOf(canvas);
  c.fillStyle = "#39404a"; c.fillRect(40, 110, 100, 80);
  const fingers = [[10, 120, 26, 55], [42, 30, 20, 82], [66, 18, 20, 94], [90, 28, 20, 84], [114, 48, 18, 64]];
  fingers.forEach(([x, y, w, h], i) => {
    c.fillStyle = "#39404a"; c.fillRect(x, y + 14, w, h);
    c.fillStyle = colours[i] || "#00ff00"; c.fillRect(x, y, w, 22);
    c.fillStyle = "#ccd"; c.fillText(FINGERS[i][0].toUpperCase(), x + w / 2 - 3, y + 36);
  });
}

function drawHistogram(servo) {
  const canvas = $("g-hist"), c = ctxOf(canvas), W = canvas.width, H = canvas.height;
  const pe = (servo && servo.period_error_us) || {};
  const bars = [["p50", pe.p50], ["p99", pe.p99], ["p99.9", pe["p99.9"]], ["max", pe.max]];
  const top = Math.log10(Math.max(10, ...bars.map((b) => b[1] || 0)) * 2);
  c.fillStyle = "#889"; c.fillText("period error (µs, log scale)", 4, 12);
  bars.forEach(([label, v], i) => {
    const bw = (W - 20) / bars.length - 10, x = 10 + i * (bw + 10);
    const h = v ? Math.max(1, Math.log10(Math.max(v, 1)) / top * (H - 34)) : 0;
    c.fillStyle = i ? "#d8a23a" : "#4aa3df"; c.fillRect(x, H - 16 - h, bw, h);
    c.fillStyle = "#ccd"; c.fillText(`${label} ${fmt(v, 0)}`, x, H - 4);
  });
}

function drawJoints(traj) {
  const canvas = $("g-joints"), c = ctxOf(canvas), W = canvas.width, H = canvas.height, L = 30, T = 6, B = 14;
  if (!traj) { c.fillStyle = "#889"; c.fillText("no response yet", 10, 20); return; }
  let lo = Infinity, hi = -Infinity;
  traj.mean.forEach((m, i) => m.forEach((v, j) => { const sd = 2 * traj.std[i][j]; lo = Math.min(lo, v - sd); hi = Math.max(hi, v + sd); }));
  traj.commanded.forEach((m) => m.forEach((v) => { lo = Math.min(lo, v); hi = Math.max(hi, v); }));
  const T0 = traj.t[traj.t.length - 1] || 1;
  const x = (t) => L + t / T0 * (W - L - 4), y = (v) => T + (1 - (v - lo) / (hi - lo || 1)) * (H - T - B);
  const nj = traj.mean[0] ? traj.mean[0].length : 0;
  for (let j = 0; j < nj; j++) {
    c.fillStyle = COLOURS[j] + "40"; c.beginPath();
    traj.t.forEach((t, i) => c.lineTo(x(t), y(traj.mean[i][j] + 2 * traj.std[i][j])));
    for (let i = traj.t.length - 1; i >= 0; i--) c.lineTo(x(traj.t[i]), y(traj.mean[i][j] - 2 * traj.std[i][j]));
    c.fill();
  }
  const elapsed = S.now - traj.t_start;
  for (let j = 0; j < nj; j++) {
    c.strokeStyle = COLOURS[j]; c.beginPath();
    traj.t.forEach((t, i) => { if (t <= elapsed) c.lineTo(x(t), y(traj.commanded[i][j])); });
    c.stroke();
  }
  c.strokeStyle = "#fff"; const xe = x(Math.min(elapsed, T0));
  c.beginPath(); c.moveTo(xe, T); c.lineTo(xe, H - B); c.stroke();
  c.fillStyle = "#889"; c.fillText(`${traj.gesture}: ${fmt(Math.min(elapsed, traj.duration_s))} / ${fmt(traj.duration_s)} s (rad)`, L, H - 2);
}

// -- panels -----------------------------------------------------------------------

function renderExplanation(st) {
  const e = st.explanation;
  if (e) {
    const what = e.event === "decision" ? `decided: ${e.gesture} (p = ${fmt(e.prob, 2)})`
      : e.event === "action" ? `doing: ${e.action}` : `done: ${e.gesture} ${e.action}`;
    $("explain-action").textContent = `#${e.n} ${what}`;
    $("explain-reason").textContent = e.reason ? `why: ${e.reason}` : "";
    $("explain-rejected").textContent = e.rejected && e.rejected.length ? `not: ${e.rejected.join("; ")}` : "";
    $("explain-pressure").textContent = "pressure at that moment: " +
      (e.pressure || []).map((p, i) => `${FINGERS[i][0]} ${fmt(p, 2)}`).join(" ");
    $("explain-action").dataset.n = e.n;
  }
  drawHand(st.haptic ? st.haptic.colour : []);
}

function renderIntent(st) {
  const it = st.intent || { classes: [] };
  $("intent-decoder").textContent = it.decoder ? `(${it.decoder}${it.decoder === "gep" ? ", grammar posterior" : ""})` : "";
  const stream = S.series.posterior ? "posterior" : "intent";
  const marks = S.decisions.map((d) => ({ t: d.t, label: d.gesture }));
  lineGraph($("g-intent"), stream, it.classes, { min: 0, max: 1, marks: marks,
    hlines: it.threshold ? [{ v: it.threshold, label: `threshold ${it.threshold}` }] : [] });
  $("gep-parse").textContent = it.parse && it.parse.length ? it.parse.join(" ") : "–";
  const nxt = Object.entries(it.next || {}).sort((a, b) => b[1] - a[1]);
  $("gep-next").textContent = nxt.length ? nxt.map(([k, v]) => `${k} ${fmt(v, 2)}`).join(" · ") : "–";
}

function renderServo(st) {
  const sv = st.servo || {};
  $("servo-counts").textContent = `ticks ${sv.ticks ?? "–"} · deadline misses ${sv.deadline_misses ?? "–"}` +
    ` · stalls ${sv.stalls ?? "–"} · lateness p99 ${fmt(sv.lateness_us && sv.lateness_us.p99, 0)} µs` +
    (st.running ? " · RUNNING" : "");
  drawHistogram(sv);
  drawJoints(st.trajectory);
}

function renderLink() {
  const s = S.series.link;
  const r = s && s.rows.length ? s.rows[s.rows.length - 1] : null;
  const rows = r ? s.cols.map((n, i) => `<tr><td>${n}</td><td class="v">${fmt(r[i + 1], 2)}</td></tr>`) : [];
  $("link").innerHTML = rows.join("");
  const cols = S.side === "robot" ? ["frames_hz", "latency_ms"] : ["glove_hz", "mocap_hz"];
  lineGraph($("g-link"), "link", cols);
}

function renderSensors() {
  const names = Object.keys(S.streams).filter((n) => n.startsWith("sensor."));
  $("sensor-legend").textContent = names.length ? names.join(", ") : "no [[sensors]] configured";
  if (names.length) lineGraph($("g-sensors"), names[0], S.streams[names[0]].columns);
}

function render() {
  const st = S.state || {};
  const pcols = S.streams.pressure ? S.streams.pressure.columns.filter((c) => FINGERS.includes(c)) : FINGERS;
  lineGraph($("g-pressure"), "pressure", pcols, { min: 0, max: 255 });
  drawTop();
  renderLink();
  if (S.side === "robot") { renderExplanation(st); renderIntent(st); renderServo(st); }
  else renderSensors();
  $("summary").textContent = `${S.pushes} pushes · ` +
    Object.entries(S.rows).map(([k, v]) => `${k} ${v}`).join(" · ");
}

function updateCsvLink() {
  const name = $("csv-stream").value, min = $("csv-minutes").value;
  $("csv-link").href = `/api/csv?stream=${encodeURIComponent(name)}&minutes=${encodeURIComponent(min)}`;
}

function onHello(m) {
  S.side = m.side; S.streams = m.streams;
  $("side").textContent = m.side;
  $("capture-link").style.display = m.capture ? "" : "none";
  document.querySelectorAll("[data-side]").forEach((el) => el.classList.toggle("hidden", el.dataset.side !== m.side));
  const sel = $("csv-stream");
  sel.innerHTML = Object.keys(m.streams).map((n) => `<option>${n}</option>`).join("");
  updateCsvLink();
}

function onMessage(m) {
  if (m.type === "hello") onHello(m);
  for (const [name, rows] of Object.entries(m.rows || {})) addRows(name, rows);
  addEvents(m.events || []);
  S.state = m.state || {};
  S.now = m.t || Math.max(0, ...Object.values(S.series).map((s) => s.rows.length ? s.rows[s.rows.length - 1][0] : 0));
  if (m.type === "push") S.pushes++;
  render();
}

function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.onopen = () => { $("conn").textContent = "live"; $("conn").className = "ok"; };
  ws.onmessage = (ev) => onMessage(JSON.parse(ev.data));
  ws.onclose = () => { $("conn").textContent = "disconnected, retrying"; $("conn").className = "bad"; setTimeout(connect, 2000); };
}

$("csv-stream").addEventListener("change", updateCsvLink);
$("csv-minutes").addEventListener("input", updateCsvLink);
connect();
