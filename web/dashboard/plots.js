// Plots without a library: rolling time series on canvas (redrawn a few times a second from the
// 50 Hz snapshot stream) and static SVG line plots for the training report.

import { svg } from "/js/dom.js";

/** Round tick values covering [lo, hi] (about `n` of them). */
export function ticks(lo, hi, n = 4) {
  if (!(hi > lo)) return [lo];
  const raw = (hi - lo) / n;
  const mag = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) ?? raw;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(+v.toPrecision(12));
  return out;
}

/**
 * @typedef {Object} SeriesSpec
 * @property {string} name
 * @property {string} colour
 * @property {(f: import("/js/protocol.js").StateFrame) => (number|null|undefined)} get
 * @property {"line"|"dots"} [style] dots: one mark per new value (classifier labels)
 */

/** A rolling window of engine time (seconds) with one or more series. */
export class TimePlot {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {{unit: string, series: SeriesSpec[], windowSecs?: number, yRange?: [number, number]}} opts
   */
  constructor(canvas, opts) {
    this.canvas = canvas;
    this.unit = opts.unit;
    this.series = opts.series;
    this.windowSecs = opts.windowSecs ?? 30;
    this.yRange = opts.yRange ?? null;
    this.reset();
  }

  reset() {
    this.t = [];
    this.v = this.series.map(() => []);
  }

  /** Adds one snapshot (ignored unless engine time advanced; a jump back restarts the plot). */
  push(frame) {
    const t = frame.t_secs;
    const last = this.t.length ? this.t[this.t.length - 1] : -Infinity;
    if (t < last) this.reset();
    else if (t === last) return;
    this.t.push(t);
    this.series.forEach((s, i) => {
      const y = s.get(frame);
      this.v[i].push(typeof y === "number" && Number.isFinite(y) ? y : null);
    });
    // Drop what scrolled out, in batches (cheap amortised shift).
    const cut = t - this.windowSecs;
    let n = 0;
    while (n < this.t.length && this.t[n] < cut) n += 1;
    if (n > 64 || (n > 0 && n === this.t.length)) {
      this.t.splice(0, n);
      this.v.forEach((a) => a.splice(0, n));
    }
  }

  draw() {
    const c = this.canvas;
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(c.clientWidth * dpr));
    const h = Math.max(1, Math.round(c.clientHeight * dpr));
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
    const ctx = c.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const W = w / dpr, H = h / dpr;
    const L = 48, R = 8, T = 16, B = 18;
    ctx.clearRect(0, 0, W, H);
    ctx.font = "11px system-ui, sans-serif";

    const tEnd = this.t.length ? this.t[this.t.length - 1] : 0;
    const tStart = tEnd - this.windowSecs;
    let lo = Infinity, hi = -Infinity;
    if (this.yRange) [lo, hi] = this.yRange;
    else {
      for (let i = 0; i < this.t.length; i++) {
        if (this.t[i] < tStart) continue;
        for (const a of this.v) {
          const y = a[i];
          if (y !== null) { lo = Math.min(lo, y); hi = Math.max(hi, y); }
        }
      }
      if (!Number.isFinite(lo)) { lo = 0; hi = 1; }
      if (hi - lo < 1e-9) { lo -= 0.5; hi += 0.5; }
      const pad = (hi - lo) * 0.08;
      lo -= pad; hi += pad;
    }
    const X = (t) => L + ((t - tStart) / this.windowSecs) * (W - L - R);
    const Y = (y) => T + (1 - (y - lo) / (hi - lo)) * (H - T - B);

