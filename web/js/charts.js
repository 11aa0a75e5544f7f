// uPlot (vendored, global `uPlot`) wrapped for the views: sizing, palette, scatter and step series.

/* global uPlot */

export const PALETTE = ["#1f77b4", "#d95f02", "#2ca02c", "#9467bd", "#8c564b", "#e7298a", "#17becf", "#7f7f7f"];
export const LIMIT_COLOUR = "#c62828";
export const NOMINAL_COLOUR = "#8a8f98";

export const uPlotAvailable = () => typeof uPlot === "function";

const axisFont = "12px system-ui, sans-serif";

export function axis(label, extra = {}) {
  return { label, labelSize: 18, labelFont: axisFont, font: axisFont, size: 52, space: 24, stroke: "#333", ...extra };
}

/** An x axis of cycle numbers: integer ticks only. */
export function cycleAxis(label = "cycle") {
  return axis(label, { incrs: [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000], size: 40, space: 40 });
}

/**
 * A chart in ``container``: keeps its width to the container's, counts its points in
 * ``data-points`` (what the end-to-end test watches) and can be updated with ``set(data)``.
 */
export class Chart {
  constructor(container, { title, height = 220, series, axes, scales, hooks, legend = true, ...rest }) {
    this.container = container;
    container.classList.add("chart");
    container.dataset.points = "0";
    if (title) container.setAttribute("aria-label", title);
    container.setAttribute("role", "figure");
    this.height = height;
    this.pending = null;
    if (!uPlotAvailable()) {
      container.textContent = "Charts unavailable: vendor/uplot/uPlot.iife.min.js did not load.";
      this.plot = null;
      return;
    }
    const width = Math.max(container.clientWidth || 0, 240);
    const opts = {
      title,
      width,
      height,
      series,
      axes,
      scales,
      hooks,
      legend: { show: legend, live: true },
      cursor: { drag: { x: true, y: false } },
      ...rest,
    };
    this.plot = new uPlot(opts, series.map(() => []), container);
    this.observer = new ResizeObserver(() => this.resize());
    this.observer.observe(container);
  }

  resize() {
    if (!this.plot) return;
    const w = Math.max(this.container.clientWidth, 240);
    if (Math.abs(w - this.plot.width) > 1) this.plot.setSize({ width: w, height: this.height });
  }

  /** Replace the data; several calls within a frame draw once. */
  set(data, points) {
    this.container.dataset.points = String(points ?? data[0]?.length ?? 0);
    if (!this.plot) return;
    const first = this.pending === null;
    this.pending = data;
    if (first) {
      requestAnimationFrame(() => {
        const d = this.pending;
        this.pending = null;
        this.plot.setData(d);
      });
    }
  }

  destroy() {
    this.observer?.disconnect();
    this.plot?.destroy();
    this.plot = null;
  }
}

export function line(label, colour, extra = {}) {
  return { label, stroke: colour, width: 1.5, spanGaps: true, points: { show: false }, ...extra };
}

export function dashed(label, colour, extra = {}) {
  return line(label, colour, { dash: [6, 4], width: 1.5, ...extra });
}

export function stepped(label, colour, extra = {}) {
  const paths = uPlotAvailable() ? uPlot.paths.stepped({ align: 1 }) : undefined;
  return line(label, colour, { paths, width: 2, ...extra });
}

export function scatter(label, colour, extra = {}) {
  return {
    label,
    stroke: colour,
    fill: colour,
    paths: () => null,
    points: { show: true, size: 5, stroke: colour, fill: colour, width: 1 },
    ...extra,
  };
}

export function valueFmt(digits, suffix = "") {
  return (u, v) => (v === null || v === undefined ? "—" : `${Number(v).toFixed(digits)}${suffix}`);
}

/**
 * Scatter data for uPlot's shared x: ``groups`` = [{x: [...], y: [...]}] (one per series) →
 * [xs, ys_1, …] with the x values of every group sorted and nulls where a group has no point.
 */
export function scatterData(groups, { positiveX = false } = {}) {
  const all = [];
  groups.forEach((g, gi) => {
    g.x.forEach((x, i) => {
      const y = g.y[i];
      if (!Number.isFinite(x) || !Number.isFinite(y)) return;
      if (positiveX && x <= 0) return;
      all.push([x, gi, y]);
    });
  });
  all.sort((a, b) => a[0] - b[0]);
  const xs = all.map((p) => p[0]);
  const cols = groups.map(() => new Array(all.length).fill(null));
  all.forEach(([, gi, y], i) => {
    cols[gi][i] = y;
  });
  return { data: [xs, ...cols], points: all.length };
}
