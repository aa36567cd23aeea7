// The costmap viewer: a grid drawn cell for pixel with ImageData on a canvas (row 0 = the
// bottom row, as in every Terrex map), shaded by the elevation, under an SVG overlay for
// paths and marks. Zoom and pan are a CSS transform of both, so a 4096² map pans without
// redrawing. World coordinates follow docs/api.md: x = origin_x + (col + 0.5)·resolution.

const SVG = "http://www.w3.org/2000/svg";
// matplotlib's magma at nine stops, the colour map of the service's PNG costmaps
const MAGMA = ["#000004", "#1c1044", "#4f127b", "#812581", "#b5367a", "#e55964", "#fb8761", "#fec287", "#fcfdbf"];
const MIN_SCALE = 0.05;
const MAX_SCALE = 64;
const PAN_STEP = 60; // screen px per Shift+arrow

/** 256 RGB triples interpolated between the stops. */
function lutOf(stops) {
  const rgb = stops.map((hex) => [1, 3, 5].map((i) => parseInt(hex.slice(i, i + 2), 16)));
  const lut = new Uint8ClampedArray(256 * 3);
  for (let k = 0; k < 256; k += 1) {
    const t = (k / 255) * (stops.length - 1);
    const i = Math.min(Math.floor(t), stops.length - 2);
    const f = t - i;
    for (let ch = 0; ch < 3; ch += 1) lut[3 * k + ch] = rgb[i][ch] + f * (rgb[i + 1][ch] - rgb[i][ch]);
  }
  return lut;
}
export const LUT = lutOf(MAGMA);

/** Lambertian hill shade in 0.35..1 of an elevation grid ([H, W], row 0 bottom; light from
 * the north-west, 45° up); unknown cells and their neighbours get a flat 0.85. */
export function hillShade(z, width, height, resolution) {
  const shade = new Float32Array(width * height);
  const [lx, ly, lz] = [-0.5, 0.5, Math.SQRT1_2];
  for (let r = 0; r < height; r += 1) {
    const up = r + 1 < height ? r + 1 : r;
    const down = r > 0 ? r - 1 : r;
    for (let c = 0; c < width; c += 1) {
      const right = c + 1 < width ? c + 1 : c;
      const left = c > 0 ? c - 1 : c;
      const dx = (z[r * width + right] - z[r * width + left]) / ((right - left || 1) * resolution);
      const dy = (z[up * width + c] - z[down * width + c]) / ((up - down || 1) * resolution);
      const lambert = (-dx * lx - dy * ly + lz) / Math.sqrt(dx * dx + dy * dy + 1);
      shade[r * width + c] = Number.isFinite(lambert) ? 0.35 + 0.65 * Math.max(0, lambert) : 0.85;
    }
  }
  return shade;
}

/** Smallest and largest finite value (null, null when there is none). */
export function finiteRange(values) {
  let lo = Infinity;
  let hi = -Infinity;
  for (let i = 0; i < values.length; i += 1) {
    const v = values[i];
    if (v < lo) lo = v;
    if (v > hi) hi = v;
  }
  return lo <= hi ? [lo, hi] : [null, null];
}

function svg(tag, attributes) {
  const node = document.createElementNS(SVG, tag);
  for (const [name, value] of Object.entries(attributes)) node.setAttribute(name, value);
  return node;
}

export class Viewer {
  /** ``nodes``: viewport, stage, canvas, paths, marks, overlay (elements); ``onPick(cell)``
   * is called for a click or Enter on a cell; ``onHover(cell)`` as the pointer or cursor moves. */
  constructor(nodes, { onPick, onHover }) {
    Object.assign(this, nodes);
    this.onPick = onPick;
    this.onHover = onHover;
    this.ctx = this.canvas.getContext("2d");
    this.grid = null;
    this.scale = 1;
    this.tx = 0;
    this.ty = 0;
    this.opacity = 0.8;
    this.cursor = null;
    this.pathList = [];
    this.markList = {};
    this.listen();
  }

  /** Show a grid: {width, height, resolution, origin: [x, y], values (Float32Array),
   * shade (Float32Array or null), range: [lo, hi]}. Keeps the view when the shape is unchanged. */
  show(grid) {
    const reshaped = !this.grid || this.grid.width !== grid.width || this.grid.height !== grid.height;
    this.grid = grid;
    if (reshaped) {
      this.canvas.width = grid.width;
      this.canvas.height = grid.height;
      this.stage.style.width = `${grid.width}px`;
      this.stage.style.height = `${grid.height}px`;
      this.overlay.setAttribute("viewBox", `0 0 ${grid.width} ${grid.height}`);
      this.cursor = null;
      this.fit();
    }
    this.draw();
  }

