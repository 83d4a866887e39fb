// rhnc in the browser: the receding-horizon loop of rhnc.online.loop, step for step, in plain JavaScript.
//
// One ES module shared by the page (app.js) and the tests. It mirrors the NumPy code it names, operation for
// operation, so a run here follows `rhnc track` to rounding:
//   Policy            rhnc.policy.runtime.Controller.control (the first stage network, mu_0)
//   KalmanFilter, ConstantAccelerationKalman,
//   AlphaBetaFilter   rhnc.online.estimate
//   PlanarArm,
//   ICubArm, ChainArm rhnc.arms.planar, rhnc.arms.icub (its DH chain), rhnc.arms.chain (a URDF's serial chain)
//                     and rhnc.arms.reach (the nearest reachable point by search); geometry from the served arm file
//   resolvedRate, constraintVelocityBounds, secondaryVelocity
//                     rhnc.arms.resolved_rate (damped least squares, bounds held in the null space)
//   KinematicPlant,
//   Loop              rhnc.online.loop
// Linear algebra is a one-sided Jacobi SVD; every result the loop uses (damped inverse, null-space projector,
// minimum-norm solution) is independent of the choice of singular vectors, so it matches LAPACK's to rounding.

export const LIMIT_MARGIN = Math.PI / 180;  // 1 degree, as rhnc.online.loop.LIMIT_MARGIN
const ZONE = 15 * (Math.PI / 180);  // rhnc.arms.resolved_rate.secondary_velocity's zone
const XDOT_MAX = 1.0e3;  // [m/s], rhnc.arms.resolved_rate.XDOT_MAX
const RANK_TOL = 1e-9;
const MAX_POSITION = 1.0e3;  // [m], rhnc.online.estimate.MAX_POSITION
const EPS = 2.220446049250313e-16;

// ---------- small dense linear algebra (arrays of rows) ----------

const zeros = (n) => new Array(n).fill(0);
const dot = (a, b) => { let s = 0; for (let i = 0; i < a.length; i++) s += a[i] * b[i]; return s; };
const matvec = (A, x) => A.map((row) => dot(row, x));
const tmatvec = (A, y) => {  // A' y
  const out = zeros(A.length ? A[0].length : 0);
  for (let i = 0; i < A.length; i++) for (let j = 0; j < out.length; j++) out[j] += A[i][j] * y[i];
  return out;
};
const matmul = (A, B) => A.map((row) => B[0].map((_, j) => { let s = 0; for (let k = 0; k < row.length; k++) s += row[k] * B[k][j]; return s; }));
const add = (a, b) => a.map((v, i) => v + b[i]);
const sub = (a, b) => a.map((v, i) => v - b[i]);
const scale = (a, s) => a.map((v) => v * s);
const norm = (a) => Math.sqrt(dot(a, a));

/** SVD of A (r x c) by one-sided Jacobi: singular values s (all c, descending) and V (c x c, columns). */
export function svd(A) {
  const r = A.length, c = r ? A[0].length : 0;
  const W = Array.from({ length: c }, (_, j) => A.map((row) => row[j]));  // columns of A
  const V = Array.from({ length: c }, (_, j) => { const e = zeros(c); e[j] = 1; return e; });  // columns of V
  // A column below eps |A| is in the null space already (far under the rank tolerance): rotating it
  // against another only stirs rounding noise, and might never meet the relative test.
  const negligible = (EPS * EPS) * W.reduce((acc, w) => acc + dot(w, w), 0);
  for (let sweep = 0; sweep < 80; sweep++) {
    let rotated = false;
    for (let p = 0; p < c - 1; p++) {
      for (let q = p + 1; q < c; q++) {
        const alpha = dot(W[p], W[p]), beta = dot(W[q], W[q]), gamma = dot(W[p], W[q]);
        if (gamma === 0 || Math.abs(gamma) <= EPS * Math.sqrt(alpha * beta) || Math.min(alpha, beta) <= negligible) continue;
        rotated = true;
        const zeta = (beta - alpha) / (2 * gamma);
        const t = (zeta >= 0 ? 1 : -1) / (Math.abs(zeta) + Math.sqrt(1 + zeta * zeta));
        const cs = 1 / Math.sqrt(1 + t * t), sn = cs * t;
        for (const M of [W, V]) {
          const a = M[p], b = M[q];
          for (let i = 0; i < a.length; i++) { const ai = a[i], bi = b[i]; a[i] = cs * ai - sn * bi; b[i] = sn * ai + cs * bi; }
        }
      }
    }
    if (!rotated) break;
  }
  const order = W.map((w, j) => [norm(w), j]).sort((x, y) => y[0] - x[0]);
  const s = order.map(([v]) => v);
  const Vcols = order.map(([, j]) => V[j]);
  const Ucols = order.map(([v, j]) => (v > 0 ? scale(W[j], 1 / v) : zeros(r)));
  return { s, V: Vcols, U: Ucols };  // A = sum_j s_j U_j V_j'
}

