// The operator's page: plain JS, no build step, nothing fetched from elsewhere.
// State arrives on the WebSocket /ws (RigView.snapshot()); images are loaded from
// /api/image/<camera> when the snapshot announces a new one; actions go to /api/control.
"use strict";

const $ = (id) => document.getElementById(id);
const ui = {
  state: null,          // the last snapshot
  info: null,           // /api/info
  token: null,          // the page's token (from the address's #token=...)
  marks: {},            // camera -> [u, v], the operator's clicks (image pixels)
  markedHow: {},        // camera -> "clicked" | "confirmed" (a suggestion taken)
  markedIn: null,       // the camera clicked first: the others get its suggestions
  suggestions: {},      // camera -> {line, point_px, curve_px, reason}, from /api/suggest
  suggesting: false,    // a /api/suggest is under way
  tiles: {},            // camera -> DOM parts
  stopClickMs: null,    // epoch ms of the STOP click (event time)
  stopSentNs: null,     // what the server says it sent
  log: [],              // what the page did, for tests
};
window.eyefuse = ui;

// --- the token: from the fragment, kept for this tab, removed from the address -----------
(function takeToken() {
  const m = location.hash.match(/token=([^&]+)/);
  if (m) {
    sessionStorage.setItem("eyefuse-token", decodeURIComponent(m[1]));
    history.replaceState(null, "", location.pathname + location.search);
  }
  ui.token = sessionStorage.getItem("eyefuse-token");
})();

function headers() {
  const h = { "Content-Type": "application/json" };
  if (ui.token) h["X-Eyefuse-Token"] = ui.token;
  return h;
}

async function post(path, body) {
  const r = await fetch(path, { method: "POST", headers: headers(), body: JSON.stringify(body) });
  let data = {};
  try { data = await r.json(); } catch (e) { data = { error: `HTTP ${r.status}` }; }
  if (!r.ok) notice(data.error || `HTTP ${r.status}`, true);
  return data;
}

function notice(text, bad) {
  const n = $("notice");
  n.textContent = text;
  n.className = bad ? "bad" : "";
  ui.log.push(text);
}

const fmt = (x, d = 2) => (x === null || x === undefined ? "–" : Number(x).toFixed(d));
const vec = (v, d = 1) => (v ? "(" + v.map((x) => fmt(x, d)).join(", ") + ")" : "–");

// --- the camera tiles ----------------------------------------------------------------------
function tile(name) {
  if (ui.tiles[name]) return ui.tiles[name];
  const el = document.createElement("div");
  el.className = "tile";
  el.dataset.camera = name;
  el.innerHTML = `<div class="head"><b>${name}</b><span class="presence"></span>
    <span class="cal"></span><span class="use"></span><span class="weight"></span></div>
    <div class="frame"><img alt="${name}"><canvas></canvas><div class="gone hidden"></div></div>
    <div class="foot"></div>`;
  $("tiles").appendChild(el);
  const t = {
    el, name, img: el.querySelector("img"), canvas: el.querySelector("canvas"),
    gone: el.querySelector(".gone"), foot: el.querySelector(".foot"),
    presence: el.querySelector(".presence"), use: el.querySelector(".use"),
    weight: el.querySelector(".weight"), frame: el.querySelector(".frame"),
    cal: el.querySelector(".cal"),
    seq: -1, loading: false, size: [0, 0],
  };
  t.img.addEventListener("load", () => {
    t.loading = false;
    t.size = [t.img.naturalWidth, t.img.naturalHeight];
    t.frame.style.aspectRatio = `${t.size[0]} / ${t.size[1]}`;
    t.el.dataset.loadedSeq = String(t.loadingSeq);
    draw(t);
  });
  t.img.addEventListener("error", () => { t.loading = false; });
  t.frame.addEventListener("click", (ev) => mark(t, ev));
  t.foot.addEventListener("click", (ev) => {
    if (ev.target.dataset && ev.target.dataset.confirm) confirmSuggestion(t.name);
  });
  ui.tiles[name] = t;
  return t;
}

function imageSize(t, cam) {
  if (t.size[0]) return t.size;
  if (cam && cam.size && cam.size[0]) return cam.size;
  return null;
}

