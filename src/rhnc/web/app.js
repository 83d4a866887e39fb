// The page of `rhnc serve`: a view of the closed loop that runs in Python. It draws the robot (a URDF's own
// meshes through urdf-loader, or link geometry of a DH arm from the joint positions the server sends), the
// target ball (dragged with a transform gizmo), the end-effector trail, the predicted plan, the joint-limit
// margins and live plots, and sends the user's target and settings over the session's WebSocket. No numerics
// of the controller or the loop live here. window.rhnc offers the same to scripts and tests (README).
import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import { TransformControls } from "three/examples/jsm/controls/TransformControls.js";
import URDFLoader from "urdf-loader";
import { Plot } from "./plot.js";

const $ = (id) => document.getElementById(id);
const TRAIL = 150, KEEP = 20000;
const view = $("view");

// ---------- three.js scene: z up (ROS), camera orbiting the workspace ----------

const renderer = new THREE.WebGLRenderer({ antialias: true });
renderer.setPixelRatio(1);
view.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xf4f5f7);
const camera = new THREE.PerspectiveCamera(40, 1, 0.01, 50);
camera.up.set(0, 0, 1);
scene.add(new THREE.HemisphereLight(0xffffff, 0x8a8f99, 2.2));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(2, -3, 4);
scene.add(sun);
const grid = new THREE.GridHelper(2, 20, 0xb8bcc4, 0xd6d9de);
grid.rotation.x = Math.PI / 2;
scene.add(grid);
const orbit = new OrbitControls(camera, renderer.domElement);
orbit.enableDamping = false;
const gizmo = new TransformControls(camera, renderer.domElement);
gizmo.setSize(0.8);
gizmo.addEventListener("dragging-changed", (e) => { orbit.enabled = !e.value; });
scene.add(gizmo.getHelper());

const mat = (color, extra = {}) => new THREE.MeshStandardMaterial({ color, roughness: 0.55, metalness: 0.05, ...extra });
const line = (color, opacity) => new THREE.Line(new THREE.BufferGeometry(),
  new THREE.LineBasicMaterial({ color, transparent: opacity < 1, opacity }));

// ---------- state ----------

const app = { scenes: [], desc: null, ws: null, last: null, rows: [], pending: new Map(), nextId: 1, robot: null,
  overlay: null, frame: null, ball: null, estimate: null, ee: null, trail: [], trailLine: null, planLine: null,
  links: null, jointTint: [], overloaded: false, readyResolve: null, sceneResolve: null };
const ready = new Promise((res) => { app.readyResolve = res; });
const plots = {
  error: new Plot($("plot-error"), { label: "error [mm]", span: 5 }),
  speed: new Plot($("plot-speed"), { label: "joint speed / limit", span: 5, max: 1.1, limit: 1 }),
  time: new Plot($("plot-time"), { label: "server step [ms]", span: 5 }),
};

function send(msg) {
  const id = app.nextId++;
  app.ws.send(JSON.stringify({ ...msg, id }));
  return new Promise((resolve, reject) => app.pending.set(id, { resolve, reject }));
}

// ---------- building the scene of a controller ----------

function clearRobot() {
  app.drawable = false;
  gizmo.detach();
  if (app.frame) scene.remove(app.frame);
  app.robot = null; app.links = null; app.jointTint = []; app.trail = [];
}

