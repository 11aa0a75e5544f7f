// The live view of one job, fed by ONE Server-Sent Events stream (GET /api/v1/jobs/{id}/events).
//
// Opening it (or reloading the page) first rebuilds the state from the job's history, then streams
// with ?after=<last seq>; EventSource's own reconnections send Last-Event-ID, so nothing is lost or
// repeated. The stream ends after a terminal status, and the view then closes it (otherwise
// EventSource would reconnect forever).

import { api, eventsUrl, jobHistory } from "./api.js";
import { axis, Chart, cycleAxis, dashed, LIMIT_COLOUR, line, PALETTE, scatter, stepped, valueFmt } from "./charts.js";
import {
  celsius,
  duration,
  h,
  marginOf,
  num,
  percent,
  say,
  seconds,
  statusBadge,
  TERMINAL,
} from "./format.js";
import { overLimit, resultPanel, stageOf } from "./results.js";
import { bestCycleEvent } from "./summaries.js";

const RECENT_ROWS = 8;

/** A cycle's limit events, shortened for the table (the full text is the cell's title). */
function limitCell(c) {
  const ev = c.events || [];
  if (ev.length) return ev.length === 1 ? ev[0] : `${ev[0]} (+${ev.length - 1})`;
  return c.violation ? "over a limit" : "";
}

export class LiveJob {
  constructor(container, jobId) {
    this.container = container;
    this.jobId = jobId;
    this.lastSeq = 0;
    this.status = null;
    this.meta = null;
    this.cycles = []; // cycle events' data, in order
    this.charts = [];
    this.es = null;
    this.closed = false;
    this.batch = false; // while replaying history: draw once at the end
    this.build();
  }

  build() {
    const id = this.jobId;
    this.el = {
      title: h("h2#live-title", {}, `Job #${id}`),
      status: h("span#live-status", { "aria-live": "polite" }),
      reason: h("p#live-reason.muted.small"),
      cancel: h("button#cancel-job.danger", { type: "button", disabled: true }, "Cancel job"),
      trajectory: h("a#live-trajectory.button.secondary", { href: `#/trajectory/${id}`, hidden: true }, "Trajectory"),
      progress: h("progress#live-progress", { max: "1", value: "0", "aria-label": "progress" }),
      progressText: h("span#live-progress-text.small"),
      stream: h("span#live-stream.muted.small"),
      stats: h("dl#live-stats.stats"),
      msg: h("div.msgs", { role: "status", "aria-live": "polite" }),
      charts: h("div#live-charts.live-charts"),
      recent: h("tbody"),
      recentWrap: h("div.table-wrap"),
      result: h("div#live-result"),
    };
    const e = this.el;
    e.cancel.addEventListener("click", () => this.cancel());
    e.recentWrap.append(
      h(
        "table.data.compact#recent-cycles",
        {},
        h("caption", {}, "Latest cycles"),
        h(
          "thead",
          {},
          h(
            "tr",
            {},
            h("th.num", { scope: "col" }, "Cycle"),
            h("th", { scope: "col" }, "Stage · phase"),
            h("th", { scope: "col" }, "Ran"),
            h("th.num", { scope: "col" }, "Cycle time"),
            h("th.num", { scope: "col" }, "Best so far"),
            h("th.num", { scope: "col" }, "Hottest predicted"),
            h("th.num", { scope: "col", title: "T_max − the upper bound at the job's confidence" }, "Margin (upper)"),
            h("th.num", { scope: "col" }, "Max constraint"),
            h("th", { scope: "col" }, "Limit events"),
          ),
        ),
        e.recent,
      ),
    );
    this.container.replaceChildren(
      h(
        "div.live-head",
        {},
        h("div", {}, e.title, h("div.live-status-line", {}, e.status, " ", e.reason)),
        h("div.row", {}, e.trajectory, e.cancel),
      ),
      h("div.progress-line", {}, e.progress, e.progressText, e.stream),
      e.msg,
      e.stats,
      e.result,
      e.charts,
      e.recentWrap,
    );
  }

