// A small line-chart drawer for <canvas>, so the pages need no CDN and no build step.
// drawChart(canvas, {title, integerX, series: [{label, color, points: [[x, y], ...]}]}) redraws the whole
// chart; it records the number of drawn points and the series labels in canvas.dataset
// (points, series) for tests and tools that read the page.
"use strict";

const PLOT = {
  margin: { left: 58, right: 12, top: 24, bottom: 30 },
  legendLine: 14,
  ticks: 5,
  font: "12px sans-serif",
  axis: "#888",
  grid: "#e4e4e4",
  text: "#222",
  lineWidth: 1.6,
  dashes: [[], [6, 4], [2, 3], [10, 3, 2, 3]],
};

function niceNumber(value) {
  if (!isFinite(value)) return "";
  const abs = Math.abs(value);
  if (abs !== 0 && (abs >= 1e5 || abs < 1e-3)) return value.toExponential(1);
  return Number(value.toPrecision(4)).toString();
}

function extent(series, index) {
  let lo = Infinity;
  let hi = -Infinity;
  for (const s of series) {
    for (const p of s.points) {
      if (isFinite(p[index])) {
        lo = Math.min(lo, p[index]);
        hi = Math.max(hi, p[index]);
      }
    }
  }
  if (lo === Infinity) return [0, 1];
  if (lo === hi) return [lo - 1, hi + 1];
  return [lo, hi];
}

// Legend entries left to right, wrapped onto new lines below the title.
function layoutLegend(ctx, series, left, width) {
  const places = [];
  let x = left;
  let y = PLOT.margin.top + PLOT.legendLine / 2;
  for (const s of series) {
    const label = `${s.label} (${s.points.length})`;
    const w = ctx.measureText(label).width + 30;
    if (x > left && x + w > left + width) {
      x = left;
      y += PLOT.legendLine;
    }
    places.push({ x, y, label });
    x += w;
  }
  const lines = places.length ? (y - PLOT.margin.top) / PLOT.legendLine + 0.5 : 0;
  return { places, height: lines * PLOT.legendLine + 4 };
}

function drawChart(canvas, chart) {
  const ratio = window.devicePixelRatio || 1;
  const width = canvas.clientWidth;
  const height = canvas.clientHeight;
  canvas.width = width * ratio;
  canvas.height = height * ratio;
  const ctx = canvas.getContext("2d");
  ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
  ctx.clearRect(0, 0, width, height);
  ctx.font = PLOT.font;
  const plotW = width - PLOT.margin.left - PLOT.margin.right;
  const legend = layoutLegend(ctx, chart.series, PLOT.margin.left, plotW);
  const m = { ...PLOT.margin, top: PLOT.margin.top + legend.height };
  const plotH = height - m.top - m.bottom;
  const [x0, x1] = extent(chart.series, 0);
  const [y0, y1] = extent(chart.series, 1);
  const sx = (x) => m.left + ((x - x0) / (x1 - x0)) * plotW;
  const sy = (y) => m.top + plotH - ((y - y0) / (y1 - y0)) * plotH;

  ctx.fillStyle = PLOT.text;
  ctx.fillText(chart.title, m.left, 16);
  ctx.strokeStyle = PLOT.grid;
  ctx.lineWidth = 1;
  for (let i = 0; i <= PLOT.ticks; i++) {
    const y = y0 + ((y1 - y0) * i) / PLOT.ticks;
    const x = x0 + ((x1 - x0) * i) / PLOT.ticks;
    ctx.beginPath();
    ctx.moveTo(m.left, sy(y));
    ctx.lineTo(m.left + plotW, sy(y));
    ctx.stroke();
    ctx.fillStyle = PLOT.text;
    ctx.textAlign = "right";
    ctx.fillText(niceNumber(y), m.left - 4, sy(y) + 4);
    ctx.textAlign = "center";
    ctx.fillText(niceNumber(chart.integerX ? Math.round(x) : x), sx(x), m.top + plotH + 16);
  }
  ctx.textAlign = "left";
  ctx.strokeStyle = PLOT.axis;
  ctx.strokeRect(m.left, m.top, plotW, plotH);

  let drawn = 0;
  chart.series.forEach((s, i) => {
    ctx.strokeStyle = s.color;
    ctx.fillStyle = s.color;
    ctx.lineWidth = PLOT.lineWidth;
    ctx.setLineDash(s.dash || PLOT.dashes[i % PLOT.dashes.length]);
    ctx.beginPath();
    s.points.forEach((p, j) => {
      if (j === 0) ctx.moveTo(sx(p[0]), sy(p[1]));
      else ctx.lineTo(sx(p[0]), sy(p[1]));
    });
    ctx.stroke();
    if (s.points.length === 1) {
      ctx.fillRect(sx(s.points[0][0]) - 2, sy(s.points[0][1]) - 2, 4, 4);
    }
    ctx.setLineDash([]);
    drawn += s.points.length;
    const at = legend.places[i];
    ctx.fillRect(at.x, at.y - 4, 14, 3);
    ctx.fillText(at.label, at.x + 18, at.y);
  });
  if (drawn === 0) {
    ctx.fillStyle = PLOT.axis;
    ctx.textAlign = "center";
    ctx.fillText("no data yet", m.left + plotW / 2, m.top + plotH / 2);
    ctx.textAlign = "left";
  }
  canvas.dataset.points = String(drawn);
  canvas.dataset.series = chart.series.map((s) => s.label).join("|");
}