/** The overlay (target, trail, plan) lives in the arm's base frame: a URDF arm's base link, else the root. */
function buildOverlay(parent, d) {
  const g = new THREE.Group();
  parent.add(g);
  const r = Math.max(0.012, 0.06 * d.workspace_radius);
  app.ball = new THREE.Mesh(new THREE.SphereGeometry(r, 24, 16), mat(0xd93a32, { emissive: 0x400000 }));
  app.estimate = new THREE.Mesh(new THREE.SphereGeometry(0.5 * r, 16, 12), mat(0xf0a000, { transparent: true, opacity: 0.6 }));
  app.ee = new THREE.Mesh(new THREE.SphereGeometry(0.55 * r, 16, 12), mat(0x1e64c8));
  const ws = new THREE.Mesh(new THREE.SphereGeometry(d.workspace_radius, 32, 16),
    new THREE.MeshBasicMaterial({ color: 0x1e64c8, wireframe: true, transparent: true, opacity: 0.06 }));
  ws.position.fromArray(pad3(d.workspace_center));
  app.trailLine = line(0x1e64c8, 0.9);
  app.planLine = line(0x1f9e3f, 0.6);
  app.trailLine.renderOrder = app.planLine.renderOrder = 2;  // drawn over the robot: the paths stay visible
  for (const l of [app.trailLine, app.planLine]) l.material.depthTest = false;
  g.add(app.ball, app.estimate, app.ee, ws, app.trailLine, app.planLine);
  gizmo.attach(app.ball);
  gizmo.showZ = d.nc === 3;  // a planar arm's target stays in its plane
  return g;
}

const pad3 = (p) => (p.length === 2 ? [p[0], p[1], 0] : p.slice());

async function loadUrdf(d) {
  const text = await fetch(d.urdf).then((r) => { if (!r.ok) throw new Error(`${d.urdf}: ${r.status}`); return r.text(); });
  const loader = new URDFLoader();
  let pending = 0, done;
  const all = new Promise((res) => { done = res; });
  loader.loadMeshCb = (path, manager, material, onDone) => {
    pending++;
    loader.defaultMeshLoader(path, manager, material, (obj, err) => {
      // own materials per mesh (the limit tint is per link); the model's colours are kept
      if (obj) obj.traverse((c) => { if (c.isMesh) c.material = Array.isArray(c.material) ? c.material.map((m) => m.clone()) : c.material.clone(); });
      onDone(obj, err);
      if (--pending === 0) done();
    });
  };
  const robot = loader.parse(text, "");
  if (pending === 0) done();
  await all;
  for (const [name, v] of Object.entries(d.locked)) robot.setJointValue(name, v);
  return robot;
}

/** The meshes a joint moves and nothing downstream of its child link's own visuals (for the limit tint). */
function ownMeshes(link) {
  const out = [];
  const walk = (o) => { for (const c of o.children) { if (c.isURDFJoint) continue; if (c.isMesh) out.push(c); walk(c); } };
  walk(link);
  return out;
}

async function buildScene(name) {
  const d = app.scenes.find((s) => s.name === name);
  clearRobot();
  app.desc = d;
  app.frame = new THREE.Group();
  scene.add(app.frame);
  if (d.draw === "urdf") {
    app.robot = await loadUrdf(d);
    app.frame.add(app.robot);
    app.robot.updateMatrixWorld(true);
    app.overlay = buildOverlay(app.robot.links[d.base_link] || app.robot, d);
    app.jointTint = d.joint_names.map((j) => ownMeshes(app.robot.joints[j].children.find((c) => c.isURDFLink) || app.robot.joints[j]));
  } else {
    app.overlay = buildOverlay(app.frame, d);
    app.links = { bars: [], balls: [], group: new THREE.Group() };
    app.overlay.add(app.links.group);
  }
  aimCamera(d);
  app.drawable = true;
  $("controller").value = name;
  $("about").textContent = `${d.task}: ${d.arm} arm, ${d.space}-space controller, ${d.n_joints} joints, ` +
    `${d.horizon} stages (depth ${d.depth}), ${(1 / d.dt).toFixed(0)} Hz, ${d.plant} plant`;
}

