// Warm-up and supervision (#/warmup/ID): the predicted temperature per point over 8 h from cold for the
// nominal and the optimised cycle of a job (T_max, 95 % band, time to within 1 K of stabilised, the
// time constants), and for a monitor job its alarms as they arrive on the job's event stream.

import { api, eventsUrl } from "../api.js";
import { axis, Chart, dashed, LIMIT_COLOUR, line, PALETTE } from "../charts.js";
import { h, num, say } from "../format.js";

function curveChart(box, title, view) {
  const names = view.point_names;
  const hottest = view.stabilized_c.indexOf(Math.max(...view.stabilized_c));
  const series = [
    { label: "t (h)" },
    ...names.map((n, j) => line(n, PALETTE[j % PALETTE.length])),
    dashed("T_max", LIMIT_COLOUR),
    dashed(`${names[hottest]} +95 %`, PALETTE[hottest % PALETTE.length], { width: 1 }),
    dashed(`${names[hottest]} −95 %`, PALETTE[hottest % PALETTE.length], { width: 1 }),
  ];
  const el = h(`div.warmup-chart`, { dataset: { cycle: title } });
  box.append(h("h3", {}, `${title} cycle (${num(view.cycle_time_s, 3)} s)`), el);
  const chart = new Chart(el, {
    title: `${title}: predicted temperature from cold`,
    height: 260,
    series,
    axes: [axis("hours"), axis("°C", { values: (u, vs) => vs.map((v) => num(v, 0)) })],
    scales: { x: { time: false } },
  });
  const t = view.t_h;
  const temp = view.temperature_c;
  const band = view.band_k;
  const data = [
    t,
    ...names.map((_, j) => temp.map((row) => row[j])),
    t.map(() => Math.min(...view.t_max_c)),
    temp.map((row, i) => row[hottest] + band[i][hottest]),
    temp.map((row, i) => row[hottest] - band[i][hottest]),
  ];
  chart.set(data, t.length);
  const rows = names.map((n, j) =>
    h(
      "tr",
      {},
      h("th", { scope: "row" }, n),
      h("td", {}, num(view.stabilized_c[j], 1)),
      h("td.time-to-within", {}, num(view.time_to_within_h[j], 2)),
      h("td", {}, view.time_constants_h[j].map((x) => num(x, 2)).join(" / ")),
      h(
        "td",
        {},
        view.time_constants_ci95_h[j].map((ci) => `${num(ci[0], 2)}–${num(ci[1], 2)}`).join(" / "),
      ),
    ),
  );
  box.append(
    h(
      "table.table.warmup-table",
      {},
      h(
        "thead",
        {},
        h(
          "tr",
          {},
          h("th", {}, "point"),
          h("th", {}, "stabilised (°C)"),
          h("th", {}, `within ${view.tolerance_k} K after (h)`),
          h("th", {}, "time constants τ (h)"),
          h("th", {}, "95 % intervals (h)"),
        ),
      ),
      h("tbody", {}, ...rows),
    ),
  );
  return chart;
}

export function mount(root, routeInfo) {
  const msg = h("div.msgs", { role: "status", "aria-live": "polite" });
  const curves = h("section#warmup.panel", { "aria-labelledby": "warmup-title" }, h("h2#warmup-title", {}, "Warm-up"));
  const alarmList = h("ul#alarm-list.alarm-list", { "aria-live": "polite" });
  const alarms = h(
    "section#alarms.panel",
    { "aria-labelledby": "alarms-title" },
    h("h2#alarms-title", {}, "Alarms"),
    alarmList,
  );
  root.append(h("div.view-head", {}, h("h1", {}, "Warm-up and supervision"), msg), curves, alarms);
  const charts = [];
  let es = null;
  const id = routeInfo.id;
  if (id === null) {
    say(msg, "Open #/warmup/ID with an optimisation or monitor job's id (the job list links there).");
    return {};
  }

  function addAlarm(a) {
    alarmList.querySelector(".muted")?.remove();
    alarmList.append(
      h(
        "li.alarm",
        { dataset: { kind: a.kind, point: a.point } },
        h("strong", {}, `${num(a.t_h, 2)} h · ${a.kind}`),
        " ",
        a.message,
      ),
    );
  }

  async function load() {
    try {
      const job = await api.get(`/jobs/${id}`);
      const w = await api.get(`/jobs/${id}/warmup?hours=8`);
      charts.push(curveChart(curves, "Nominal", w.nominal));
      if (w.optimized) charts.push(curveChart(curves, "Optimised", w.optimized));
      if (job.kind === "monitor") {
        alarmList.append(h("li.muted", {}, "No alarm yet."));
        es = new EventSource(eventsUrl(id, 0));
        es.addEventListener("alarm", (ev) => addAlarm(JSON.parse(ev.data)));
        es.addEventListener("status", (ev) => {
          const s = JSON.parse(ev.data).status;
          if (["succeeded", "failed", "cancelled", "interrupted"].includes(s)) es.close();
        });
      } else {
        alarmList.append(h("li.muted", {}, "Alarms come from monitor jobs."));
      }
    } catch (err) {
      say(msg, `Could not load the warm-up of job ${id}: ${err.message}`, "error");
    }
  }
  load();
  return {
    cleanup() {
      es?.close();
      for (const c of charts) c.destroy();
    },
  };
}

