// A small time-series plot on a canvas: the last `span` seconds of one quantity, with an optional limit line.
export class Plot {
  constructor(canvas, { label, span = 5, max = null, limit = null }) {
    this.canvas = canvas; this.ctx = canvas.getContext("2d");
    this.label = label; this.span = span; this.max = max; this.limit = limit; this.t = []; this.v = []; this.lim = null;
  }

  /** Add a sample at time t (a time earlier than the last starts the plot anew: a reset). */
  add(t, v, limit = null) {
    if (this.t.length && t < this.t[this.t.length - 1]) { this.t = []; this.v = []; }
    this.t.push(t); this.v.push(v); this.lim = limit ?? this.limit;
    while (this.t.length && this.t[0] < t - this.span) { this.t.shift(); this.v.shift(); }
  }

  draw() {
    const { ctx, canvas } = this, W = canvas.width, H = canvas.height, pad = 22;
    ctx.clearRect(0, 0, W, H);
    ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, W, H);
    const top = Math.max(this.max ?? 0, ...this.v, this.lim ?? 0) * 1.1 || 1;
    const t1 = this.t.length ? this.t[this.t.length - 1] : 0, t0 = t1 - this.span;
    const X = (t) => pad + ((t - t0) / this.span) * (W - pad - 4), Y = (v) => H - pad + 4 - (v / top) * (H - pad - 8);
    ctx.strokeStyle = "#ccd"; ctx.lineWidth = 1; ctx.strokeRect(pad, 4, W - pad - 4, H - pad);
    ctx.fillStyle = "#556"; ctx.font = "11px sans-serif";
    ctx.fillText(this.label, pad + 4, 16);
    ctx.fillText(top.toPrecision(2), 1, 12); ctx.fillText("0", 8, H - pad + 4);
    if (this.lim !== null) {
      ctx.strokeStyle = "#e03020"; ctx.setLineDash([4, 3]); ctx.beginPath();
      ctx.moveTo(pad, Y(this.lim)); ctx.lineTo(W - 4, Y(this.lim)); ctx.stroke(); ctx.setLineDash([]);
    }
    ctx.strokeStyle = "#1e64c8"; ctx.lineWidth = 1.5; ctx.beginPath();
    this.t.forEach((t, i) => (i ? ctx.lineTo(X(t), Y(this.v[i])) : ctx.moveTo(X(t), Y(this.v[i]))));
    ctx.stroke();
  }
}