const rankOf = (s, k) => { const top = k ? s[0] : 1; let n = 0; for (let j = 0; j < k; j++) if (s[j] > RANK_TOL * Math.max(1, top)) n++; return n; };

/** rhnc.arms.resolved_rate._svd_parts: U, s / (s^2 + lambda^2), V (first min(r, c)) and the null-space basis. */
function svdParts(J, damping) {
  const eps = 2 * damping, r = Math.min(J.length, J[0].length);
  const { s, V, U } = svd(J);
  const sMin = r ? s[r - 1] : Infinity;
  const lam2 = sMin < eps ? damping ** 2 * (1 - (sMin / eps) ** 2) : 0;
  const rank = rankOf(s, r);
  return { U: U.slice(0, r), sInv: s.slice(0, r).map((v) => v / (v * v + lam2)), V: V.slice(0, r), N: V.slice(rank) };
}

/** Minimum-norm least-squares solution of A x = b (numpy.linalg.lstsq, rcond=None). */
function lstsq(A, b) {
  const { s, V, U } = svd(A);
  const k = Math.min(A.length, A[0].length), cut = EPS * Math.max(A.length, A[0].length) * (k ? s[0] : 0);
  let x = zeros(A[0].length);
  for (let j = 0; j < k; j++) if (s[j] > cut) x = add(x, scale(V[j], dot(U[j], b) / s[j]));
  return x;
}

// ---------- resolved-rate control (rhnc.arms.resolved_rate) ----------

/** Joint constraints lo <= G q <= hi from an arm file ({G, lo, hi}, null for an infinite bound). */
export function jointConstraints(c) {
  return { G: c.G, lo: c.lo.map((v) => (v === null ? -Infinity : v)), hi: c.hi.map((v) => (v === null ? Infinity : v)) };
}

const rowNorms = (G) => G.map((row) => norm(row));

export function constraintVelocityBounds(q, qd, inFlight, cons, dt, tau, margin, guard) {
  const G = cons.G;
  const z = matvec(G, q.map((v, i) => v + tau * qd[i] + dt * inFlight[i]));
  const m = rowNorms(G).map((v) => margin * v);
  let up = zeros(G.length), down = zeros(G.length);
  if (guard && guard.length) {
    const g = guard.map((cmd) => matvec(G, cmd));
    up = up.map((_, j) => dt * g.reduce((acc, row) => acc + Math.max(row[j], 0), 0));
    down = down.map((_, j) => dt * g.reduce((acc, row) => acc + Math.min(row[j], 0), 0));
  }
  const lo = cons.lo.map((v, j) => (v + m[j] - z[j] - down[j]) / dt);
  const hi = cons.hi.map((v, j) => (v - m[j] - z[j] - up[j]) / dt);
  return [lo.map((v, j) => Math.min(v, hi[j])), hi];
}

const clip = (v, lo, hi) => Math.min(Math.max(v, lo), hi);

export function secondaryVelocity(q, cons, qPref, postureGain, limitGain) {
  const G = cons.G, nrm = rowNorms(G), g = matvec(G, q);
  const w = g.map((gj, j) => (clip(1 - (gj - cons.lo[j]) / (nrm[j] * ZONE), 0, 1)
    - clip(1 - (cons.hi[j] - gj) / (nrm[j] * ZONE), 0, 1)) / nrm[j]);
  return add(q.map((v, i) => postureGain * (qPref[i] - v)), tmatvec(G, scale(w, limitGain)));
}

function taskSolution(J, xdot, GA, bA, damping, qdNull) {
  const n = J[0].length;
  let q0, Z;  // Z: columns of a basis of the null space of GA
  if (GA.length) {
    const { s, V } = svd(GA);
    Z = V.slice(rankOf(s, Math.min(GA.length, n)));
    q0 = lstsq(GA, bA);
  } else {
    q0 = zeros(n);
    Z = Array.from({ length: n }, (_, j) => { const e = zeros(n); e[j] = 1; return e; });
  }
  if (Z.length === 0) return q0;
  const JZ = J.map((row) => Z.map((zc) => dot(row, zc)));
  const { U, sInv, V, N } = svdParts(JZ, damping);
  const rhs = sub(xdot, matvec(J, q0));
  let w = zeros(Z.length);
  for (let j = 0; j < U.length; j++) w = add(w, scale(V[j], sInv[j] * dot(U[j], rhs)));
  if (qdNull && N.length) {
    const zq = Z.map((zc) => dot(zc, qdNull));
    for (const nc of N) w = add(w, scale(nc, dot(nc, zq)));
  }
  let out = q0.slice();
  Z.forEach((zc, j) => { out = add(out, scale(zc, w[j])); });
  return out;
}