function mark(t, ev) {
  const size = imageSize(t, camera(t.name));
  if (!size || !markingOpen()) return;
  const r = t.frame.getBoundingClientRect();
  const u = ((ev.clientX - r.left) / r.width) * size[0];
  const v = ((ev.clientY - r.top) / r.height) * size[1];
  ui.marks[t.name] = [Math.round(u * 10) / 10, Math.round(v * 10) / 10];
  ui.markedHow[t.name] = "clicked";
  if (!ui.markedIn || ui.markedIn === t.name) {  // the one view: suggest in the others
    ui.markedIn = t.name;
    for (const k of Object.keys(ui.marks)) if (ui.markedHow[k] === "confirmed") { delete ui.marks[k]; delete ui.markedHow[k]; }
    suggest(t.name, ui.marks[t.name]);
  } else {
    delete ui.suggestions[t.name];  // clicked here instead of its suggestion
  }
  refresh();
}

// One-view marking (ui.marking): what a click suggests in the other views.
async function suggest(name, px) {
  ui.suggestions = {};
  ui.suggesting = true;
  refresh();
  const data = await post("/api/suggest", { camera: name, px });
  ui.suggesting = false;
  if (ui.markedIn !== name) { refresh(); return; }  // cleared meanwhile
  for (const [other, s] of Object.entries(data.suggestions || {})) {
    if (ui.markedHow[other] !== "clicked") ui.suggestions[other] = { ...s, from: name };
  }
  ui.log.push(`suggestions from ${name}: ` + JSON.stringify(data.suggestions || data.error || {}));
  refresh();
  Object.values(ui.tiles).forEach(draw);
}

function confirmSuggestion(name) {
  const s = ui.suggestions[name];
  if (!s || !s.point_px || !markingOpen()) return;
  ui.marks[name] = [s.point_px[0], s.point_px[1]];
  ui.markedHow[name] = "confirmed";
  refresh();
}

function confirmable() {
  return Object.keys(ui.suggestions).filter((n) => ui.suggestions[n].point_px && !ui.marks[n]);
}

function camera(name) {
  return ui.state ? ui.state.cameras.find((c) => c.name === name) : null;
}

function circle(g, x, y, r, colour, width = 2) {
  g.strokeStyle = colour; g.lineWidth = width;
  g.beginPath(); g.arc(x, y, r, 0, 2 * Math.PI); g.stroke();
}

function cross(g, x, y, r, colour, width = 2) {
  g.strokeStyle = colour; g.lineWidth = width;
  g.beginPath(); g.moveTo(x - r, y - r); g.lineTo(x + r, y + r);
  g.moveTo(x - r, y + r); g.lineTo(x + r, y - r); g.stroke();
}

function draw(t) {
  const cam = camera(t.name);
  const c = t.canvas, g = c.getContext("2d");
  if (c.width !== c.clientWidth || c.height !== c.clientHeight) {
    c.width = c.clientWidth; c.height = c.clientHeight;
  }
  g.clearRect(0, 0, c.width, c.height);
  const size = imageSize(t, cam);
  if (!size) return;
  const sx = c.width / size[0], sy = c.height / size[1];
  const at = (p) => [p[0] * sx, p[1] * sy];
  const pts = cam ? cam.points : {};
  if (pts.target && pts.target.valid) circle(g, ...at([pts.target.u, pts.target.v]), 9, "#3fdc5a");
  if (pts.tool && pts.tool.valid) circle(g, ...at([pts.tool.u, pts.tool.v]), 7, "#ff9a2e");
  if (cam && cam.goal_px && cam.goal_px[0] !== null) cross(g, ...at(cam.goal_px), 7, "#ff4fd8");
  const s = ui.suggestions[t.name];
  if (s && s.curve_px && s.curve_px.length > 1) {  // the epipolar line through the lens
    g.setLineDash([6, 4]); g.strokeStyle = "#3fc1e0"; g.lineWidth = 1.5; g.beginPath();
    s.curve_px.forEach((p, i) => (i ? g.lineTo(...at(p)) : g.moveTo(...at(p))));
    g.stroke(); g.setLineDash([]);
  } else if (s && s.line) {  // a·u + b·v + c = 0 across the image
    const [a, b, cc] = s.line;
    g.setLineDash([6, 4]); g.strokeStyle = "#3fc1e0"; g.beginPath();
    if (Math.abs(b) > Math.abs(a)) {
      g.moveTo(0, (-cc / b) * sy); g.lineTo(c.width, (-(cc + a * size[0]) / b) * sy);
    } else {
      g.moveTo((-cc / a) * sx, 0); g.lineTo((-(cc + b * size[1]) / a) * sx, c.height);
    }
    g.stroke(); g.setLineDash([]);
  }
  if (s && s.point_px) {  // the suggested point: a dashed ring and a dot, to confirm
    g.setLineDash([3, 3]); circle(g, ...at(s.point_px), 16, "#3fc1e0", 2); g.setLineDash([]);
    g.fillStyle = "#3fc1e0"; g.beginPath(); g.arc(...at(s.point_px), 2.5, 0, 2 * Math.PI); g.fill();
  }
  const m = ui.marks[t.name];
  if (m) {
    const [x, y] = at(m);
    g.strokeStyle = "#3fc1e0"; g.lineWidth = 2; g.beginPath();
    g.moveTo(x - 14, y); g.lineTo(x - 4, y); g.moveTo(x + 4, y); g.lineTo(x + 14, y);
    g.moveTo(x, y - 14); g.lineTo(x, y - 4); g.moveTo(x, y + 4); g.lineTo(x, y + 14); g.stroke();
  }
}

