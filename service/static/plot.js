// A small line-plot helper in plain SVG: the page draws every plot with it (no network,
// no build step, nothing vendored). linePlot({...}) returns an <svg> element.
"use strict";

const SVG_NS = "http://www.w3.org/2000/svg";
// Colours told apart in print and by most colour-blind readers (Okabe & Ito).
const COLOURS = ["#0072b2", "#d55e00", "#009e73", "#cc79a7", "#e69f00", "#56b4e9",
                 "#000000", "#f0e442"];

function svgEl(tag, attrs, text) {
  const e = document.createElementNS(SVG_NS, tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (text != null) e.textContent = text;
  return e;
}

// "Nice" tick values covering [lo, hi]: steps of 1, 2 or 5 times a power of ten.
function ticks(lo, hi, n = 5) {
  if (!(hi > lo)) { const d = Math.abs(lo) * 0.1 || 1; lo -= d; hi += d; }
  const raw = (hi - lo) / n, p = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map(m => m * p).find(s => s >= raw);
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) {
    out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  }
  return {values: out, step};
}

function fmt(v, step) {
  if (v === 0) return "0";
  const a = Math.abs(v);
  if (a >= 1e5 || a < 1e-3) return v.toExponential(1);
  const digits = Math.max(0, Math.min(6, -Math.floor(Math.log10(step || a)) + (step ? 0 : 3)));
  return v.toFixed(digits);
}

// series: [{name, x: [...], y: [...], dash: bool, colour}] (a null or NaN y breaks the
// line); opts: {title, xlabel, ylabel, width, height, points: bool}.
function linePlot(opts) {
  const W = opts.width || 400;
  const series = opts.series.map((s, i) => ({colour: COLOURS[i % COLOURS.length], ...s}));
  // the legend goes in rows above the frame, where it hides no line: lay it out first
  const legend = [];
  if (series.length > 1) {
    let x = 68, row = 0;
    for (const s of series) {
      const w = 30 + 5.6 * String(s.name).length;
      if (x + w > W - 12 && x > 68) { x = 68; row += 1; }
      legend.push({s, x, row});
      x += w;
    }
  }
  const rows = legend.length ? legend.at(-1).row + 1 : 0;
  const H = (opts.height || 250) + 14 * rows;   // the frame keeps its size
  const m = {l: 68, r: 12, t: (opts.title ? 26 : 10) + 14 * rows, b: 42};
  const finite = v => typeof v === "number" && Number.isFinite(v);
  const xs = [], ys = [];
  for (const s of series) {
    s.x.forEach((x, i) => { if (finite(x) && finite(s.y[i])) { xs.push(x); ys.push(s.y[i]); } });
  }
  // the drawn values ride along (data-series: each series' y, as JSON), so that what the
  // plot shows can be checked against the store it came from
  const svg = svgEl("svg", {width: W, height: H, viewBox: `0 0 ${W} ${H}`, class: "plot",
                             "data-points": xs.length,
                             "data-series": JSON.stringify(series.map(s => s.y))});
  if (opts.title) {   // cut to the plot's width; the whole title shows on hover
    const room = Math.floor((W - m.l + 40) / 6.6), t = opts.title;
    const head = svgEl("g", {class: "plot-head"});
    head.appendChild(svgEl("title", {}, t));
    head.appendChild(svgEl("text", {x: m.l - 40, y: 16, class: "plot-title"},
                           t.length > room ? `${t.slice(0, room - 1)}…` : t));
    svg.appendChild(head);
  }
  if (!xs.length) {
    svg.appendChild(svgEl("text", {x: W / 2, y: H / 2, "text-anchor": "middle",
                                   class: "plot-empty"}, "no data yet"));
    return svg;
  }
  const xt = ticks(Math.min(...xs), Math.max(...xs)), yt = ticks(Math.min(...ys), Math.max(...ys));
  const x0 = Math.min(xt.values[0], Math.min(...xs)), x1 = Math.max(xt.values.at(-1), Math.max(...xs));
  const y0 = Math.min(yt.values[0], Math.min(...ys)), y1 = Math.max(yt.values.at(-1), Math.max(...ys));
  const px = x => m.l + (x - x0) / ((x1 - x0) || 1) * (W - m.l - m.r);
  const py = y => H - m.b - (y - y0) / ((y1 - y0) || 1) * (H - m.t - m.b);
  const axes = svgEl("g", {class: "axes"});
  for (const v of xt.values) {
    axes.appendChild(svgEl("line", {x1: px(v), x2: px(v), y1: m.t, y2: H - m.b, class: "grid"}));
    axes.appendChild(svgEl("text", {x: px(v), y: H - m.b + 14, "text-anchor": "middle"},
                           fmt(v, xt.step)));
  }
  for (const v of yt.values) {
    axes.appendChild(svgEl("line", {x1: m.l, x2: W - m.r, y1: py(v), y2: py(v), class: "grid"}));
    axes.appendChild(svgEl("text", {x: m.l - 5, y: py(v) + 4, "text-anchor": "end"},
                           fmt(v, yt.step)));
  }
  axes.appendChild(svgEl("rect", {x: m.l, y: m.t, width: W - m.l - m.r,
                                  height: H - m.t - m.b, class: "frame"}));
  if (opts.xlabel) {
    axes.appendChild(svgEl("text", {x: (m.l + W - m.r) / 2, y: H - 6, "text-anchor": "middle",
                                    class: "label"}, opts.xlabel));
  }
  if (opts.ylabel) {
    axes.appendChild(svgEl("text", {x: 12, y: (m.t + H - m.b) / 2, "text-anchor": "middle",
                                    class: "label",
                                    transform: `rotate(-90 12 ${(m.t + H - m.b) / 2})`},
                           opts.ylabel));
  }
  svg.appendChild(axes);
  series.forEach(s => {
    let d = "", pen = false;
    const g = svgEl("g", {class: "series"});
    g.appendChild(svgEl("title", {}, s.name || ""));
    s.x.forEach((x, i) => {
      const y = s.y[i];
      if (finite(x) && finite(y)) {
        d += `${pen ? "L" : "M"}${px(x).toFixed(1)},${py(y).toFixed(1)}`;
        pen = true;
        if (opts.points || s.x.length === 1) {
          g.appendChild(svgEl("circle", {cx: px(x), cy: py(y), r: 2.5, fill: s.colour}));
        }
      } else {
        pen = false;
      }
    });
    g.insertBefore(svgEl("path", {d, stroke: s.colour, fill: "none", "stroke-width": 1.6,
                                  "stroke-dasharray": s.dash ? "5 3" : "none"}), g.children[1]);
    svg.appendChild(g);
  });
  if (legend.length) {
    const lg = svgEl("g", {class: "legend"});
    const top = (opts.title ? 26 : 10) + 4;
    for (const {s, x, row} of legend) {
      const y = top + 14 * row;
      lg.appendChild(svgEl("line", {x1: x, x2: x + 18, y1: y, y2: y, stroke: s.colour,
                                    "stroke-width": 2,
                                    "stroke-dasharray": s.dash ? "5 3" : "none"}));
      lg.appendChild(svgEl("text", {x: x + 22, y: y + 3.5}, s.name));
    }
    svg.appendChild(lg);
  }
  return svg;
}