function aimCamera(d) {
  const c = new THREE.Vector3().fromArray(pad3(d.workspace_center));
  app.overlay.updateMatrixWorld(true);
  c.applyMatrix4(app.overlay.matrixWorld);
  const reach = Math.max(0.35, 3 * d.workspace_radius + 0.8 * c.length());
  const dir = d.nc === 2 ? new THREE.Vector3(0.15, -0.55, 1) : new THREE.Vector3(1.4, -1.0, 0.7);
  camera.position.copy(c).add(dir.normalize().multiplyScalar(1.5 * reach));
  orbit.target.copy(c);
  grid.position.set(0, 0, d.nc === 2 ? -0.002 : 0);
  orbit.update();
}

// ---------- drawing a state ----------

const v3 = (p) => new THREE.Vector3(...pad3(p));

function setLine(obj, points) {
  obj.geometry.dispose();
  obj.geometry = new THREE.BufferGeometry().setFromPoints(points.map(v3));
}

/** Joint-limit margin as a colour: green well inside, red at the limit (the closer end, a tenth of the range). */
function marginColor(q, lo, hi) {
  if (lo === null || hi === null) return new THREE.Color(0x3aa35a);
  const m = Math.min(q - lo, hi - q) / (0.1 * (hi - lo));
  return new THREE.Color().lerpColors(new THREE.Color(0xe03020), new THREE.Color(0x3aa35a), Math.max(0, Math.min(1, m)));
}

function drawLinks(points, q) {
  const L = app.links, d = app.desc, r = Math.max(0.008, 0.035 * d.workspace_radius);
  while (L.bars.length < points.length - 1) {
    const bar = new THREE.Mesh(new THREE.CylinderGeometry(r, r, 1, 20), mat(0x8f96a3));
    L.bars.push(bar); L.group.add(bar);
  }
  while (L.balls.length < points.length) {
    const ball = new THREE.Mesh(new THREE.SphereGeometry(1.5 * r, 20, 14), mat(0x3aa35a));
    L.balls.push(ball); L.group.add(ball);
  }
  const up = new THREE.Vector3(0, 1, 0);
  for (let i = 0; i < points.length - 1; i++) {
    const a = v3(points[i]), b = v3(points[i + 1]), len = a.distanceTo(b), bar = L.bars[i];
    bar.visible = len > 1e-6;
    if (!bar.visible) continue;
    bar.position.copy(a).add(b).multiplyScalar(0.5);
    bar.scale.set(1, len, 1);
    bar.quaternion.setFromUnitVectors(up, b.clone().sub(a).normalize());
  }
  // The joint balls: the last n_joints + 1 points are the joints and the tip (a DH arm's torso points come first).
  const first = points.length - d.n_joints - 1;
  points.forEach((p, i) => {
    const ball = L.balls[i];
    ball.position.copy(v3(p));
    const j = i - first;
    ball.material.color = j >= 0 && j < d.n_joints ? marginColor(q[j], d.q_min[j], d.q_max[j]) : new THREE.Color(0x5b6270);
  });
}

function draw(st) {
  const d = app.desc;
  if (!gizmo.dragging) app.ball.position.copy(v3(st.target));
  app.estimate.position.copy(v3(st.estimate));
  app.ee.position.copy(v3(st.ee));
  app.trail.push(st.ee);
  if (app.trail.length > TRAIL) app.trail.shift();
  setLine(app.trailLine, app.trail);
  if (st.plan) setLine(app.planLine, st.plan);
  if (app.robot) {
    d.joint_names.forEach((name, i) => app.robot.setJointValue(name, st.q[i]));
    app.jointTint.forEach((meshes, i) => {
      const c = marginColor(st.q[i], d.q_min[i], d.q_max[i]);
      const near = c.r > 0.5 ? 0.6 : 0;  // tint only the links of joints near a limit
      for (const m of meshes) for (const x of [m.material].flat()) if (x.emissive) x.emissive.copy(c).multiplyScalar(near);
    });
  } else if (st.links) drawLinks(st.links, st.q);
  const speed = Math.max(0, ...st.qd.map((v, i) => Math.abs(v) / Math.min(d.qd_max[i] ?? Infinity, d.joint_speed_max)));
  plots.error.add(st.t, 1e3 * st.error_m);
  plots.speed.add(st.t, speed);
  plots.time.add(st.t, st.step_ms, 1e3 * d.dt);
  $("stats").textContent = `t ${st.t.toFixed(2)} s   error ${(1e3 * st.error_m).toFixed(2)} mm   ` +
    `step ${st.step_ms.toFixed(2)} ms (period ${(1e3 * d.dt).toFixed(0)} ms)   late ${(st.late_ms ?? 0).toFixed(1)} ms`;
  app.dirty = true;
}