  setOpacity(opacity) {
    this.opacity = opacity;
    if (this.grid) this.draw();
  }

  /** Paint every cell: the cost colour over the grey hill shade, unknown cells hatched. */
  draw() {
    const { width, height, values, shade, range } = this.grid;
    const image = this.ctx.createImageData(width, height);
    const px = image.data;
    const [lo, hi] = range;
    const span = hi > lo ? 255 / (hi - lo) : 0;
    const alpha = this.opacity;
    for (let r = 0; r < height; r += 1) {
      const src = r * width;
      let dst = (height - 1 - r) * width * 4; // row 0 is the bottom row
      for (let c = 0; c < width; c += 1, dst += 4) {
        const v = values[src + c];
        const s = shade ? shade[src + c] : 1;
        if (v !== v) { // NaN: unknown
          const g = ((r + c) & 4 ? 96 : 128) * (0.7 + 0.3 * s);
          px[dst] = g; px[dst + 1] = g; px[dst + 2] = g;
        } else {
          const k = 3 * Math.min(255, Math.max(0, ((v - lo) * span) | 0));
          const lit = 0.55 + 0.45 * s;
          const grey = 255 * s * (1 - alpha);
          px[dst] = grey + alpha * lit * LUT[k];
          px[dst + 1] = grey + alpha * lit * LUT[k + 1];
          px[dst + 2] = grey + alpha * lit * LUT[k + 2];
        }
        px[dst + 3] = 255;
      }
    }
    this.ctx.putImageData(image, 0, 0);
  }

  // --- geometry ---------------------------------------------------------------------------

  /** The cell under a client (screen) point, with its centre in world coordinates; null off the map. */
  cellAt(clientX, clientY) {
    if (!this.grid) return null;
    const box = this.canvas.getBoundingClientRect();
    const fx = ((clientX - box.left) / box.width) * this.grid.width;
    const fy = ((clientY - box.top) / box.height) * this.grid.height;
    if (!(fx >= 0 && fy >= 0 && fx < this.grid.width && fy < this.grid.height)) return null;
    return this.cell(this.grid.height - 1 - Math.floor(fy), Math.floor(fx));
  }

  cell(row, col) {
    const { width, resolution, origin } = this.grid;
    return { row, col, index: row * width + col,
      x: origin[0] + (col + 0.5) * resolution, y: origin[1] + (row + 0.5) * resolution };
  }

  /** The cell holding a world point, or null off the map. */
  cellOfWorld(x, y) {
    const { width, height, resolution, origin } = this.grid;
    const col = Math.floor((x - origin[0]) / resolution);
    const row = Math.floor((y - origin[1]) / resolution);
    return row >= 0 && col >= 0 && row < height && col < width ? this.cell(row, col) : null;
  }

  /** World point → overlay units (one unit per cell, y down from the top row). */
  toOverlay(x, y) {
    const { height, resolution, origin } = this.grid;
    return [(x - origin[0]) / resolution, height - (y - origin[1]) / resolution];
  }

  // --- zoom and pan -----------------------------------------------------------------------

  fit() {
    if (!this.grid) return;
    const box = this.viewport.getBoundingClientRect();
    this.scale = Math.min(box.width / this.grid.width, box.height / this.grid.height);
    this.tx = (box.width - this.grid.width * this.scale) / 2;
    this.ty = (box.height - this.grid.height * this.scale) / 2;
    this.apply();
  }

  /** Zoom by ``factor`` keeping the viewport point (px, py) fixed (default: the centre). */
  zoomBy(factor, px, py) {
    const box = this.viewport.getBoundingClientRect();
    const x = px ?? box.width / 2;
    const y = py ?? box.height / 2;
    const scale = Math.min(MAX_SCALE, Math.max(MIN_SCALE, this.scale * factor));
    this.tx = x - ((x - this.tx) * scale) / this.scale;
    this.ty = y - ((y - this.ty) * scale) / this.scale;
    this.scale = scale;
    this.apply();
  }

  panBy(dx, dy) {
    this.tx += dx;
    this.ty += dy;
    this.apply();
  }

  apply() {
    this.stage.style.transform = `translate(${this.tx}px, ${this.ty}px) scale(${this.scale})`;
    this.drawOverlay();
  }

