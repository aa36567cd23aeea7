// A small SVG line chart for learning curves (viewBox 320 × 170), redrawn whole on update.

const SVG = "http://www.w3.org/2000/svg";
const BOX = { left: 44, right: 312, top: 22, bottom: 142 };
export const COLOURS = ["#1f5fbf", "#e8590c", "#2b8a3e", "#ae3ec9"];

function node(tag, attributes, text) {
  const element = document.createElementNS(SVG, tag);
  for (const [name, value] of Object.entries(attributes)) element.setAttribute(name, value);
  if (text !== undefined) element.textContent = text;
  return element;
}

function label(value) {
  return Number.isInteger(value) || Math.abs(value) >= 100 ? value.toFixed(0) : value.toPrecision(3);
}

/** Draw ``series`` ([{name, x: [...], y: [...]}]; null y values are skipped) into ``svg``. */
export function lineChart(svg, series, { title, xLabel = "epoch" }) {
  const points = series.flatMap((s) => s.x.map((x, i) => [x, s.y[i]]).filter(([, y]) => y != null && Number.isFinite(y)));
  svg.replaceChildren(node("text", { x: BOX.left, y: 13 }, title));
  if (!points.length) {
    svg.append(node("text", { x: BOX.left, y: 80 }, "no values yet"));
    return;
  }
  const xs = points.map(([x]) => x);
  const ys = points.map(([, y]) => y);
  const [x0, x1] = [Math.min(...xs), Math.max(...xs)];
  let [y0, y1] = [Math.min(...ys), Math.max(...ys)];
  if (y0 === y1) { y0 -= Math.abs(y0) * 0.1 || 1; y1 += Math.abs(y1) * 0.1 || 1; }
  const sx = (x) => BOX.left + (x1 > x0 ? ((x - x0) / (x1 - x0)) * (BOX.right - BOX.left) : (BOX.right - BOX.left) / 2);
  const sy = (y) => BOX.bottom - ((y - y0) / (y1 - y0)) * (BOX.bottom - BOX.top);
  svg.append(node("path", { class: "axis", fill: "none", d: `M${BOX.left},${BOX.top}V${BOX.bottom}H${BOX.right}` }));
  svg.append(node("text", { x: BOX.left - 4, y: BOX.top + 4, "text-anchor": "end" }, label(y1)));
  svg.append(node("text", { x: BOX.left - 4, y: BOX.bottom, "text-anchor": "end" }, label(y0)));
  svg.append(node("text", { x: BOX.left, y: BOX.bottom + 13 }, label(x0)));
  svg.append(node("text", { x: BOX.right, y: BOX.bottom + 13, "text-anchor": "end" }, label(x1)));
  svg.append(node("text", { x: (BOX.left + BOX.right) / 2, y: BOX.bottom + 25, "text-anchor": "middle" }, xLabel));
  series.forEach((s, k) => {
    const colour = COLOURS[k % COLOURS.length];
    const pts = s.x.map((x, i) => [x, s.y[i]]).filter(([, y]) => y != null && Number.isFinite(y));
    svg.append(node("polyline", { class: "series", stroke: colour, "data-series": s.name, "data-count": pts.length,
      points: pts.map(([x, y]) => `${sx(x).toFixed(1)},${sy(y).toFixed(1)}`).join(" ") }));
    if (pts.length === 1) svg.append(node("circle", { cx: sx(pts[0][0]), cy: sy(pts[0][1]), r: 2.5, fill: colour }));
    const lx = BOX.right - 90 * (series.length - k);
    svg.append(node("rect", { x: lx, y: 6, width: 10, height: 3, fill: colour }));
    svg.append(node("text", { x: lx + 13, y: 11 }, s.name));
  });
}