    ctx.strokeStyle = "#333";
    ctx.fillStyle = "#888";
    ctx.lineWidth = 1;
    ctx.textAlign = "right";
    for (const y of ticks(lo, hi, 4)) {
      ctx.beginPath(); ctx.moveTo(L, Y(y)); ctx.lineTo(W - R, Y(y)); ctx.stroke();
      ctx.fillText(String(+y.toPrecision(4)), L - 4, Y(y) + 4);
    }
    ctx.textAlign = "center";
    for (let s = 0; s <= this.windowSecs; s += this.windowSecs / 6) {
      ctx.fillText(s === this.windowSecs ? "now" : `−${(this.windowSecs - s).toFixed(0)} s`,
        X(tStart + s), H - 4);
    }
    ctx.save();
    ctx.beginPath(); ctx.rect(L, T, W - L - R, H - T - B); ctx.clip();
    this.series.forEach((s, i) => {
      const a = this.v[i];
      ctx.strokeStyle = s.colour;
      ctx.fillStyle = s.colour;
      ctx.lineWidth = 1.5;
      if (s.style === "dots") {
        for (let j = 0; j < this.t.length; j++) {
          if (a[j] !== null && (j === 0 || a[j - 1] !== a[j] || this.t[j] !== this.t[j - 1])) {
            ctx.fillRect(X(this.t[j]) - 1, Y(a[j]) - 1, 2, 2);
          }
        }
        return;
      }
      ctx.beginPath();
      let pen = false;
      for (let j = 0; j < this.t.length; j++) {
        if (a[j] === null) { pen = false; continue; }
        if (pen) ctx.lineTo(X(this.t[j]), Y(a[j]));
        else { ctx.moveTo(X(this.t[j]), Y(a[j])); pen = true; }
      }
      ctx.stroke();
    });
    ctx.restore();
    // Legend: name and the latest value, so the plot doubles as a readout.
    ctx.textAlign = "left";
    let x = L;
    this.series.forEach((s, i) => {
      const a = this.v[i];
      const last = a.length ? a[a.length - 1] : null;
      const label = `${s.name} ${last === null ? "–" : +last.toPrecision(4)}`;
      ctx.fillStyle = s.colour;
      ctx.fillText(label, x, 11);
      x += ctx.measureText(label).width + 12;
    });
    // The unit goes top right unless the legend already reaches there.
    if (x + ctx.measureText(this.unit).width < W - R) {
      ctx.fillStyle = "#888";
      ctx.textAlign = "right";
      ctx.fillText(this.unit, W - R, 11);
    }
  }
}

/**
 * A static SVG line plot.
 * @param {{width?: number, height?: number, title?: string, xLabel?: string, yLabel?: string,
 *   lines: {name: string, colour: string, x: number[], y: number[]}[],
 *   spans?: {x0: number, x1: number, fill: string, label?: string}[],
 *   vlines?: {x: number, colour: string, dash?: string}[], hlines?: {y: number, colour: string}[]}} p
 * @returns {SVGSVGElement}
 */