function escapeHtml(text) {
  return String(text).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));
}

function setText(el, text) {
  if (el.textContent !== text) el.textContent = text;
}

function updateTile(cam) {
  const t = tile(cam.name);
  // redraw only what changed: a tile's text and overlay cost the browser's CPU, which a
  // simulated rig shares with the servo (bench_ui.py)
  if (cam.image_seq >= 0 && cam.image_seq !== t.seq && !t.loading) {
    t.seq = cam.image_seq; t.loading = true; t.loadingSeq = cam.image_seq;
    t.img.src = `/api/image/${encodeURIComponent(cam.name)}?seq=${cam.image_seq}`;
  }
  const { silent_s, ...shown } = cam;
  const lostFor = cam.presence === "lost" ? Math.round(silent_s) : 0;
  const survey = ui.state.survey;
  const cal = survey && survey.stage === "done" ? survey.cameras[cam.name] || null : null;
  const sig = JSON.stringify([shown, lostFor, ui.marks[cam.name] || null, ui.markedHow[cam.name] || null,
    ui.suggestions[cam.name] || null, cal, ui.suggesting && ui.markedIn !== cam.name, markingOpen()]);
  if (sig === t.sig) return;
  t.sig = sig;
  t.el.dataset.presence = cam.presence;
  t.el.classList.toggle("lost", cam.presence === "lost");
  t.el.classList.toggle("marked", !!ui.marks[cam.name]);
  setText(t.presence, { live: "live", lost: "LOST", quiet: "idle", waiting: "waiting" }[cam.presence] || cam.presence);
  t.presence.title = cam.presence === "quiet" ? "no camera sends: the servo asks for no frames" : "";
  t.presence.className = "presence " + (cam.presence === "live" ? "ok" : cam.presence === "lost" ? "bad" : "");
  t.use.textContent = cam.state ? cam.state.replace("_", " ") : "";
  t.use.className = "use state-" + (cam.state || "none");
  t.weight.textContent = cam.weight === null ? "" : `w ${fmt(cam.weight, 3)}`;
  t.cal.textContent = cal ? (cal.reason ? "not calibrated" : `calibrated ${fmt(cal.rms_px, 2)} px`) : "";
  t.cal.title = cal ? cal.reason || `tool seen in ${cal.seen} survey frames; reprojection rms` : "";
  t.cal.className = "cal " + (cal ? (cal.reason ? "bad" : "ok") : "");
  t.el.dataset.calibrated = cal ? String(!cal.reason) : "";
  const lost = cam.presence === "lost";
  t.gone.classList.toggle("hidden", !lost);
  if (lost) t.gone.textContent = `CAMERA LOST\nnothing for ${fmt(cam.silent_s, 0)} s`;
  const p = cam.points || {};
  const px = (q) => (q && q.valid ? `(${fmt(q.u, 1)}, ${fmt(q.v, 1)})` : "not seen");
  const m = ui.marks[cam.name];
  const how = ui.markedHow[cam.name] === "confirmed" ? "confirmed suggestion" : "clicked";
  const s = ui.suggestions[cam.name];
  let line = "";
  if (m) line = `<br>marked target (${fmt(m[0], 1)}, ${fmt(m[1], 1)}) · ${how}`;
  else if (ui.suggesting && ui.markedIn && ui.markedIn !== cam.name) line = "<br>finding the target along the epipolar line…";
  else if (s && s.point_px && markingOpen()) {
    line = `<br><span class="suggest">suggested (${fmt(s.point_px[0], 1)}, ${fmt(s.point_px[1], 1)}) from ${s.from}</span>` +
      `<button data-confirm="1" class="confirm">confirm</button> or click the target here`;
  } else if (s && s.reason) line = `<br><span class="suggest refused">refused: ${escapeHtml(s.reason)}</span> — click the target here`;
  t.el.dataset.suggestion = s ? (s.point_px ? "point" : "refused") : "";
  t.foot.innerHTML = `tool ${px(p.tool)} · target ${px(p.target)}` +
    (cam.goal_px && cam.goal_px[0] !== null ? ` · goal (${fmt(cam.goal_px[0], 1)}, ${fmt(cam.goal_px[1], 1)})` : "") + line;
  draw(t);
}