  // --- overlay ----------------------------------------------------------------------------

  /** Paths: [{points: [[x, y], …] world, color, label, cost}]. */
  setPaths(paths) {
    this.pathList = paths;
    this.drawOverlay();
  }

  /** Marks: {start: {x, y} | null, goal: {x, y} | null}. */
  setMarks(marks) {
    this.markList = marks;
    this.drawOverlay();
  }

  drawOverlay() {
    this.paths.replaceChildren();
    this.marks.replaceChildren();
    if (!this.grid) return;
    const unit = 1 / this.scale; // overlay units per screen pixel
    for (const path of this.pathList) {
      const points = path.points.map(([x, y]) => this.toOverlay(x, y).map((v) => v.toFixed(3)).join(",")).join(" ");
      this.paths.append(svg("polyline", { class: "path-casing", points, "stroke-width": 6 * unit }));
      this.paths.append(svg("polyline", { class: "path", points, stroke: path.color, "stroke-width": 3.5 * unit,
        "data-scorer": path.label, "data-cost": path.cost ?? "" }));
    }
    for (const [name, point] of Object.entries(this.markList)) {
      if (!point) continue;
      const [cx, cy] = this.toOverlay(point.x, point.y);
      this.marks.append(svg("circle", { class: `mark-${name}`, cx, cy, r: 6 * unit, "stroke-width": 1.5 * unit }));
    }
    if (this.cursor) {
      const { row, col } = this.cursor;
      this.marks.append(svg("rect", { class: "cursor", x: col, y: this.grid.height - 1 - row, width: 1, height: 1,
        "stroke-width": 2 * unit }));
    }
  }

  // --- input ------------------------------------------------------------------------------

  listen() {
    const vp = this.viewport;
    let drag = null;
    vp.addEventListener("pointerdown", (event) => {
      if (event.button !== 0) return;
      drag = { x: event.clientX, y: event.clientY, tx: this.tx, ty: this.ty, moved: false };
      vp.setPointerCapture(event.pointerId);
    });
    vp.addEventListener("pointermove", (event) => {
      if (drag) {
        const dx = event.clientX - drag.x;
        const dy = event.clientY - drag.y;
        if (drag.moved || Math.hypot(dx, dy) > 4) {
          drag.moved = true;
          this.tx = drag.tx + dx;
          this.ty = drag.ty + dy;
          this.apply();
          return;
        }
      }
      this.onHover(this.cellAt(event.clientX, event.clientY));
    });
    vp.addEventListener("pointerup", (event) => {
      const click = drag && !drag.moved;
      drag = null;
      if (!click) return;
      const cell = this.cellAt(event.clientX, event.clientY);
      if (cell) this.onPick(cell);
    });
    vp.addEventListener("pointercancel", () => { drag = null; });
    vp.addEventListener("wheel", (event) => {
      if (!this.grid) return;
      event.preventDefault();
      const box = vp.getBoundingClientRect();
      this.zoomBy(Math.exp(-event.deltaY / 300), event.clientX - box.left, event.clientY - box.top);
    }, { passive: false });
    vp.addEventListener("keydown", (event) => this.key(event));
  }

  key(event) {
    if (!this.grid) return;
    const moves = { ArrowLeft: [0, -1], ArrowRight: [0, 1], ArrowUp: [1, 0], ArrowDown: [-1, 0] };
    const move = moves[event.key];
    if (move && event.shiftKey) {
      this.panBy(-move[1] * PAN_STEP, move[0] * PAN_STEP);
    } else if (move) {
      const { width, height } = this.grid;
      const from = this.cursor ?? this.cell(Math.floor(height / 2), Math.floor(width / 2));
      const step = event.altKey ? 10 : 1;
      const row = Math.min(height - 1, Math.max(0, from.row + move[0] * step));
      const col = Math.min(width - 1, Math.max(0, from.col + move[1] * step));
      this.cursor = this.cell(row, col);
      this.drawOverlay();
      this.onHover(this.cursor);
    } else if ((event.key === "Enter" || event.key === " ") && this.cursor) {
      this.onPick(this.cursor);
    } else if (event.key === "+" || event.key === "=") {
      this.zoomBy(1.25);
    } else if (event.key === "-") {
      this.zoomBy(0.8);
    } else if (event.key === "0") {
      this.fit();
    } else {
      return;
    }
    event.preventDefault();
  }
}