export function svgLinePlot(p) {
  const W = p.width ?? 320, H = p.height ?? 180;
  const L = 44, R = 8, T = p.title ? 20 : 8, B = 30;
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (const l of p.lines) {
    l.x.forEach((x) => { x0 = Math.min(x0, x); x1 = Math.max(x1, x); });
    l.y.forEach((y) => { if (Number.isFinite(y)) { y0 = Math.min(y0, y); y1 = Math.max(y1, y); } });
  }
  for (const h of p.hlines ?? []) { y0 = Math.min(y0, h.y); y1 = Math.max(y1, h.y); }
  if (!Number.isFinite(x0)) { x0 = 0; x1 = 1; }
  if (!Number.isFinite(y0)) { y0 = 0; y1 = 1; }
  if (y1 - y0 < 1e-9) { y0 -= 1; y1 += 1; }
  const pad = (y1 - y0) * 0.06; y0 -= pad; y1 += pad;
  const X = (x) => L + ((x - x0) / (x1 - x0 || 1)) * (W - L - R);
  const Y = (y) => T + (1 - (y - y0) / (y1 - y0)) * (H - T - B);
  const root = svg("svg", { viewBox: `0 0 ${W} ${H}`, width: W, height: H, class: "plot" });
  if (p.title) root.append(svg("text", { x: L, y: 13, class: "plot-title", text: p.title }));
  for (const s of p.spans ?? []) {
    root.append(svg("rect", { x: X(s.x0), y: T, width: Math.max(0, X(s.x1) - X(s.x0)), height: H - T - B, fill: s.fill }));
  }
  for (const y of ticks(y0, y1, 4)) {
    root.append(svg("line", { x1: L, x2: W - R, y1: Y(y), y2: Y(y), class: "grid" }));
    root.append(svg("text", { x: L - 4, y: Y(y) + 4, "text-anchor": "end", class: "tick", text: String(+y.toPrecision(4)) }));
  }
  for (const x of ticks(x0, x1, 5)) {
    root.append(svg("text", { x: X(x), y: H - B + 13, "text-anchor": "middle", class: "tick", text: String(+x.toPrecision(4)) }));
  }
  if (p.xLabel) root.append(svg("text", { x: (L + W - R) / 2, y: H - 3, "text-anchor": "middle", class: "tick", text: p.xLabel }));
  if (p.yLabel) root.append(svg("text", { x: 2, y: T - 4, class: "tick", text: p.yLabel }));
  for (const h of p.hlines ?? []) {
    root.append(svg("line", { x1: L, x2: W - R, y1: Y(h.y), y2: Y(h.y), stroke: h.colour }));
  }
  for (const v of p.vlines ?? []) {
    root.append(svg("line", { x1: X(v.x), x2: X(v.x), y1: T, y2: H - B, stroke: v.colour, "stroke-dasharray": v.dash }));
  }
  for (const l of p.lines) {
    const pts = l.x.map((x, i) => (Number.isFinite(l.y[i]) ? `${X(x).toFixed(1)},${Y(l.y[i]).toFixed(1)}` : null))
      .filter(Boolean).join(" ");
    root.append(svg("polyline", { points: pts, fill: "none", stroke: l.colour, "stroke-width": 1.5 },
      svg("title", { text: l.name })));
  }
  let lx = L + 4;
  for (const l of p.lines) {
    root.append(svg("text", { x: lx, y: T + 11, fill: l.colour, class: "tick", text: l.name }));
    lx += 8 + 6 * l.name.length;
  }
  return root;
}

/**
 * Horizontal bars of accuracies on a 0–100 % axis with the paper's thresholds and the chance
 * bound marked.
 * @param {{bars: {name: string, value: number}[], thresholds: {value: number, label: string, active: boolean}[],
 *   chance: number|null}} p
 */
export function accuracyBars(p) {
  const W = 520, rowH = 22, T = 18, L = 190, R = 50;
  const H = T + rowH * p.bars.length + 32;
  const X = (v) => L + v * (W - L - R);
  const root = svg("svg", { viewBox: `0 0 ${W} ${H}`, width: W, height: H, class: "plot bars" });
  p.bars.forEach((b, i) => {
    const y = T + i * rowH;
    root.append(svg("text", { x: L - 6, y: y + 14, "text-anchor": "end", class: "tick", text: b.name }));
    root.append(svg("rect", { x: L, y: y + 3, width: Math.max(0, X(b.value) - L), height: rowH - 8, class: "bar" }));
    root.append(svg("text", { x: X(b.value) + 4, y: y + 14, class: "tick", text: `${(100 * b.value).toFixed(1)} %` }));
  });
  const bottom = T + rowH * p.bars.length;
  for (const v of [0, 0.25, 0.5, 0.75, 1]) {
    root.append(svg("text", { x: X(v), y: bottom + 14, "text-anchor": "middle", class: "tick", text: `${v * 100}` }));
  }
  if (p.chance !== null && Number.isFinite(p.chance)) {
    root.append(svg("line", { x1: X(p.chance), x2: X(p.chance), y1: T - 4, y2: bottom, class: "chance" },
      svg("title", { text: "chance, upper 95 % bound" })));
    root.append(svg("text", { x: X(p.chance), y: bottom + 28, "text-anchor": "middle", class: "tick chance-label", text: "chance (95 %)" }));
  }
  for (const th of p.thresholds) {
    root.append(svg("line", { x1: X(th.value), x2: X(th.value), y1: T - 4, y2: bottom,
      class: th.active ? "threshold active" : "threshold" }, svg("title", { text: th.label })));
    root.append(svg("text", { x: X(th.value), y: 10, "text-anchor": "middle",
      class: th.active ? "tick threshold-label active" : "tick threshold-label", text: th.label }));
  }
  return root;
}