// --- the servo panel, the plot and the path ----------------------------------------------
function plot(history) {
  const sig = history.length + ":" + JSON.stringify(history[history.length - 1] || null);
  if (sig === plot.sig) return;
  plot.sig = sig;
  const c = $("plot"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  const pts = history.filter((h) => h.error_mm !== null && h.error_mm > 0);
  if (!pts.length) return;
  const L = 36, R = 8, T = 8, B = 20, W = c.width - L - R, H = c.height - T - B;
  const n = Math.max(...pts.map((h) => h.iteration), 2);
  const vals = pts.flatMap((h) => [h.error_mm, ...(h.sigma_mm ? [h.sigma_mm] : [])]);
  const lo = Math.log10(Math.max(Math.min(...vals), 1e-3)) , hi = Math.log10(Math.max(...vals)) + 0.1;
  const x = (i) => L + (i / n) * W;
  const y = (v) => T + H - ((Math.log10(Math.max(v, 1e-3)) - lo) / Math.max(hi - lo, 0.5)) * H;
  g.strokeStyle = "#445"; g.fillStyle = "#889"; g.font = "10px sans-serif";
  for (let d = Math.floor(lo); d <= Math.ceil(hi); d++) {
    const v = 10 ** d; if (y(v) < T || y(v) > T + H) continue;
    g.beginPath(); g.moveTo(L, y(v)); g.lineTo(L + W, y(v)); g.stroke();
    g.fillText(v >= 1 ? String(v) : v.toPrecision(1), 2, y(v) + 3);
  }
  g.fillText("iteration " + n, L + W - 60, c.height - 5);
  const line = (key, colour) => {
    g.strokeStyle = colour; g.lineWidth = 2; g.beginPath();
    let first = true;
    for (const h of pts) { if (!h[key]) continue; const p = [x(h.iteration), y(h[key])];
      if (first) { g.moveTo(...p); first = false; } else g.lineTo(...p); }
    g.stroke();
  };
  line("sigma_mm", "#7a8cff"); line("error_mm", "#ffd24a");
  g.fillStyle = "#ffd24a"; g.fillText("|d_e|", L + 4, T + 10);
  g.fillStyle = "#7a8cff"; g.fillText("σ", L + 40, T + 10);
}

function path(state) {
  const sig = `${state.robot.positions.length}:${state.history.length}:${state.servo ? state.servo.phase : ""}`;
  if (sig === path.sig) return;
  path.sig = sig;
  const c = $("path"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  const reported = state.robot.positions.filter((p) => p[0] !== null);
  const commanded = state.history.filter((h) => h.position_mm[0] !== null && h.command_mm[0] !== null)
    .map((h) => h.position_mm.map((v, i) => v + h.command_mm[i]));
  const goal = state.servo && state.servo.goal_mm[0] !== null ? state.servo.goal_mm : null;
  const all = [...reported, ...commanded, ...(goal ? [goal] : [])];
  if (!all.length) return;
  const xs = all.map((p) => p[0]), ys = all.map((p) => p[1]);
  const pad = 10, cx = (Math.min(...xs) + Math.max(...xs)) / 2, cy = (Math.min(...ys) + Math.max(...ys)) / 2;
  const span = Math.max(Math.max(...xs) - Math.min(...xs), Math.max(...ys) - Math.min(...ys), 10) * 1.15;
  const k = Math.min(c.width - 2 * pad, c.height - 2 * pad) / span;
  const P = (p) => [c.width / 2 + (p[0] - cx) * k, c.height / 2 - (p[1] - cy) * k];
  g.strokeStyle = "#7fd67f"; g.lineWidth = 1.5; g.beginPath();
  reported.forEach((p, i) => (i ? g.lineTo(...P(p)) : g.moveTo(...P(p)))); g.stroke();
  g.fillStyle = "#ffd24a";
  for (const p of commanded) { const [a, b] = P(p); g.fillRect(a - 2, b - 2, 4, 4); }
  if (goal) cross(g, ...P(goal), 6, "#ff4fd8");
  g.fillStyle = "#889"; g.font = "10px sans-serif";
  g.fillText(`reported (green), commanded (yellow), goal (magenta); ${span.toFixed(0)} mm across`, 4, c.height - 4);
}

function markingOpen() {
  const s = ui.state && ui.state.servo;
  return !s || s.phase === "waiting";
}

function refresh() {
  const st = ui.state;
  if (!st) return;
  $("rig-name").textContent = st.rig;
  st.cameras.forEach(updateTile);
  const s = st.servo;
  setText($("phase"), s ? s.phase.replace("_", " ") : "no servo yet");
  $("phase").dataset.phase = s ? s.phase : "";
  setText($("iteration"), s ? String(s.iteration) : "–");
  $("error").textContent = s && s.error_norm_mm !== null
    ? `${fmt(s.error_norm_mm)} mm` + (s.sigma_mm !== null ? ` ± ${fmt(s.sigma_mm)} mm` : " (no covariance)") : "–";
  $("error-vec").textContent = s ? vec(s.error_mm, 2) : "–";
  $("position").textContent = s ? vec(s.position_mm) : "–";
  $("command").textContent = s ? vec(s.command_mm, 2) : "–";
  $("message").textContent = s && s.message ? s.message : "–";
  const r = st.robot;
  $("robot").textContent = r.status ? `${r.status}${r.reason ? ": " + r.reason : ""}` : "no robot yet";
  $("robot").dataset.status = r.status || "";
  plot(st.history);
  path(st);
  // the actions
  const can = ui.info && ui.info.has_key && ui.info.authorised;
  const waiting = s && s.phase === "waiting";
  const moving = s && !["waiting", "done", "paused", "survey"].includes(s.phase);
  $("start").disabled = !(can && waiting);
  $("pause").disabled = !(can && moving);
  $("resume").disabled = !(can && s && s.phase === "paused");
  $("stop").disabled = !can;
  $("clear-marks").disabled = !Object.keys(ui.marks).length || !markingOpen();
  const sv = st.survey;
  const surveying = sv && sv.stage === "moving";
  $("survey").disabled = !(can && waiting && sv && ["available", "done", "failed"].includes(sv.stage) && sv.steps > 0);
  $("survey").textContent = sv && sv.stage === "done" ? "SURVEY again" : "SURVEY";
  $("start").disabled = $("start").disabled || !!surveying;
  $("confirm-all").disabled = !(markingOpen() && confirmable().length);
  const info = $("survey-info");
  info.className = sv ? sv.stage : "";
  info.dataset.stage = sv ? sv.stage : "none";
  if (!sv) info.textContent = "no survey: this servo makes none (started without --survey-mm): click the target in each camera";
  else if (sv.stage === "available") info.textContent = `survey available: ${sv.steps} frames at the corners of a box around the tool (the arm moves: free space needed); SURVEY, then click the target in one view`;
  else if (sv.stage === "moving") info.textContent = `survey: frame ${sv.step} of ${sv.steps} — the arm is moving`;
  else if (sv.stage === "failed") info.textContent = `survey failed: ${sv.reason} — click the target in each camera`;
  else {
    const cams = Object.entries(sv.cameras);
    const ok = cams.filter(([, c]) => !c.reason).map(([n]) => n);
    const bad = cams.filter(([, c]) => c.reason).map(([n, c]) => `${n} (${c.reason})`);
    info.textContent = `survey done: ${ok.length ? ok.join(", ") + " calibrated" : "no camera calibrated"}` +
      (bad.length ? `; not calibrated: ${bad.join("; ")} — click the target there` : "") +
      (ok.length >= 2 ? "; click the target in one calibrated view and confirm the others" : "");
  }
  const named = st.cameras.map((c) => c.name);
  const done = named.filter((n) => ui.marks[n]);
  $("marks-info").textContent = markingOpen()
    ? `target marked in ${done.length}/${named.length}` +
      (done.length < named.length ? (ui.markedIn ? ": confirm the suggestions or click the target in the others"
        : ": click it in one image (unmarked cameras mark it automatically)") : "")
    : `target marked in ${done.join(", ") || "no camera (automatic)"}`;
  // the halt and its confirmation
  const h = st.halt, box = $("halt");
  if (h.sent_ns) {
    box.classList.remove("hidden");
    const conf = h.confirmed_ns;
    box.classList.toggle("confirmed", !!conf);
    box.dataset.confirmedNs = conf || "";
    if (conf && ui.stopClickMs && !ui.confirmShownMs) {
      ui.confirmShownMs = performance.timeOrigin + performance.now();
    }
    const fromClick = conf && ui.stopClickMs ? (conf / 1e6 - ui.stopClickMs).toFixed(1) : null;
    const fromSend = conf ? ((conf - h.sent_ns) / 1e6).toFixed(1) : null;
    box.textContent = conf
      ? `ROBOT HALTED — confirmed by the robot node ${fromClick !== null ? fromClick + " ms after the click" : fromSend + " ms after the halt was sent"}` +
        `; moves executed since: ${h.moves_after}`
      : "STOP sent to the robot node — waiting for its confirmation…";
  }
}

// --- the actions ---------------------------------------------------------------------------
$("stop").addEventListener("click", async (ev) => {
  ui.stopClickMs = performance.timeOrigin + ev.timeStamp;
  ui.confirmShownMs = null;
  if (ui.ws && ui.ws.readyState === WebSocket.OPEN) {  // the open socket: no new request
    ui.ws.send(JSON.stringify({ action: "stop", token: ui.token }));
    return;
  }
  const data = await post("/api/control", { action: "stop" });
  if (data.ok) ui.stopSentNs = data.sent_ns;
  refresh();
});
document.addEventListener("keydown", (ev) => {
  if (ev.key === "Escape" && !$("stop").disabled) $("stop").click();
});
$("start").addEventListener("click", async () => {
  const data = await post("/api/control", { action: "start", marks: ui.marks });
  if (data.ok) notice("start sent" + (Object.keys(ui.marks).length ? " with the marks" : ""));
});
$("pause").addEventListener("click", () => post("/api/control", { action: "pause" }));
$("resume").addEventListener("click", () => post("/api/control", { action: "resume" }));
$("clear-marks").addEventListener("click", () => {
  ui.marks = {}; ui.markedHow = {}; ui.markedIn = null; ui.suggestions = {}; refresh();
  Object.values(ui.tiles).forEach(draw);
});
$("confirm-all").addEventListener("click", () => confirmable().forEach(confirmSuggestion));
$("survey").addEventListener("click", async () => {
  ui.marks = {}; ui.markedHow = {}; ui.markedIn = null; ui.suggestions = {};  // new models
  const data = await post("/api/control", { action: "survey" });
  if (data.ok) notice("survey asked for: the arm will move");
});

// --- the live link -------------------------------------------------------------------------
async function loadInfo() {
  const r = await fetch("/api/info", { headers: headers() });
  ui.info = await r.json();
  $("rig-name").textContent = ui.info.rig;
  $("rig-endpoints").textContent = ui.info.endpoints.length ? "via " + ui.info.endpoints.join(", ") : "";
  const rights = $("rights");
  if (!ui.info.has_key) { rights.textContent = "view only: this page has no rig key"; rights.className = "bad"; }
  else if (!ui.info.authorised) { rights.textContent = "view only: open the page with its token (#token=…)"; rights.className = "bad"; }
  else { rights.textContent = "control enabled"; rights.className = "ok"; }
}

function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.onopen = () => { $("link").textContent = "live"; $("link").className = "ok"; };
  ui.ws = ws;
  ws.onmessage = (ev) => {
    const data = JSON.parse(ev.data);
    if (data.type === "stopped") { ui.stopSentNs = data.sent_ns; return; }
    if (data.type === "error") { notice(data.error, true); return; }
    ui.state = data; refresh();
  };
  ws.onclose = () => {
    $("link").textContent = "disconnected — retrying"; $("link").className = "bad";
    setTimeout(connect, 1000);
  };
}

window.addEventListener("resize", () => Object.values(ui.tiles).forEach(draw));
loadInfo().then(connect);