/** rhnc.arms.resolved_rate.resolved_rate: joint velocities realising xdot within lo <= G qd <= hi. */
export function resolvedRate(J, xdot, lo, hi, { G, damping = 0.02, speedMax = Infinity, qdNull = null } = {}) {
  xdot = xdot.map((v) => (Number.isFinite(v) ? v : 0));
  let peak = Math.max(...xdot.map(Math.abs));
  if (peak > XDOT_MAX) xdot = scale(xdot, XDOT_MAX / peak);
  const n = J[0].length;
  const held = zeros(G.length).map(() => false), b = zeros(G.length);
  let qd;
  for (let it = 0; it < n; it++) {
    const rows = held.map((h, j) => (h ? j : -1)).filter((j) => j >= 0);
    qd = taskSolution(J, xdot, rows.map((j) => G[j]), rows.map((j) => b[j]), damping, qdNull);
    const g = matvec(G, qd);
    const over = g.map((gj, j) => !held[j] && (gj < lo[j] - 1e-12 || gj > hi[j] + 1e-12));
    if (!over.some(Boolean)) break;
    over.forEach((o, j) => { if (o) { b[j] = clip(g[j], lo[j], hi[j]); held[j] = true; } });
  }
  let s = 1;
  peak = Math.max(...qd.map(Math.abs));
  if (peak > speedMax) s = speedMax / peak;
  const g = matvec(G, qd);
  let ratio = Infinity;
  g.forEach((gj, j) => {
    const lo0 = Math.min(lo[j], 0), hi0 = Math.max(hi[j], 0);
    ratio = Math.min(ratio, gj > hi0 ? hi0 / gj : gj < lo0 ? lo0 / gj : 1);
  });
  return scale(qd, Math.min(s, ratio));
}

// ---------- the network (rhnc.policy.runtime.Controller) ----------

export class Policy {
  /** The first stage network mu_0 of a policy JSON document (rhnc export --format json). */
  constructor(doc) {
    const net = doc.networks[0];
    this.n = doc.n; this.m = doc.m; this.dt = doc.dt; this.clip = doc.input_clip;
    this.uMax = Array.isArray(doc.u_max) ? doc.u_max : new Array(doc.m).fill(doc.u_max);  // the bound U_j of each component
    this.W1 = net.W1; this.b1 = net.b1; this.W2 = net.W2; this.b2 = net.b2; this.s = net.scale;
    this.W1s = net.W1.map((row) => row.map((w, j) => w * net.scale[j]));  // the runtime's folded short path
    this.limit = this.clip / Math.max(Math.max(...net.scale.map(Math.abs)), 1e-300);
  }

  /** u = mu_0(x) (m numbers); a state with a non-finite component gets the zero command. */
  control(x) {
    if (x.length !== this.n) throw new TypeError(`state must have ${this.n} numbers, got ${x.length}`);
    let W1 = this.W1s, z = x;
    if (!(Math.hypot(...x) <= this.limit)) {
      if (!x.every(Number.isFinite)) return zeros(this.m);
      W1 = this.W1;
      z = x.map((v, j) => clip(v * this.s[j], -this.clip, this.clip));
    }
    const h = W1.map((row, i) => Math.tanh(dot(row, z) + this.b1[i]));
    return this.W2.map((row, k) => this.uMax[k] * Math.tanh(dot(row, h) + this.b2[k]));
  }
}

// ---------- target estimators (rhnc.online.estimate) ----------

const usable = (z) => z !== null && z.every((v) => Number.isFinite(v) && Math.abs(v) <= MAX_POSITION);

export class KalmanFilter {
  constructor(dt, accelStd, measStd) {
    this.dt = dt; this.r = measStd ** 2;
    this.Q = [[dt ** 4 / 4, dt ** 3 / 2], [dt ** 3 / 2, dt ** 2]].map((row) => row.map((v) => accelStd ** 2 * v));
    this.s = null; this.P = null;
  }