  async start() {
    try {
      const job = await api.get(`/jobs/${this.jobId}`);
      if (this.closed) return;
      this.setJob(job);
      this.batch = true;
      const { last, jobStatus } = await jobHistory(this.jobId, {
        onPage: (items) => items.forEach((ev) => this.apply(ev.kind, ev.data, ev.seq)),
      });
      this.batch = false;
      this.lastSeq = Math.max(this.lastSeq, last);
      this.redraw();
      if (this.closed) return;
      if (TERMINAL.has(jobStatus) && TERMINAL.has(this.status)) {
        this.el.stream.textContent = "finished; rebuilt from the job's history";
        this.finish();
        return;
      }
      this.connect();
    } catch (err) {
      this.batch = false;
      say(this.el.msg, `Could not load job #${this.jobId}: ${err.message}`, "error");
    }
  }

  connect() {
    if (this.closed) return;
    const es = new EventSource(eventsUrl(this.jobId, this.lastSeq));
    this.es = es;
    const handler = (kind) => (e) => {
      const seq = Number(e.lastEventId);
      if (Number.isFinite(seq) && seq <= this.lastSeq) return; // already had it
      if (Number.isFinite(seq)) this.lastSeq = seq;
      let data;
      try {
        data = JSON.parse(e.data);
      } catch {
        return;
      }
      this.apply(kind, data, seq);
    };
    for (const kind of ["status", "meta", "cycle", "progress"]) es.addEventListener(kind, handler(kind));
    es.onopen = () => {
      this.el.stream.textContent = this.lastSeq ? `live · resumed after event ${this.lastSeq}` : "live";
      this.el.stream.dataset.state = "open";
    };
    es.onerror = () => {
      if (this.closed || TERMINAL.has(this.status)) {
        es.close();
        return;
      }
      if (es.readyState === EventSource.CLOSED) {
        // a refused stream (e.g. HTTP error) is not retried by the browser: retry ourselves
        this.el.stream.textContent = "stream lost; retrying…";
        this.el.stream.dataset.state = "retry";
        this.es = null;
        setTimeout(() => this.connect(), 3000);
      } else {
        this.el.stream.textContent = "stream interrupted; reconnecting…";
        this.el.stream.dataset.state = "reconnecting";
      }
    };
  }

  stop() {
    this.closed = true;
    this.es?.close();
    this.es = null;
    for (const c of this.charts) c.destroy();
    this.charts = [];
  }

  setJob(job) {
    this.job = job;
    this.el.title.textContent = `Job #${job.id} · ${job.label}`;
    this.el.recentWrap.hidden = job.kind !== "optimisation";
    this.setStatus(job.status, null, job.outcome);
    if (job.cancel_requested && !TERMINAL.has(job.status)) this.el.reason.textContent = "cancel requested…";
    if (job.error) say(this.el.msg, job.error, "error");
  }

  setStatus(status, data, outcome = data?.outcome ?? null) {
    this.status = status;
    this.el.status.replaceChildren(statusBadge(status, outcome));
    if (data) {
      const parts = [data.reason, data.attempt > 1 ? `attempt ${data.attempt}` : null].filter(Boolean);
      this.el.reason.textContent = parts.join(" · ");
      if (data.error) say(this.el.msg, data.error, "error");
    }
    const active = status === "queued" || status === "running";
    this.el.cancel.disabled = !active || Boolean(this.job?.cancel_requested);
    this.el.cancel.hidden = !active;
    const traj = this.job?.kind === "optimisation" && (status === "succeeded" || this.cycles.length > 0);
    this.el.trajectory.hidden = !traj;
  }

  apply(kind, data, seq) {
    if (Number.isFinite(seq)) this.lastSeq = Math.max(this.lastSeq, seq);
    if (kind === "status") {
      this.setStatus(data.status, data);
      if (TERMINAL.has(data.status) && !this.batch) this.finish();
    } else if (kind === "meta") {
      this.meta = data;
      this.makeCharts();
    } else if (kind === "cycle") {
      if (!this.meta) {
        this.meta = {
          point_names: (data.predicted_temperature_c || []).map((_, i) => `point ${i + 1}`),
          constraint_names: (data.constraints || []).map((_, i) => `g${i + 1}`),
          t_max_c: data.t_max_c,
          max_cycles: data.max_cycles,
        };
        this.makeCharts();
      }
      this.cycles.push(data);
      if (!this.batch) this.redraw();
    } else if (kind === "progress") {
      this.phase = data;
      if (!this.batch) this.redrawProgress();
    }
  }

