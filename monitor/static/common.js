// Shared by the pages: number formatting and fetching JSON.
"use strict";
const fmt = (v, digits = 3, scale = 1) =>
  v === null || v === undefined || Number.isNaN(v) ? "n/a" : (v * scale).toFixed(digits);
const mrad = (v) => fmt(v, 3, 1e3) + " mrad";
async function getJSON(url) {
  const r = await fetch(url, { cache: "no-store" });
  if (!r.ok) throw new Error(url + ": " + r.status);
  return r.json();
}
function el(tag, attrs = {}, text = "") {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== "") e.textContent = text;
  return e;
}

// text and attributes written only when they change: an unchanged cell costs the page no
// style, layout or paint at its next update
function setText(node, text) {
  if (node.textContent !== text) node.textContent = text;
}
function setAttr(node, name, value) {
  if (node.getAttribute(name) !== value) node.setAttribute(name, value);
}

// uPlot charts (uPlot.iife.js from the uplot-python package). Their canvases are opaque,
// painted white at each redraw: the compositor then copies a chart instead of blending it
// over the page, which is most of what a live page costs a software-composited browser
// (docs/performance.md, Live view)
let opaqueCanvas = false;
const plainGetContext = HTMLCanvasElement.prototype.getContext;
HTMLCanvasElement.prototype.getContext = function (kind, attrs) {
  return plainGetContext.call(this, kind, opaqueCanvas && kind === "2d" ? { ...attrs, alpha: false } : attrs);
};
function paintWhite(u) {
  const ctx = u.ctx;
  ctx.save(); ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, ctx.canvas.width, ctx.canvas.height); ctx.restore();
}
const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
                "#7f7f7f", "#bcbd22", "#17becf"];
function chartWidth() { return Math.max(400, document.querySelector("main").clientWidth - 40); }
// series: [{label, color, dash, points (a scatter), bars}]; xRange: [min, max] or undefined
function chart(parent, { title, xlabel, ylabel, series, height = 200, sync, xRange, hooks, id }) {
  const box = el("div", { class: "chart" });
  if (id) box.id = id;
  parent.append(box);
  const opts = {
    title, width: chartWidth(), height,
    hooks: { ...(hooks || {}), drawClear: [paintWhite, ...((hooks || {}).drawClear || [])] },
    cursor: sync ? { sync: { key: sync } } : {},
    scales: { x: { time: false, ...(xRange ? { range: typeof xRange === "function" ? () => xRange() : xRange } : {}) } },
    axes: [{ label: xlabel }, { label: ylabel, size: 60 }],
    series: [{ label: xlabel }, ...series.map((s, i) => {
      const color = s.color || COLORS[i % COLORS.length];
      // 1 px: a hairline, which the canvas draws several times faster than a wider stroke
      const spec = { label: s.label, stroke: color, width: 1, dash: s.dash, points: { show: false } };
      if (s.points) Object.assign(spec, { paths: () => null, points: { show: true, size: 7, fill: color, stroke: color } });
      if (s.bars) Object.assign(spec, { paths: uPlot.paths.bars({ size: [0.9, 40] }), fill: color + "99" });
      return spec;
    })],
  };
  opaqueCanvas = true;  // uPlot makes its canvas and context here
  let u;
  try { u = new uPlot(opts, [[], ...series.map(() => [])], box); } finally { opaqueCanvas = false; }
  box.uplot = u;
  return u;
}
// a vertical line at x (a limit) drawn on a chart
function vline(x, color = "red") {
  return (u) => {
    const px = u.valToPos(x, "x", true), ctx = u.ctx;
    ctx.save(); ctx.strokeStyle = color; ctx.setLineDash([6, 4]); ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(px, u.bbox.top); ctx.lineTo(px, u.bbox.top + u.bbox.height);
    ctx.stroke(); ctx.restore();
  };
}