  update(z) {
    const good = usable(z), dt = this.dt;
    if (this.s === null) {
      if (!good) return [null, null];
      this.s = [z.slice(), zeros(z.length)];
      this.P = [[this.r, 0], [0, 1]];
      return [this.s[0].slice(), this.s[1].slice()];
    }
    const [p, v] = this.s, P = this.P;
    this.s = [p.map((pi, i) => pi + dt * v[i]), v.slice()];
    const FP = [[P[0][0] + dt * P[1][0], P[0][1] + dt * P[1][1]], [P[1][0], P[1][1]]];  // F P
    this.P = [[FP[0][0] + dt * FP[0][1] + this.Q[0][0], FP[0][1] + this.Q[0][1]],
      [FP[1][0] + dt * FP[1][1] + this.Q[1][0], FP[1][1] + this.Q[1][1]]];  // F P F' + Q
    if (good) {
      const k = [this.P[0][0] / (this.P[0][0] + this.r), this.P[1][0] / (this.P[0][0] + this.r)];
      const res = z.map((zi, i) => zi - this.s[0][i]);
      this.s = this.s.map((row, a) => row.map((v2, i) => v2 + k[a] * res[i]));
      const P0 = this.P[0].slice();
      this.P = this.P.map((row, a) => row.map((v2, b) => v2 - k[a] * P0[b]));
    }
    return [this.s[0].slice(), this.s[1].slice()];
  }
}

export class AlphaBetaFilter {
  constructor(dt, alpha, beta) { this.dt = dt; this.alpha = alpha; this.beta = beta; this.p = null; this.v = null; }

  update(z) {
    const good = usable(z);
    if (this.p === null) {
      if (!good) return [null, null];
      this.p = z.slice(); this.v = zeros(z.length);
      return [this.p.slice(), this.v.slice()];
    }
    this.p = this.p.map((p, i) => p + this.dt * this.v[i]);
    if (good) {
      const res = z.map((zi, i) => zi - this.p[i]);
      this.p = this.p.map((p, i) => p + this.alpha * res[i]);
      this.v = this.v.map((v, i) => v + this.beta / this.dt * res[i]);
    }
    return [this.p.slice(), this.v.slice()];
  }
}

export class ConstantAccelerationKalman {
  /** rhnc.online.estimate.ConstantAccelerationKalman: state (p, v, a) per axis, white jerk, shared covariance. */
  constructor(dt, jerkStd, measStd) {
    this.dt = dt; this.r = measStd ** 2;
    this.F = [[1, dt, dt ** 2 / 2], [0, 1, dt], [0, 0, 1]];
    const g = [dt ** 2 / 2, dt, 1].map((v) => jerkStd * dt * v);
    this.Q = g.map((gi) => g.map((gj) => gi * gj));
    this.s = null; this.P = null;
  }

  get acceleration() { return this.s === null ? null : this.s[2].slice(); }

  update(z) {
    const good = usable(z);
    if (this.s === null) {
      if (!good) return [null, null];
      this.s = [z.slice(), zeros(z.length), zeros(z.length)];
      this.P = [[this.r, 0, 0], [0, 1, 0], [0, 0, 100]];  // at rest, give or take 1 m/s and 10 m/s^2
      return [this.s[0].slice(), this.s[1].slice()];
    }
    const F = this.F, Ft = [0, 1, 2].map((j) => F.map((row) => row[j]));
    this.s = matmul(F, this.s);
    this.P = add3(matmul(matmul(F, this.P), Ft), this.Q);
    if (good) {
      const k = this.P.map((row) => row[0] / (this.P[0][0] + this.r));
      const res = z.map((zi, i) => zi - this.s[0][i]);
      this.s = this.s.map((row, a) => row.map((v, i) => v + k[a] * res[i]));
      const P0 = this.P[0].slice();
      this.P = this.P.map((row, a) => row.map((v, b) => v - k[a] * P0[b]));
    }
    return [this.s[0].slice(), this.s[1].slice()];
  }
}

const add3 = (A, B) => A.map((row, i) => row.map((v, j) => v + B[i][j]));

export function makeEstimator(cfg, dt) {
  if (cfg.kind === "kalman_ca") return new ConstantAccelerationKalman(dt, cfg.jerk_std, cfg.meas_std);
  return cfg.kind === "kalman" ? new KalmanFilter(dt, cfg.accel_std, cfg.meas_std) : new AlphaBetaFilter(dt, cfg.alpha, cfg.beta);
}

// ---------- arms (rhnc.arms) ----------

/** Python's float modulo (the result takes the sign of the divisor). */
const pymod = (a, b) => { let r = a % b; if (r !== 0 && (r < 0) !== (b < 0)) r += b; return r; };
const sumsq = (a, b) => { let s = 0; for (let i = 0; i < a.length; i++) s += (a[i] - b[i]) ** 2; return s; };
const argminBy = (items, key) => items.reduce((best, it) => (key(it) < key(best) ? it : best));