// ---------- the WebSocket ----------

function onMessage(ev) {
  const msg = JSON.parse(ev.data);
  if (msg.type === "state" && "step" in msg) {
    app.last = msg;
    if (msg.step === 0) app.rows = [];  // a run starts (reset, new controller, changed plant or faults)
    if (msg.step >= 0) { app.rows.push(msg); if (app.rows.length > KEEP) app.rows.shift(); }
    if (app.drawable && msg.controller === app.desc.name) draw(msg);
  } else if (msg.type === "hello") {
    app.scenes = msg.controllers;
    $("controller").replaceChildren(...app.scenes.map((s) => new Option(`${s.name} (${s.arm}, ${s.space})`, s.name)));
    app.last = msg.state;
    app.paused = msg.state.settings.paused;
    buildScene(msg.state.controller).then(() => { draw(msg.state); app.readyResolve(true); }, (e) => console.error(e));
  } else if (msg.type === "scene") {
    app.rows = [];
    buildScene(msg.controller).then(() => {
      // states that came while the meshes loaded were not drawn: draw the latest
      if (app.last && app.last.controller === msg.controller && "step" in app.last) draw(app.last);
      if (app.sceneResolve) app.sceneResolve();
    }, (e) => console.error(e));
  } else if (msg.type === "status") {
    app.overloaded = msg.overloaded;
    $("overload").hidden = !msg.overloaded;
  }
  if (msg.id != null && app.pending.has(msg.id) && (msg.type === "ack" || msg.type === "error")) {
    const p = app.pending.get(msg.id);
    app.pending.delete(msg.id);
    msg.type === "ack" ? p.resolve(msg) : p.reject(new Error(msg.message));
  } else if (msg.type === "error") {
    $("message").textContent = msg.message;
  }
}

function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.onmessage = onMessage;
  ws.onclose = () => { $("message").textContent = "disconnected from the server (reload to start a new session)"; };
  app.ws = ws;
}

// ---------- input ----------

/** Put the target at p (base frame): the gizmo's drag and scripts both come here. */
function setTarget(p) {
  const q = app.desc.nc === 2 ? [p[0], p[1]] : [p[0], p[1], p[2]];
  app.ball.position.copy(v3(q));
  return send({ type: "target", p: q });
}

gizmo.addEventListener("objectChange", () => {
  const b = app.ball.position;
  if (app.desc.nc === 2) b.z = 0;
  setTarget(app.desc.nc === 2 ? [b.x, b.y] : [b.x, b.y, b.z]).catch((e) => { $("message").textContent = e.message; });
});

async function load(name) {
  const scened = new Promise((res) => { app.sceneResolve = res; });
  await send({ type: "settings", controller: name });
  if (app.desc.name !== name || !app.drawable) await scened;  // the scene may have started building before the ack
}