  async finish() {
    this.es?.close();
    this.es = null;
    this.el.stream.textContent = "stream ended";
    this.el.stream.dataset.state = "ended";
    this.redraw();
    try {
      const job = await api.get(`/jobs/${this.jobId}`);
      if (this.closed) return;
      this.job = job;
      this.setStatus(job.status, null, job.outcome);
      this.showResult(job);
      if (job.kind === "optimisation" && !this.cycles.length) {
        this.el.msg.append(h("p.msg.msg-info", {}, "No cycle ran before the job ended."));
      }
    } catch {
      /* the status is shown already */
    }
  }

  showResult(job) {
    this.el.result.replaceChildren(resultPanel(job, this.meta?.point_names) ?? "");
    if (job.kind === "identification" && job.result?.thermal_model_id) {
      this.el.msg.replaceChildren(
        h(
          "p.msg.msg-ok",
          {},
          "Identified ",
          h("a", { href: `#/models/${job.result.thermal_model_id}` }, `${job.result.name} v${job.result.version}`),
          ` from ${job.result.runs} runs (mean held-out error ${percent(job.result.mean_rel_error)}).`,
        ),
      );
    }
  }

  async cancel() {
    this.el.cancel.disabled = true;
    try {
      const job = await api.post(`/jobs/${this.jobId}/cancel`);
      this.job = job;
      this.el.reason.textContent = TERMINAL.has(job.status) ? "cancelled" : "cancel requested…";
      if (TERMINAL.has(job.status)) this.setStatus(job.status, null, job.outcome);
    } catch (err) {
      this.el.cancel.disabled = false;
      say(this.el.msg, `Cancel refused: ${err.message}`, "error");
    }
  }

  // ----- drawing -------------------------------------------------------------------------------------
  makeCharts() {
    for (const c of this.charts) c.destroy();
    this.el.charts.replaceChildren();
    if (this.job?.kind === "identification") return;
    const m = this.meta;
    const points = m.point_names || [];
    const tMax = m.t_max_c;
    const sameLimit = !Array.isArray(tMax) || new Set(tMax).size === 1;
    const boxes = [h("div#chart-cycle-time"), h("div#chart-temperature"), h("div#chart-constraints")];
    this.el.charts.append(h("div.chart-wide", {}, boxes[0]), h("div.chart-pair", {}, boxes[1], boxes[2]));
    this.ctChart = new Chart(boxes[0], {
      title: "Cycle time per cycle (s)",
      height: 170,
      scales: { x: { time: false } },
      axes: [cycleAxis(), axis("cycle time (s)", { values: (u, v) => v.map((x) => num(x, 2)) })],
      series: [
        { label: "cycle", value: valueFmt(0) },
        line("measured", PALETTE[0], { points: { show: true, size: 4 }, value: valueFmt(3, " s") }),
        stepped("best so far", PALETTE[2], { value: valueFmt(3, " s") }),
        scatter("screened candidate (model)", "#b0b6bf", { value: valueFmt(3, " s") }),
        ...this.cycleMarkSeries(),
      ],
    });
    const tSeries = points.map((name, i) => line(name, PALETTE[i % PALETTE.length], { value: valueFmt(1, " °C") }));
    const limits = sameLimit
      ? [dashed("T_max", LIMIT_COLOUR, { width: 2, value: valueFmt(1, " °C") })]
      : points.map((name, i) => dashed(`T_max ${name}`, PALETTE[i % PALETTE.length], { value: valueFmt(1, " °C") }));
    this.tChart = new Chart(boxes[1], {
      title: "Predicted stabilised temperature (°C)",
      height: 190,
      scales: { x: { time: false } },
      axes: [cycleAxis(), axis("°C")],
      series: [{ label: "cycle", value: valueFmt(0) }, ...tSeries, ...limits, ...this.bandSeries(points)],
      bands: this.bands(points.length, limits.length),
    });
    const names = m.constraint_names || [];
    this.gChart = new Chart(boxes[2], {
      title: "Constraint values (≤ 0 is feasible)",
      height: 190,
      scales: { x: { time: false } },
      axes: [cycleAxis(), axis("g", { values: (u, v) => v.map((x) => num(x, 2)) })],
      series: [
        { label: "cycle", value: valueFmt(0) },
        ...names.map((n, i) => line(n.replace(/^thermal:/, ""), PALETTE[i % PALETTE.length], { value: valueFmt(3) })),
        dashed("bound", LIMIT_COLOUR, { width: 2, value: valueFmt(0) }),
      ],
    });
    this.charts = [this.ctChart, this.tChart, this.gChart];
    this.sameLimit = sameLimit;
  }