class ArmBase {
  constructor(d) {
    this.name = d.name; this.nJoints = d.n_joints; this.nc = d.nc;
    this.qMin = d.q_min; this.qMax = d.q_max; this.qHome = d.q_home;
    this.workspaceCenter = d.workspace_center; this.workspaceRadius = d.workspace_radius;
    this.constraints = jointConstraints(d.constraints);
    this.qdMax = (d.qd_max || new Array(d.n_joints).fill(null)).map((v) => (v === null ? Infinity : v));
  }
}

export class PlanarArm extends ArmBase {
  constructor(d) { super(d); this.l1 = d.l1; this.l2 = d.l2; }

  position(q) {
    const a = q[0], b = q[0] + q[1];
    return [this.l1 * Math.cos(a) + this.l2 * Math.cos(b), this.l1 * Math.sin(a) + this.l2 * Math.sin(b)];
  }

  jacob0(q) {
    const a = q[0], b = q[0] + q[1];
    const s1 = Math.sin(a), c1 = Math.cos(a), s12 = Math.sin(b), c12 = Math.cos(b);
    return [[-this.l1 * s1 - this.l2 * s12, -this.l2 * s12], [this.l1 * c1 + this.l2 * c12, this.l2 * c12]];
  }

  linkPoints(q) { return [[0, 0], [this.l1 * Math.cos(q[0]), this.l1 * Math.sin(q[0])], this.position(q)]; }

  _reach(e) { return Math.sqrt(this.l1 ** 2 + this.l2 ** 2 + 2 * this.l1 * this.l2 * Math.cos(e)); }

  _beta(e) { return Math.atan2(this.l2 * Math.sin(e), this.l1 + this.l2 * Math.cos(e)); }

  _ik(p) {
    const r2 = p[0] ** 2 + p[1] ** 2;
    const c2 = (r2 - this.l1 ** 2 - this.l2 ** 2) / (2 * this.l1 * this.l2);
    if (!(c2 >= -1 && c2 <= 1)) return null;
    const q2 = Math.acos(c2);
    const q1 = pymod(Math.atan2(p[1], p[0]) - this._beta(q2) + Math.PI, 2 * Math.PI) - Math.PI;
    return [q1, q2];
  }

  _reachable(p, tol = 1e-12) {
    const q = this._ik(p);
    return q !== null && q.every((v, i) => v >= this.qMin[i] - tol && v <= this.qMax[i] + tol);
  }

  projectReachable(p) {
    if (this._reachable(p)) return p.slice();
    const [aLo, eLo] = this.qMin, [aHi, eHi] = this.qMax;
    const arc = (center, radius, lo, hi) => {
      const d = [p[0] - center[0], p[1] - center[1]], mid = 0.5 * (lo + hi);
      const ang = mid + pymod(Math.atan2(d[1], d[0]) - mid + Math.PI, 2 * Math.PI) - Math.PI;
      if (ang < lo || ang > hi) {
        const ends = [lo, hi].map((a) => [center[0] + radius * Math.cos(a), center[1] + radius * Math.sin(a)]);
        return argminBy(ends, (e) => sumsq(e, p));
      }
      return [center[0] + radius * Math.cos(ang), center[1] + radius * Math.sin(ang)];
    };
    const candidates = [];
    for (const a of [aLo, aHi]) candidates.push(arc([this.l1 * Math.cos(a), this.l1 * Math.sin(a)], this.l2, a + eLo, a + eHi));
    for (const e of [eLo, eHi]) { const beta = this._beta(e); candidates.push(arc([0, 0], this._reach(e), aLo + beta, aHi + beta)); }
    return argminBy(candidates, (c) => sumsq(c, p));
  }
}

const mat4mul = (A, B) => A.map((row) => [0, 1, 2, 3].map((j) => row[0] * B[0][j] + row[1] * B[1][j] + row[2] * B[2][j] + row[3] * B[3][j]));

/** Arms without a closed-form inverse: the nearest reachable point by search (rhnc.arms.reach). */
class SearchArm extends ArmBase {
  constructor(d) {
    super(d);
    this.tableQ = d.ik_table.q; this.tableP = d.ik_table.p;  // the arm's own seeded table of IK starts
    this.answers = new Map(); this.lastQ = null;
  }

  /** rhnc.arms.reach.solve_ik: constrained damped Gauss-Newton from q0. */
  ik(p, q0, iterations = 200, tol = 1e-10) {
    const cons = this.constraints;
    let q = q0.map((v, i) => clip(v, this.qMin[i], this.qMax[i]));
    let err = norm(sub(p, this.position(q)));
    for (let it = 0; it < iterations; it++) {
      const g = matvec(cons.G, q);
      let step = resolvedRate(this.jacob0(q), sub(p, this.position(q)), cons.lo.map((v, j) => v - g[j]),
        cons.hi.map((v, j) => v - g[j]), { G: cons.G, damping: 0.01, speedMax: 0.3 });
      let newErr, improved = false;
      for (let h = 0; h < 8; h++) {
        newErr = norm(sub(p, this.position(add(q, step))));
        if (newErr < err) { improved = true; break; }
        step = scale(step, 0.5);
      }
      if (!improved) break;
      const gain = err - newErr;
      q = add(q, step); err = newErr;
      if (gain < tol) break;
    }
    return q;
  }