const settings = (s) => send({ type: "settings", ...s }).catch((e) => { $("message").textContent = e.message; });
$("controller").onchange = (e) => load(e.target.value);
$("pause").onclick = () => {
  const paused = !app.paused;
  settings({ paused }).then(() => syncControls({ paused }));
};
$("reset").onclick = () => send({ type: "reset" }).then(() => { app.trail = []; });
$("motion").onchange = (e) => settings({ motion: e.target.value });
$("plant").onchange = (e) => settings({ plant: e.target.value || null });
$("plan").onchange = (e) => { settings({ plan: e.target.checked }); app.planLine.visible = e.target.checked; };
for (const [id, key, scale, unit] of [["noise", "noise_mm", 1, " mm"], ["delay", "extra_delay_steps", 1, " steps"],
  ["lag", "servo_tau_scale", 1, "x"], ["camera", "camera_hz", 1, " Hz"]]) {
  $(id).oninput = (e) => {
    const v = Number(e.target.value) * scale;
    $(`${id}-out`).textContent = key === "camera_hz" && v === 0 ? "every step" : `${v}${unit}`;
  };
  $(id).onchange = (e) => settings({ [key]: Number(e.target.value) * scale });
}

function resize() {
  const w = view.clientWidth, h = view.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
}

// Drawn only when something changed (a state, the view, the size): a paused or hidden tab costs nothing.
orbit.addEventListener("change", () => { app.dirty = true; });
gizmo.addEventListener("change", () => { app.dirty = true; });
let size = [0, 0];
function frame() {
  if (view.clientWidth !== size[0] || view.clientHeight !== size[1]) { size = [view.clientWidth, view.clientHeight]; resize(); app.dirty = true; }
  if (app.dirty) {
    app.dirty = false;
    renderer.render(scene, camera);
    for (const p of Object.values(plots)) p.draw();
  }
  requestAnimationFrame(frame);
}

/** The controls show settings a script changed. */
function syncControls(s) {
  if ("motion" in s) $("motion").value = s.motion;
  if ("plan" in s) $("plan").checked = s.plan;
  if ("paused" in s) { app.paused = s.paused; $("pause").textContent = s.paused ? "run" : "pause"; }
  if ("plant" in s) $("plant").value = s.plant ?? "";
}

/** Page coordinates of base-frame point p (to aim a scripted mouse at the scene). */
function screenPoint(p) {
  app.overlay.updateMatrixWorld(true);
  const w = v3(p).applyMatrix4(app.overlay.matrixWorld).project(camera);
  const r = renderer.domElement.getBoundingClientRect();
  return [r.left + (0.5 + 0.5 * w.x) * r.width, r.top + (0.5 - 0.5 * w.y) * r.height];
}

/** Page coordinates of a handle of the target's gizmo ("XY", "XYZ", "X", ...), where a mouse grabs it. */
function handlePoint(name) {
  renderer.render(scene, camera);  // the gizmo places and sizes its handles for the camera while drawn
  const handle = gizmo._gizmo.picker.translate.children.find((c) => c.name === name);
  handle.geometry.computeBoundingBox();
  const c = handle.geometry.boundingBox.getCenter(new THREE.Vector3()).applyMatrix4(handle.matrixWorld).project(camera);
  const r = renderer.domElement.getBoundingClientRect();
  return [r.left + (0.5 + 0.5 * c.x) * r.width, r.top + (0.5 - 0.5 * c.y) * r.height];
}

/** Show or hide the robot (its meshes or link geometry), the rest of the scene staying: for pixel checks. */
function showRobot(on = true) {
  if (app.robot) app.robot.traverse((o) => { if (o.isURDFVisual) o.visible = on; });  // the overlay stays
  if (app.links) app.links.group.visible = on;
  renderer.render(scene, camera);
}

window.rhnc = {
  ready,
  state: () => app.last,
  rows: (from = 0) => app.rows.filter((r) => r.step >= from),
  send,
  setTarget,
  load,
  settings: (s) => send({ type: "settings", ...s }).then((ack) => { syncControls(s); return ack; }),
  step: (steps) => send({ type: "step", steps }).then(() => app.last),
  scene: () => app.desc,
  controllers: () => app.scenes.map((s) => s.name),
  screenPoint,
  handlePoint,
  showRobot,
  meshCount: () => { let n = 0; if (app.robot) app.robot.traverse((c) => { if (c.isMesh) n++; }); return n; },
  overloaded: () => app.overloaded,
};
connect();
requestAnimationFrame(frame);