  redraw() {
    this.redrawProgress();
    if (this.batch || !this.meta || !this.ctChart) return;
    const cs = this.cycles;
    const x = cs.map((c) => c.cycle);
    this.ctChart.set(
      [
        x,
        cs.map((c) => c.cycle_time_s),
        cs.map((c) => c.best_cycle_time_s ?? null),
        cs.map((c) => (c.screened ? c.answer_cycle_time_s : null)),
        ...this.cycleMarkData(cs),
      ],
      cs.length,
    );
    const nP = this.meta.point_names?.length || 0;
    const temps = [];
    for (let i = 0; i < nP; i++) temps.push(cs.map((c) => c.predicted_temperature_c?.[i] ?? null));
    const lim = (c, i) => (Array.isArray(c.t_max_c) ? c.t_max_c[i] : (c.t_max_c ?? null));
    const limits = this.sameLimit
      ? [cs.map((c) => lim(c, 0))]
      : Array.from({ length: nP }, (_, i) => cs.map((c) => lim(c, i)));
    this.tChart.set([x, ...temps, ...limits, ...this.bandData(cs, nP)], cs.length);
    const nG = this.meta.constraint_names?.length || 0;
    const g = [];
    for (let k = 0; k < nG; k++) g.push(cs.map((c) => c.constraints?.[k] ?? null));
    this.gChart.set([x, ...g, cs.map(() => 0)], cs.length);
    this.redrawStats();
    this.redrawRecent();
  }

  // ----- issue 14: expected cycle, cycles over a limit, the prediction band ---------------------------
  cycleMarkSeries() {
    return [
      line("expected (waits at mean)", PALETTE[3], { dash: [2, 3], value: valueFmt(3, " s") }),
      scatter("limit event / violation", LIMIT_COLOUR, { value: valueFmt(3, " s") }),
    ];
  }

  cycleMarkData(cs) {
    return [cs.map((c) => c.expected_cycle_time_s ?? null), cs.map((c) => (overLimit(c) ? c.cycle_time_s : null))];
  }

  bandSeries(points) {
    const conf = this.meta?.confidence;
    const tag = Number.isFinite(conf) && conf > 0 ? `upper ${percent(conf, 0)}` : "upper";
    return points.map((name, i) =>
      dashed(`${name} ${tag}`, PALETTE[i % PALETTE.length], { dash: [2, 3], width: 1, value: valueFmt(1, " °C") }),
    );
  }

  /** uPlot bands between each point's prediction (series 1+i) and its upper bound (after the limits). */
  bands(nP, nLimits) {
    return Array.from({ length: nP }, (_, i) => ({
      series: [1 + nP + nLimits + i, 1 + i],
      fill: `${PALETTE[i % PALETTE.length]}22`,
    }));
  }

  bandData(cs, nP) {
    const up = [];
    for (let i = 0; i < nP; i++) up.push(cs.map((c) => c.predicted_upper_c?.[i] ?? null));
    const withBand = cs.filter((c) => Array.isArray(c.predicted_upper_c)).length;
    if (this.tChart) this.tChart.container.dataset.bandPoints = String(withBand);
    return up;
  }