  /** rhnc.arms.reach.nearest_reachable, with the same starts (the served table) and memory. */
  projectReachable(p) {
    if (norm(sub(p, this.workspaceCenter)) <= this.workspaceRadius) return p.slice();
    const key = p.join(",");
    if (!this.answers.has(key)) {
      const near = [];  // the three stored end effectors nearest p, nearest first (ties: the earlier row)
      this.tableP.forEach((tp, i) => {
        const d = sumsq(tp, p);
        if (near.length < 3 || d < near[near.length - 1][0]) {
          near.push([d, i]);
          near.sort((x, y) => x[0] - y[0] || x[1] - y[1]);
          if (near.length > 3) near.pop();
        }
      });
      const starts = (this.lastQ ? [this.lastQ] : []).concat(near.map(([, i]) => this.tableQ[i]));
      let best = null, bestErr = Infinity;
      for (const q0 of starts) {
        const q = this.ik(p, q0);
        const e = norm(sub(this.position(q), p));
        if (e < bestErr) { best = q; bestErr = e; }
        if (bestErr <= 1e-6) break;  // rhnc.arms.reach.SUCCESS_TOL
      }
      if (this.answers.size > 256) this.answers.clear();
      this.answers.set(key, bestErr <= 1e-6 ? p.slice() : this.position(best));
      this.lastQ = best;
    }
    return this.answers.get(key).slice();
  }
}

export class ICubArm extends SearchArm {
  constructor(d) {
    super(d);
    this.chain = d.chain; this.eeLinks = d.ee_links; this.torsoPoints = d.torso_points;
    this.xForward = false;  // iCub's root frame: x backwards, y to the right, z up
  }

  frames(q, links = this.eeLinks) {
    const { a, d, alpha, offset, base } = this.chain;
    let T = base.map((row) => row.slice());
    const out = [T];
    for (let i = 0; i < links; i++) {
      const th = q[i] + offset[i], ct = Math.cos(th), st = Math.sin(th), ca = Math.cos(alpha[i]), sa = Math.sin(alpha[i]);
      const A = [[ct, -st * ca, st * sa, a[i] * ct], [st, ct * ca, -ct * sa, a[i] * st], [0, sa, ca, d[i]], [0, 0, 0, 1]];
      T = mat4mul(T, A);
      out.push(T);
    }
    return out;
  }

  position(q) { const T = this.frames(q).at(-1); return [T[0][3], T[1][3], T[2][3]]; }

  jacob0(q) {
    const F = this.frames(q), p = [0, 1, 2].map((r) => F.at(-1)[r][3]);
    const J = [zeros(this.nJoints), zeros(this.nJoints), zeros(this.nJoints)];
    for (let i = 0; i < this.eeLinks; i++) {
      const z = [0, 1, 2].map((r) => F[i][r][2]), o = [0, 1, 2].map((r) => F[i][r][3]);
      const w = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
      J[0][i] = z[1] * w[2] - z[2] * w[1]; J[1][i] = z[2] * w[0] - z[0] * w[2]; J[2][i] = z[0] * w[1] - z[1] * w[0];
    }
    return J;
  }

  linkPoints(q) { return [...this.torsoPoints, ...this.frames(q).slice(1).map((T) => [T[0][3], T[1][3], T[2][3]])]; }
}

/** Affine transforms as 3 rows of 4 (the last row 0 0 0 1 implied), composed as rhnc.arms.chain._compose. */
const compose = (A, B) => A.map((row) => [0, 1, 2, 3].map((j) => row[0] * B[0][j] + row[1] * B[1][j] + row[2] * B[2][j] + (j === 3 ? row[3] : 0)));

/** A URDF's serial chain (rhnc.arms.chain.SerialChain): joint origins, revolute/prismatic motions, tool. */
export class ChainArm extends SearchArm {
  constructor(d) {
    super(d);
    const c = d.chain, rows = (T) => T.slice(0, 3);
    this.origins = c.origins.map(rows); this.kinds = c.kinds; this.axes = c.axes;
    this.base = rows(c.base); this.tool = rows(c.tool);
    this.xForward = true;  // REP 103 base frames: x forward, y left, z up
  }

