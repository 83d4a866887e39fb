// The page: draws the arm, turns the mouse into the target, runs the loop of rhnc.js at the control period,
// and offers window.rhnc (ready, control, setTarget, state, load, step, pause) for scripts and tests.
import { Loop, Policy, makeArm, makePlant } from "./rhnc.js";

const $ = (id) => document.getElementById(id);
const canvas = $("arm"), ctx = canvas.getContext("2d");
const TRAIL_S = 2.0, PLOT_S = 5.0;

// ---------- seeded randomness for the scripted targets and the measurement noise ----------

function mulberry32(seed) {
  return () => {
    seed = (seed + 0x6d2b79f5) | 0;
    let t = Math.imul(seed ^ (seed >>> 15), 1 | seed);
    t = (t + Math.imul(t ^ (t >>> 7), 61 | t)) ^ t;
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}
const gauss = (rand) => Math.sqrt(-2 * Math.log(1 - rand())) * Math.cos(2 * Math.PI * rand());
const unit = (rand, n) => { const d = Array.from({ length: n }, () => gauss(rand)); const s = Math.hypot(...d); return d.map((v) => v / s); };
const inBall = (rand, c, r) => { const u = unit(rand, c.length), k = r * rand() ** (1 / c.length); return c.map((v, i) => v + k * u[i]); };

/** Scripted target motions like rhnc.online.targets' (lissajous, jumps, turns), generated step by step. */
function makeScript(kind, center, radius, speed, seed, t0) {
  const rand = mulberry32(seed), nc = center.length;
  if (kind === "lissajous") {
    const [a, b] = [[1, 2], [3, 2], [3, 4], [5, 4], [2, 3]][Math.floor(rand() * 5)];
    const w = [a, b, (a + b) / 2].slice(0, nc).map((v) => (speed / radius / Math.max(a, b)) * v);
    const phase = center.map(() => 2 * Math.PI * rand());
    return (t) => center.map((c, i) => c + (radius / Math.sqrt(nc)) * Math.sin(w[i] * (t - t0) + phase[i]));
  }
  let p = inBall(rand, center, radius), v = kind === "turns" ? unit(rand, nc).map((x) => speed * x) : null;
  let next = t0 + (kind === "jumps" ? 1 + rand() : -0.8 * Math.log(1 - rand())), last = t0;
  return (t) => {
    if (kind === "jumps") {
      if (t >= next) { p = inBall(rand, center, radius); next = t + 1 + rand(); }
      return p.slice();
    }
    if (t >= next) { v = unit(rand, nc).map((x) => speed * x); next = t - 0.8 * Math.log(1 - rand()); }
    const d = p.map((x, i) => x - center[i]), dist = Math.hypot(...d);
    const vd = v.reduce((s, x, i) => s + x * d[i], 0);
    if (dist > radius && vd > 0) v = v.map((x, i) => x - (2 * vd / (dist * dist)) * d[i]);  // reflect into the ball
    const dt = t - last; last = t;
    p = p.map((x, i) => x + dt * v[i]);
    return p.slice();
  };
}

// ---------- views: world coordinates to canvas pixels ----------

/** A pane showing world axes (h, v) of the arm's frame; sh, sv the screen directions (+1 right/down). */
function pane(rect, h, v, sh, sv, box, label) {
  const [x, y, w, hgt] = rect, pad = 18;
  const spanH = box.max[h] - box.min[h], spanV = box.max[v] - box.min[v];
  const k = Math.min((w - 2 * pad) / spanH, (hgt - 2 * pad) / spanV);
  const ch = 0.5 * (box.max[h] + box.min[h]), cv = 0.5 * (box.max[v] + box.min[v]);
  return {
    rect, h, v, label, k,
    toScreen: (P) => [x + w / 2 + sh * k * (P[h] - ch), y + hgt / 2 + sv * k * (P[v] - cv)],
    toWorld: (px, py) => [ch + sh * (px - x - w / 2) / k, cv + sv * (py - y - hgt / 2) / k],
    lo: [ch - (w / 2 - pad) / k, cv - (hgt / 2 - pad) / k], hi: [ch + (w / 2 - pad) / k, cv + (hgt / 2 - pad) / k],
    contains: (px, py) => px >= x && px <= x + w && py >= y && py <= y + hgt,
  };
}

function boundsOf(points, extra) {
  const n = points[0].length, min = Array(n).fill(Infinity), max = Array(n).fill(-Infinity);
  for (const p of points) for (let i = 0; i < n; i++) { min[i] = Math.min(min[i], p[i]); max[i] = Math.max(max[i], p[i]); }
  return { min: min.map((v) => v - extra), max: max.map((v) => v + extra) };
}

/** The reachable set of the planar arm: the image of the joint box's boundary (no singular point inside). */
function planarBoundary(arm) {
  const [a0, e0] = arm.qMin, [a1, e1] = arm.qMax, pts = [], N = 64;
  const edge = (f) => { for (let i = 0; i < N; i++) pts.push(arm.position(f(i / N))); };
  edge((s) => [a0 + s * (a1 - a0), e0]); edge((s) => [a1, e0 + s * (e1 - e0)]);
  edge((s) => [a1 - s * (a1 - a0), e1]); edge((s) => [a0, e1 - s * (e1 - e0)]);
  return pts;
}

function makeViews(arm) {
  const W = canvas.width, H = canvas.height;
  if (arm.nc === 2) {
    const boundary = planarBoundary(arm);
    return { panes: [pane([0, 0, W, H], 0, 1, 1, -1, boundsOf([...boundary, [0, 0]], 0.02), "top view (x, y)")], boundary };
  }
  // Seen from behind and from above, forward up. iCub's root frame: x backwards, y to the right, z up;
  // a URDF robot's base frame (REP 103): x forward, y to the left, z up.
  const f = arm.xForward ? -1 : 1;
  const box = boundsOf([...arm.tableP, ...arm.linkPoints(arm.qHome)], 0.03);
  return {
    panes: [pane([0, 0, W / 2, H], 1, 2, f, -1, box, "seen from behind (y, z)"),
      pane([W / 2, 0, W / 2, H], 1, 0, f, f, box, "seen from above (y, x; forward is up)")],
    boundary: null,
  };
}

// ---------- state ----------

const sim = { list: [], name: null, loop: null, arm: null, cfg: null, policy: null, views: null, background: null,
  target: null, goal: null, u: null, source: "mouse", script: null, paused: false, seed: 1,
  faults: { noise: 0, extra_delay_steps: 0, servo_tau_scale: 1 }, trail: [], history: [], stepMs: [] };
let rand = mulberry32(7);

function plant() {
  return makePlant(sim.arm, sim.cfg, { extra_delay_steps: sim.faults.extra_delay_steps, servo_tau_scale: sim.faults.servo_tau_scale });
}

function reset() {
  sim.loop = new Loop(sim.policy, sim.arm, sim.cfg, { plant: plant() });
  sim.target = sim.arm.position(sim.arm.qHome);
  sim.goal = sim.target.slice(); sim.u = Array(sim.arm.nc).fill(0);
  sim.trail = []; sim.history = []; sim.stepMs = [];
  startScript();
  rand = mulberry32(7);
}

function startScript() {
  sim.script = sim.source === "mouse" ? null : makeScript(sim.source, sim.arm.workspaceCenter, sim.arm.workspaceRadius,
    sim.cfg.track.target_speed, sim.seed++, sim.loop.time);
}

/** Swap the plant for one with the faults now dialled in, keeping the joints where they are. */
function applyFaults() {
  const old = sim.loop.plant, next = plant();
  next.reset(old.q, old.qd);
  sim.loop.plant = next;
}

function stepOnce() {
  const loop = sim.loop, t = loop.time;
  if (sim.script) sim.target = sim.script(t);
  const meas = sim.target.map((v) => v + sim.faults.noise * gauss(rand));
  const { goal, ee, u, elapsed_ms: ms } = loop.step(meas);
  sim.goal = goal; sim.u = u;
  sim.stepMs.push(ms); if (sim.stepMs.length > 100) sim.stepMs.shift();
  const err = Math.hypot(...sim.target.map((v, i) => v - ee[i]));
  sim.history.push({ t, err, u }); while (sim.history.length && sim.history[0].t < t - PLOT_S) sim.history.shift();
  sim.trail.push(ee); if (sim.trail.length > TRAIL_S / loop.dt) sim.trail.shift();
}

async function load(name) {
  const entry = sim.list.find((c) => c.name === name);
  if (!entry) throw new Error(`no controller ${JSON.stringify(name)}; served: ${sim.list.map((c) => c.name).join(", ")}`);
  const [doc, armDoc] = await Promise.all([entry.policy, entry.arm_file].map((u) => fetch(u).then((r) => {
    if (!r.ok) throw new Error(`${u}: HTTP ${r.status}`);
    return r.json();
  })));
  sim.name = name; sim.cfg = doc.config; sim.policy = new Policy(doc); sim.arm = makeArm(armDoc);
  sim.views = makeViews(sim.arm); sim.background = null;
  $("controller").value = name;
  reset();
}

// ---------- drawing ----------

function drawBackground() {
  const bg = document.createElement("canvas");
  bg.width = canvas.width; bg.height = canvas.height;
  const g = bg.getContext("2d");
  g.fillStyle = "#fff"; g.fillRect(0, 0, bg.width, bg.height);
  for (const p of sim.views.panes) {
    g.save(); g.beginPath(); g.rect(...p.rect); g.clip();
    if (sim.views.boundary) {
      g.beginPath();
      sim.views.boundary.forEach((P, i) => { const [x, y] = p.toScreen(P); if (i) g.lineTo(x, y); else g.moveTo(x, y); });
      g.closePath(); g.fillStyle = "#e8f0fa"; g.fill(); g.strokeStyle = "#9bb5d6"; g.stroke();
    } else {
      g.fillStyle = "rgba(80, 120, 180, 0.10)";
      for (const P of sim.arm.tableP) { const [x, y] = p.toScreen(P); g.fillRect(x - 1, y - 1, 2, 2); }
    }
    const [cx, cy] = p.toScreen(sim.arm.workspaceCenter);
    g.setLineDash([4, 4]); g.strokeStyle = "#bbb"; g.beginPath();
    g.arc(cx, cy, p.k * sim.arm.workspaceRadius, 0, 2 * Math.PI); g.stroke(); g.setLineDash([]);
    const [x0, y0] = p.toScreen(Array(sim.arm.nc).fill(0)), bar = 0.05 * p.k;  // a 5 cm scale bar
    g.fillStyle = "#555"; g.font = "12px sans-serif";
    g.fillText(p.label, p.rect[0] + 8, p.rect[1] + 16);
    g.fillRect(p.rect[0] + 10, p.rect[1] + p.rect[3] - 14, bar, 3); g.fillText("5 cm", p.rect[0] + 14 + bar, p.rect[1] + p.rect[3] - 9);
    g.beginPath(); g.arc(x0, y0, 4, 0, 2 * Math.PI); g.fill();
    g.restore();
    if (p.rect[0] > 0) { g.strokeStyle = "#ccc"; g.beginPath(); g.moveTo(p.rect[0], 0); g.lineTo(p.rect[0], bg.height); g.stroke(); }
  }
  return bg;
}

function draw() {
  if (!sim.loop) return;
  sim.background = sim.background || drawBackground();
  ctx.drawImage(sim.background, 0, 0);
  const q = sim.loop.plant.q, links = sim.arm.linkPoints(q), ee = sim.arm.position(q);
  for (const p of sim.views.panes) {
    ctx.save(); ctx.beginPath(); ctx.rect(...p.rect); ctx.clip();
    ctx.strokeStyle = "rgba(30, 100, 200, 0.5)"; ctx.lineWidth = 1.5; ctx.beginPath();
    sim.trail.forEach((P, i) => { const [x, y] = p.toScreen(P); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    ctx.stroke();
    ctx.strokeStyle = "#333"; ctx.lineWidth = 6; ctx.lineCap = "round"; ctx.lineJoin = "round"; ctx.beginPath();
    links.forEach((P, i) => { const [x, y] = p.toScreen(P); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    ctx.stroke();
    ctx.fillStyle = "#777";
    for (const P of links) { const [x, y] = p.toScreen(P); ctx.beginPath(); ctx.arc(x, y, 4, 0, 2 * Math.PI); ctx.fill(); }
    const [gx, gy] = p.toScreen(sim.goal), [tx, ty] = p.toScreen(sim.target), [ex, ey] = p.toScreen(ee);
    ctx.lineWidth = 1.5; ctx.strokeStyle = "#d33";
    ctx.beginPath(); ctx.arc(tx, ty, 8, 0, 2 * Math.PI); ctx.moveTo(tx - 12, ty); ctx.lineTo(tx + 12, ty); ctx.moveTo(tx, ty - 12); ctx.lineTo(tx, ty + 12); ctx.stroke();
    if (Math.hypot(gx - tx, gy - ty) > 2) { ctx.setLineDash([3, 3]); ctx.beginPath(); ctx.moveTo(tx, ty); ctx.lineTo(gx, gy); ctx.stroke(); ctx.setLineDash([]); }
    ctx.fillStyle = "#1e64c8"; ctx.beginPath(); ctx.arc(ex, ey, 5, 0, 2 * Math.PI); ctx.fill();
    ctx.restore();
  }
  drawPlots();
  const st = state(), ms = [...sim.stepMs].sort((a, b) => a - b);
  const us = ms.length ? 1e3 * ms.reduce((a, b) => a + b, 0) / ms.length : NaN;
  $("stats").textContent = `t ${st.t.toFixed(2)} s   error ${(1e3 * st.error_m).toFixed(1)} mm\n`
    + `controller ${us.toFixed(1)} us/step (mean of ${ms.length})\n`
    + `${sim.cfg.task.name}: dt ${sim.loop.dt} s, ${sim.policy.n} inputs, ${sim.policy.W1.length} hidden units\n`
    + `joint-limit stops ${sim.loop.plant.violations}${sim.paused ? "   (paused)" : ""}`;
}

function plot(canvasEl, series, lo, hi, colors) {
  const g = canvasEl.getContext("2d"), W = canvasEl.width, H = canvasEl.height, t1 = sim.loop.time;
  g.fillStyle = "#fff"; g.fillRect(0, 0, W, H);
  const X = (t) => 30 + (W - 36) * (1 - (t1 - t) / PLOT_S), Y = (v) => 6 + (H - 20) * (1 - (v - lo) / (hi - lo));
  g.strokeStyle = "#eee"; g.fillStyle = "#777"; g.font = "10px sans-serif";
  for (const v of [lo, 0.5 * (lo + hi), hi]) { g.beginPath(); g.moveTo(30, Y(v)); g.lineTo(W - 6, Y(v)); g.stroke(); g.fillText(String(Number(v.toPrecision(3))), 2, Y(v) + 3); }
  series.forEach((s, j) => {
    g.strokeStyle = colors[j]; g.beginPath();
    sim.history.forEach((h, i) => { const y = Y(Math.min(Math.max(s(h), lo), hi)); if (i) g.lineTo(X(h.t), y); else g.moveTo(X(h.t), y); });
    g.stroke();
  });
}

function drawPlots() {
  const top = Math.max(5, ...sim.history.map((h) => 1e3 * h.err)), U = Math.max(...sim.policy.uMax);
  plot($("plot-error"), [(h) => 1e3 * h.err], 0, Math.ceil(top / 5) * 5, ["#d33"]);
  plot($("plot-u"), [0, 1, 2].slice(0, sim.arm.nc).map((j) => (h) => h.u[j]), -U, U, ["#1e64c8", "#2a2", "#c80"]);
}

// ---------- input ----------

function canvasXY(ev) {
  const r = canvas.getBoundingClientRect();
  return [(ev.clientX - r.left) * (canvas.width / r.width), (ev.clientY - r.top) * (canvas.height / r.height)];
}

function onPointer(ev) {
  if (sim.source !== "mouse" || !sim.views) return;
  const [px, py] = canvasXY(ev), p = sim.views.panes.find((v) => v.contains(px, py));
  if (!p) return;
  const w = p.toWorld(px, py), t = sim.target.slice();
  t[p.h] = Math.min(Math.max(w[0], p.lo[0]), p.hi[0]);  // clamped to the drawing
  t[p.v] = Math.min(Math.max(w[1], p.lo[1]), p.hi[1]);
  sim.target = t;
  ev.preventDefault();
}

// ---------- the API ----------

function state() {
  const q = sim.loop.plant.q.slice(), ee = sim.arm.position(q);
  return { t: sim.loop.time, target: sim.target.slice(), ee, q, goal: sim.goal.slice(), u: sim.u.slice(),
    error_m: Math.hypot(...sim.target.map((v, i) => v - ee[i])), controller: sim.name };
}

function setTarget(x, y, z) {
  const p = [x, y, z === undefined ? sim.target[2] : z].slice(0, sim.arm.nc);
  if (!p.every((v) => typeof v === "number")) throw new TypeError(`setTarget takes ${sim.arm.nc} numbers (metres)`);
  setSource("mouse");
  sim.target = p;
}

function setSource(kind) {
  if (!["mouse", "lissajous", "jumps", "turns"].includes(kind)) throw new TypeError(`unknown target source ${kind}`);
  if (kind !== sim.source) { sim.source = kind; $("source").value = kind; startScript(); }
}

function pause(on = true) { sim.paused = !!on; $("pause").textContent = sim.paused ? "run" : "pause"; }

let resolveReady;
window.rhnc = {
  ready: new Promise((r) => { resolveReady = r; }),
  control: (x) => sim.policy.control(Array.from(x)),
  setTarget, state, step: (k = 1) => { for (let i = 0; i < k; i++) stepOnce(); draw(); return state(); },
  load: (name) => load(name).then(() => { draw(); return state(); }),
  pause, reset: () => { reset(); draw(); }, source: setSource,
  controllers: () => sim.list.map((c) => c.name),
  canvasPoint: (P, paneIndex = 0) => {  // client coordinates of world point P in a pane (tests move the mouse there)
    const [x, y] = sim.views.panes[paneIndex].toScreen(P), r = canvas.getBoundingClientRect();
    return [r.left + x * (r.width / canvas.width), r.top + y * (r.height / canvas.height)];
  },
};

async function main() {
  sim.list = await fetch("controllers.json").then((r) => r.json());
  const sel = $("controller");
  for (const c of sim.list) sel.add(new Option(`${c.name} (${c.task})`, c.name));
  sel.addEventListener("change", () => load(sel.value));
  $("pause").addEventListener("click", () => pause(!sim.paused));
  $("reset").addEventListener("click", () => reset());
  $("source").addEventListener("change", (e) => setSource(e.target.value));
  const slider = (id, fmt, set) => {
    const el = $(id), out = $(`${id}-out`);
    el.addEventListener("input", () => { const v = Number(el.value); set(v); out.textContent = fmt(v); });
  };
  slider("noise", (v) => `${v} mm`, (v) => { sim.faults.noise = v / 1e3; });
  slider("delay", (v) => `${v} steps`, (v) => { sim.faults.extra_delay_steps = v; applyFaults(); });
  slider("lag", (v) => `\u00d7${v}`, (v) => { sim.faults.servo_tau_scale = v; applyFaults(); });
  canvas.addEventListener("pointermove", onPointer);
  canvas.addEventListener("pointerdown", onPointer);
  await load(sim.list[0].name);
  let last = null, acc = 0;
  const frame = (ts) => {
    if (last !== null && !sim.paused) {
      acc += Math.min((ts - last) / 1000, 0.25);  // fixed control period, at most a quarter second caught up
      const start = performance.now();
      while (acc >= sim.loop.dt) {
        stepOnce(); acc -= sim.loop.dt;
        if (performance.now() - start > 40) { acc = 0; break; }  // too slow for real time: slow the clock, not the page
      }
    }
    last = ts;
    draw();
    requestAnimationFrame(frame);
  };
  requestAnimationFrame(frame);
  resolveReady(window.rhnc);
}

main().catch((err) => { console.error(err); $("stats").textContent = `error: ${err.message}`; });