  redrawProgress() {
    const e = this.el;
    const last = this.cycles[this.cycles.length - 1];
    if (this.job?.kind === "identification") {
      const p = this.status === "succeeded" ? 1 : (this.phase?.progress ?? 0);
      e.progress.value = p;
      e.progressText.textContent = `${percent(p, 0)} · ${this.phase?.phase ?? this.status ?? ""}`;
      return;
    }
    if (!last) {
      e.progress.value = TERMINAL.has(this.status) ? 1 : 0;
      e.progressText.textContent = this.status === "queued" ? "queued…" : this.status === "running" ? "starting…" : "";
      return;
    }
    e.progress.value = last.progress ?? 0;
    const total = last.max_cycles ?? this.meta?.max_cycles;
    const parts = [
      percent(last.progress, 0),
      `cycle ${last.cycle + 1}${total ? ` of ${total}` : ""}`,
      `elapsed ${duration(last.elapsed_s)}`,
    ];
    if (!TERMINAL.has(this.status)) parts.push(`about ${duration(last.eta_s)} left`);
    e.progressText.textContent = parts.join(" · ");
  }

  redrawStats() {
    const cs = this.cycles;
    if (!cs.length) return;
    const first = cs[0];
    const last = cs[cs.length - 1];
    const best = bestCycleEvent(cs);
    const nominal = first.expected_cycle_time_s ?? first.cycle_time_s; // best so far is expected too
    const bestT = last.best_cycle_time_s;
    const margin = best ? marginOf(best.t_max_c, best.predicted_upper_c ?? best.predicted_temperature_c) : null;
    const over = cs.filter((c) => overLimit(c) || (c.constraints || []).some((g) => g > 0)).length;
    const withEvents = cs.filter((c) => (c.events?.length ?? 0) > 0).length;
    const screened = cs.filter((c) => c.screened).length;
    const stat = (k, v, id) => [h("dt", {}, k), h("dd", id ? { id } : {}, v)];
    this.el.stats.replaceChildren(
      ...stat("nominal cycle", seconds(nominal), "stat-nominal"),
      ...stat("best so far", seconds(bestT), "stat-best"),
      ...stat("gain", Number.isFinite(bestT) && nominal ? percent(1 - bestT / nominal) : "—", "stat-gain"),
      ...stat("margin (best, upper)", celsius(margin), "stat-margin"),
      ...stat("cycles received", String(cs.length), "stat-cycles"),
      ...stat("screened / over limit", `${screened} / ${over}`),
      ...stat("cycles with a limit event", String(withEvents), "stat-limit-events"),
      ...stat("stage · phase", `${stageOf(last, this.meta?.method)} · ${last.phase || "—"}`, "stat-phase"),
      ...stat("confidence", this.meta?.confidence === undefined ? "—" : percent(this.meta.confidence, 0), "stat-confidence"),
    );
  }

  redrawRecent() {
    const names = this.meta?.point_names || [];
    const rows = this.cycles.slice(-RECENT_ROWS).reverse();
    this.el.recent.replaceChildren(
      ...rows.map((c) => {
        const temps = c.predicted_temperature_c || [];
        let hot = -1;
        temps.forEach((t, i) => {
          if (hot < 0 || t > temps[hot]) hot = i;
        });
        const upper = c.predicted_upper_c || null; // the constraint holds the upper bound to T_max
        const margin = marginOf(c.t_max_c, upper || temps);
        const gmax = Math.max(...(c.constraints || [Number.NaN]));
        return h(
          `tr${overLimit(c) ? ".over-limit" : ""}`,
          {},
          h("td.num", {}, String(c.cycle)),
          h("td", {}, `${stageOf(c, this.meta?.method)} · ${c.phase || "—"}`),
          h("td", {}, c.executed + (c.screened ? " (screened)" : "")),
          h("td.num", {}, seconds(c.cycle_time_s)),
          h("td.num", {}, seconds(c.best_cycle_time_s)),
          h("td.num", {}, hot >= 0 ? `${celsius(temps[hot])}${upper ? ` (≤ ${num(upper[hot], 1)})` : ""} ${names[hot] ?? ""}` : "—"),
          h(`td.num${margin !== null && margin < 0 ? ".bad" : ""}`, {}, celsius(margin)),
          h(`td.num${gmax > 0 ? ".bad" : ""}`, {}, num(gmax, 3)),
          h(`td${overLimit(c) ? ".bad" : ""}`, { title: (c.events || []).join("\n") }, limitCell(c)),
        );
      }),
    );
  }
}