  motion(i, qi) {
    const [x, y, z] = this.axes[i];
    if (this.kinds[i] === "prismatic") return [[1, 0, 0, x * qi], [0, 1, 0, y * qi], [0, 0, 1, z * qi]];
    const c = Math.cos(qi), s = Math.sin(qi), v = 1 - c, k = [x, y, z];
    const skew = [[0, -z, y], [z, 0, -x], [-y, x, 0]];  // R = c I + s [k]x + (1 - c) k k'
    return [0, 1, 2].map((r) => [0, 1, 2].map((j) => (r === j ? c : 0) + skew[r][j] * s + (k[r] * k[j]) * v).concat([0]));
  }

  /** Each joint's frame (before its motion), then the tool frame. */
  frames(q) {
    let T = this.base;
    const out = [];
    for (let i = 0; i < this.kinds.length; i++) {
      T = compose(T, this.origins[i]);
      out.push(T);
      T = compose(T, this.motion(i, q[i]));
    }
    out.push(compose(T, this.tool));
    return out;
  }

  position(q) { const T = this.frames(q).at(-1); return [T[0][3], T[1][3], T[2][3]]; }

  jacob0(q) {
    const F = this.frames(q), p = [0, 1, 2].map((r) => F.at(-1)[r][3]);
    const J = [zeros(this.nJoints), zeros(this.nJoints), zeros(this.nJoints)];
    this.kinds.forEach((kind, i) => {
      const R = F[i], o = [0, 1, 2].map((r) => R[r][3]), a = this.axes[i];
      const w = [0, 1, 2].map((r) => R[r][0] * a[0] + R[r][1] * a[1] + R[r][2] * a[2]);
      const d = [0, 1, 2].map((r) => p[r] - o[r]);
      for (let r = 0; r < 3; r++) {
        J[r][i] = kind === "prismatic" ? w[r] : w[(r + 1) % 3] * d[(r + 2) % 3] - w[(r + 2) % 3] * d[(r + 1) % 3];
      }
    });
    return J;
  }

  linkPoints(q) { return [this.base.map((row) => row[3]), ...this.frames(q).map((T) => [T[0][3], T[1][3], T[2][3]])]; }
}

export function makeArm(d) { return d.kind === "icub" ? new ICubArm(d) : d.kind === "chain" ? new ChainArm(d) : new PlanarArm(d); }

// ---------- plant and loop (rhnc.online.loop) ----------

export class KinematicPlant {
  /** Velocity servos: a first-order lag tau after a delay of `delay` steps; hard joint stops. */
  constructor(arm, dt, tau, delay, gain = 1) {
    this.arm = arm; this.dt = dt; this.tau = tau; this.delay = delay; this.gain = gain;
    this.reset(arm.qHome);
  }

  reset(q0, qd0 = null) {
    this.q = q0.slice(); this.qd = qd0 ? qd0.slice() : zeros(q0.length);
    this.queue = Array.from({ length: this.delay }, () => zeros(q0.length));
    this.violations = 0;
  }

  step(command) {
    const dt = this.dt, tau = this.tau;
    this.queue.push(command.map((v) => this.gain * v));
    const c = this.queue.shift();
    const a = tau > 0 ? 1 - Math.exp(-dt / tau) : 1;
    let q = this.q.map((qi, i) => qi + dt * c[i] + (this.qd[i] - c[i]) * tau * a);
    this.qd = this.qd.map((v, i) => v + a * (c[i] - v));
    const out = q.map((v, i) => v < this.arm.qMin[i] - 1e-9 || v > this.arm.qMax[i] + 1e-9);
    if (out.some(Boolean)) {
      this.violations += 1;
      q = q.map((v, i) => clip(v, this.arm.qMin[i], this.arm.qMax[i]));
      out.forEach((o, i) => { if (o) this.qd[i] = 0; });
    }
    this.q = q;
  }
}

/** The plant the config describes, with the servo faults a person dials in (extra delay, lag scale). */
export function makePlant(arm, cfg, faults = {}) {
  const f = { ...cfg.faults, ...faults };
  return new KinematicPlant(arm, cfg.dynamics.dt, cfg.plant.servo_tau * f.servo_tau_scale,
    cfg.plant.delay_steps + f.extra_delay_steps, 1 + f.gain_error);
}

export class Loop {
  /** rhnc.online.loop.Loop (kinematic plant; dropouts and period jitter are not simulated here). */
  constructor(policy, arm, cfg, { plant = null, q0 = null } = {}) {
    if (cfg.task.order !== 2) throw new Error(`task ${cfg.task.name} is a minimum-jerk controller: it does not track`);
    this.policy = policy; this.arm = arm; this.cfg = cfg; this.dt = cfg.dynamics.dt;
    const pc = cfg.plant;
    this.plant = plant || makePlant(arm, cfg);
    this.plant.reset(q0 || arm.qHome);
    this.estimator = makeEstimator(cfg.estimator, this.dt);
    this.cons = arm.constraints;
    this.gamma = cfg.dynamics.discretisation === "exact" ? 0.5 : 0;
    this.useVelocity = cfg.dynamics.predictor !== "hold";
    // constant_acceleration: the estimated acceleration joins the state, its norm clipped to what was trained on
    this.accelMax = cfg.dynamics.predictor === "constant_acceleration" ? cfg.sampling.target_accel_max : null;
    const nc = arm.nc, nq = arm.nJoints;
    this.xdot = zeros(nc); this.uApplied = zeros(nc);
    this.inFlight = Array.from({ length: cfg.dynamics.delay_steps }, () => zeros(nc));
    this.sentMax = pc.delay_steps + pc.guard_steps;
    this.sent = Array.from({ length: this.sentMax }, () => zeros(nq));
    this.time = 0;
  }

  /** rhnc.online.loop.Loop.step: fold in a target measurement (or null), compute the command and, with `advance`,
   * send it and advance the plant one period: {goal, ee, u, x, elapsed_ms, period}. */
  step(measurement, { advance = true } = {}) {
    const arm = this.arm, q = this.plant.q, qd = this.plant.qd;
    const J = arm.jacob0(q);
    const p = arm.position(q), v = add(matvec(J, qd), scale(this.uApplied, (1 - this.gamma) * this.dt));
    let [pg, vg] = this.estimator.update(measurement);
    if (pg === null) { pg = p; vg = zeros(p.length); }
    const goal = arm.projectReachable(pg);
    const parts = [sub(goal, p), (this.useVelocity ? vg : zeros(p.length)).map((vi, i) => vi - v[i])];
    if (this.accelMax !== null) {
      const a = this.estimator.acceleration || zeros(p.length);
      parts.push(scale(a, Math.min(1, this.accelMax / Math.max(norm(a), 1e-300))));
    }
    const x = [...parts.flat(), ...this.inFlight.flat()];
    const tic = performance.now();
    const u = this.policy.control(x);
    const elapsed = performance.now() - tic;
    const period = advance ? this._send(J, u) : 0;
    return { goal, ee: p, u, x, elapsed_ms: elapsed, period };
  }

  /** Map the command `u` through the resolved rate at the Jacobian `J`, send it, advance one period [s]. */
  _send(J, u) {
    const pc = this.cfg.plant, dt = this.dt, arm = this.arm;
    const q = this.plant.q, qd = this.plant.qd;
    const inFlight = pc.delay_steps ? this.sent.slice(pc.guard_steps).reduce(add, zeros(q.length)) : zeros(q.length);
    const [lo, hi] = constraintVelocityBounds(q, qd, inFlight, this.cons, dt, pc.servo_tau, LIMIT_MARGIN,
      pc.guard_steps ? this.sent.slice(0, pc.guard_steps) : null);
    if (arm.qdMax.some(Number.isFinite)) {  // per-joint velocity limits: bounds on the identity rows of G
      arm.qdMax.forEach((v, i) => { hi[i] = Math.min(hi[i], v); lo[i] = Math.min(Math.max(lo[i], -v), hi[i]); });
    }
    const qdNull = arm.nJoints > arm.nc ? secondaryVelocity(q, this.cons, arm.qHome, pc.posture_gain, pc.limit_gain) : null;
    const qdCmd = resolvedRate(J, add(this.xdot, scale(u, this.gamma * dt)), lo, hi,
      { G: this.cons.G, damping: pc.damping, speedMax: pc.joint_speed_max, qdNull });
    this.xdot = add(matvec(J, qdCmd), scale(u, (1 - this.gamma) * dt));
    if (this.sentMax) { this.sent.push(qdCmd); if (this.sent.length > this.sentMax) this.sent.shift(); }
    if (this.inFlight.length) { this.inFlight.push(u); this.uApplied = this.inFlight.shift(); } else this.uApplied = u;
    this.plant.step(qdCmd);
    this.time += dt;
    return dt;
  }
}

/** rhnc.online.loop.simulate without noise: the loop over true target positions (K+1, nc); rows as rhnc track writes. */
export function simulate(policy, arm, cfg, target) {
  const loop = new Loop(policy, arm, cfg);
  const rows = [];
  target.forEach((pt, k) => {
    const t = loop.time, q = loop.plant.q.slice(), qd = loop.plant.qd.slice();
    const { goal, ee, u } = loop.step(pt.slice(), { advance: k < target.length - 1 });
    rows.push({ t, target: pt, ee, q, qd, u, goal });
  });
  return rows;
}
