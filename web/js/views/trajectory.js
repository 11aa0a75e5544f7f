// Trajectory: velocity and torque of the nominal cycle against the optimised one, and the 3D view
// of the Rx90 (the viser viewer in an iframe, loaded with both cycles on request).

/* global uPlot */

import { api } from "../api.js";
import { axis, Chart, dashed, LIMIT_COLOUR, line, NOMINAL_COLOUR, PALETTE, uPlotAvailable, valueFmt } from "../charts.js";
import { h, num, percent, say, seconds, statusBadge } from "../format.js";
import { profileTable } from "../results.js";

export function webglAvailable() {
  try {
    const canvas = document.createElement("canvas");
    return Boolean(canvas.getContext("webgl2") || canvas.getContext("webgl"));
  } catch {
    return false;
  }
}

/** Each motion's profile status and stretch at the answer (issue 15), from the result's descriptors. */
function profilesPanel(job) {
  const table = profileTable(job.result?.descriptors);
  return table ? h("section.panel#traj-profiles", {}, table) : null;
}

export function mount(root, routeInfo) {
  const msg = h("div.msgs", { role: "status", "aria-live": "polite" });
  const picker = h("select#traj-job");
  const summary = h("div#traj-summary");
  const jointBox = h("fieldset.joints", {}, h("legend", {}, "Joint"));
  const velBox = h("div#chart-velocity");
  const torBox = h("div#chart-torque");
  const viewerMsg = h("div#viewer-msg.msgs", { role: "status", "aria-live": "polite" });
  const replayBtn = h("button#viewer-replay", { type: "button", disabled: true }, "Show both cycles in the 3D view");
  const viewerFrame = h("div#viewer-frame.viewer-frame");
  for (let j = 0; j < 6; j++) {
    const id = `joint-${j + 1}`;
    jointBox.append(
      h("input", { type: "radio", name: "joint", id, value: String(j), checked: j === 0 }),
      h("label", { for: id }, `J${j + 1}`),
    );
  }
  const segments = h("div#traj-segments");
  root.append(
    h(
      "div.view-head",
      {},
      h("h1", {}, "Trajectory"),
      h("div.row", {}, h("label", { for: "traj-job" }, "Job"), picker),
      msg,
    ),
    h(
      "div.grid-1-1",
      {},
      h(
        "div",
        {},
        summary,
        h(
          "section.panel",
          { "aria-labelledby": "traj-plots-title" },
          h("div.panel-head", {}, h("h2#traj-plots-title", {}, "Nominal against optimised"), jointBox),
          velBox,
          torBox,
        ),
      ),
      h(
        "div",
        {},
        h(
          "section.panel",
          { "aria-labelledby": "viewer-title" },
          h("div.panel-head", {}, h("h2#viewer-title", {}, "3D view"), replayBtn),
          viewerMsg,
          viewerFrame,
        ),
        segments,
      ),
    ),
  );

  let jobId = routeInfo.id;
  let traces = null;
  let robot = null;
  let charts = [];
  let viewer = null;
  let viewerReady = false; // enabled on the server and WebGL here
  let stopped = false;

  jointBox.addEventListener("change", () => drawCharts());
  picker.addEventListener("change", () => {
    location.hash = `#/trajectory/${picker.value}`;
  });
  replayBtn.addEventListener("click", replay);

  async function loadJobs() {
    try {
      const page = await api.get("/jobs?kind=optimisation&limit=100");
      const items = page.items;
      if (!items.length) {
        picker.replaceChildren(h("option", { value: "" }, "no optimisation job yet"));
        say(msg, "No optimisation job yet: start one under Jobs.", "info");
        return;
      }
      if (jobId === null) {
        // the newest job with an answer (an infeasible one succeeded without any: issue 14)
        jobId = (items.find((j) => j.status === "succeeded" && j.outcome?.answer !== false) || items[0]).id;
        history.replaceState(null, "", `#/trajectory/${jobId}`);
      }
      picker.replaceChildren(
        ...items.map((j) => h("option", { value: j.id, selected: j.id === jobId }, `#${j.id} ${j.label} (${j.outcome?.answer === false ? j.outcome.value : j.status})`)),
      );
      if (!items.some((j) => j.id === jobId)) {
        picker.prepend(h("option", { value: jobId, selected: true }, `#${jobId}`));
      }
      await show(jobId);
    } catch (err) {
      say(msg, `Could not list the jobs: ${err.message}`, "error");
    }
  }

  async function show(id) {
    jobId = id;
    picker.value = String(id);
    say(msg, "");
    traces = null;
    drawCharts();
    try {
      const [job, tr] = await Promise.all([api.get(`/jobs/${id}`), api.get(`/jobs/${id}/trajectories`)]);
      if (stopped || id !== jobId) return;
      traces = tr;
      renderSummary(job, tr);
      drawCharts();
      replayBtn.disabled = !(viewerReady && (tr.nominal || tr.best));
      if (!tr.nominal && !tr.best) {
        say(msg, `Job #${id} has no stored cycle yet (${job.status}).`, "info");
      }
    } catch (err) {
      say(msg, `Could not load job #${id}: ${err.message}`, "error");
    }
  }

  function renderSummary(job, tr) {
    const n = tr.nominal;
    const b = tr.best;
    const gain = n && b ? 1 - b.cycle_time_s / n.cycle_time_s : null;
    const segRows = [];
    const segs = (n?.segments || b?.segments || []).map((s, i) => ({ s, i }));
    for (const { s, i } of segs) {
      const bs = b?.segments?.[i];
      const dn = s.end_s - s.start_s;
      const db = bs ? bs.end_s - bs.start_s : null;
      segRows.push(
        h(
          "tr",
          {},
          h("th", { scope: "row" }, s.label),
          h("td", {}, s.kind),
          h("td.num", {}, seconds(dn)),
          h("td.num", {}, seconds(db)),
          h("td.num", {}, db !== null && dn > 0 ? percent(1 - db / dn) : "—"),
        ),
      );
    }
    summary.replaceChildren(
      h(
        "div.traj-summary.panel",
        {},
        h("span.strong", {}, `Job #${job.id} `),
        statusBadge(job.status, job.outcome),
        h(
          "dl.inline-stats",
          {},
          h("dt", {}, "nominal"),
          h("dd#traj-nominal", { title: n ? `cycle ${n.cycle}` : "" }, n ? seconds(n.cycle_time_s) : "—"),
          h("dt", {}, "optimised"),
          h("dd#traj-best", {}, b ? `${seconds(b.cycle_time_s)} (cycle ${b.cycle})` : "—"),
          h("dt", {}, "gain"),
          h("dd#traj-gain", {}, percent(gain)),
        ),
      ),
    );
    segments.replaceChildren(
      h(
        "section.panel",
        {},
        h(
          "table.data.compact#segments-table",
          {},
          h("caption", {}, "Segments of the cycle"),
          h(
            "thead",
            {},
            h(
              "tr",
              {},
              h("th", { scope: "col" }, "Segment"),
              h("th", { scope: "col" }, "Kind"),
              h("th.num", { scope: "col" }, "Nominal"),
              h("th.num", { scope: "col" }, "Optimised"),
              h("th.num", { scope: "col" }, "Shorter by"),
            ),
          ),
          h("tbody", {}, segRows),
        ),
      ),
      profilesPanel(job) ?? "",
    );
  }

  function joint() {
    return Number(jointBox.querySelector("input:checked")?.value ?? 0);
  }

  function drawCharts() {
    for (const c of charts) c.destroy();
    charts = [];
    velBox.replaceChildren();
    torBox.replaceChildren();
    if (!traces || (!traces.nominal && !traces.best)) return;
    const j = joint();
    const lim = robot?.parameters?.joints?.[j];
    const tables = [];
    const names = [];
    for (const [name, tr] of [
      ["nominal", traces.nominal],
      ["optimised", traces.best],
    ]) {
      if (!tr) continue;
      tables.push({ name, t: tr.t_s, qd: tr.qd_rad_s.map((r) => r[j]), tau: tr.torque_nm.map((r) => r[j]) });
      names.push(name);
    }
    const joinOf = (key) => {
      if (!uPlotAvailable()) return [[]];
      return uPlot.join(tables.map((t) => [t.t, t[key]]));
    };
    const colour = (name) => (name === "nominal" ? NOMINAL_COLOUR : PALETTE[0]);
    const series = (unitText, digits) => [
      { label: "t", value: valueFmt(3, " s") },
      ...names.map((n) =>
        line(`${n}`, colour(n), { width: n === "nominal" ? 1.5 : 2, value: valueFmt(digits, ` ${unitText}`) }),
      ),
    ];
    const addLimits = (data, value, label, unitText) => {
      if (!Number.isFinite(value)) return { data, extra: [] };
      const n = data[0].length;
      return {
        data: [...data, new Array(n).fill(value), new Array(n).fill(-value)],
        extra: [
          dashed(`+${label}`, LIMIT_COLOUR, { value: valueFmt(1, ` ${unitText}`) }),
          dashed(`−${label}`, LIMIT_COLOUR, { value: valueFmt(1, ` ${unitText}`) }),
        ],
      };
    };
    const v = addLimits(joinOf("qd"), lim?.velocity, "limit", "rad/s");
    const vel = new Chart(velBox, {
      title: `J${j + 1} velocity (rad/s)`,
      height: 180,
      scales: { x: { time: false } },
      axes: [axis("time (s)", { space: 50 }), axis("rad/s", { values: (u, vals) => vals.map((x) => num(x, 1)) })],
      series: [...series("rad/s", 3), ...v.extra],
    });
    vel.set(v.data);
    const t = addLimits(joinOf("tau"), lim?.peak_torque, "peak", "N·m");
    const tor = new Chart(torBox, {
      title: `J${j + 1} torque (N·m)`,
      height: 180,
      scales: { x: { time: false } },
      axes: [axis("time (s)", { space: 50 }), axis("N·m", { values: (u, vals) => vals.map((x) => num(x, 0)) })],
      series: [...series("N·m", 1), ...t.extra],
    });
    tor.set(t.data);
    charts = [vel, tor];
  }

  async function setupViewer() {
    try {
      viewer = await api.get("/viewer");
    } catch (err) {
      say(viewerMsg, `Could not ask the server about the 3D view: ${err.message}`, "error");
      return;
    }
    if (stopped) return;
    viewerFrame.replaceChildren();
    if (!viewer.enabled || !viewer.url) {
      viewerFrame.dataset.state = "disabled";
      say(
        viewerMsg,
        "The 3D viewer is not running on this server (THERMOPT_VIEWER_ENABLED is off, or it failed to start). " +
          "The plots work without it.",
        "info",
      );
      replayBtn.disabled = true;
      return;
    }
    if (!webglAvailable()) {
      viewerFrame.dataset.state = "no-webgl";
      say(
        viewerMsg,
        "This browser cannot show the 3D view: WebGL is not available (disabled or no graphics support). " +
          "The plots and the rest of the dashboard work without it.",
        "info",
      );
      replayBtn.disabled = true;
      return;
    }
    viewerFrame.dataset.state = "ready";
    viewerReady = true;
    viewerFrame.append(
      h("iframe#viewer-iframe", {
        src: viewer.url,
        title: "3D view of the Rx90 (viser): choose a trajectory, play, pause, scrub and set the speed in its panel",
        loading: "eager",
        referrerpolicy: "no-referrer",
      }),
    );
    viewerFrame.append(
      h(
        "p.hint",
        {},
        "The viewer has its own controls: trajectory, Play/Pause, time slider, speed. ",
        h("a", { href: viewer.url, target: "_blank", rel: "noopener" }, "Open it in its own tab"),
        ".",
      ),
    );
    replayBtn.disabled = !(traces && (traces.nominal || traces.best));
  }

  async function replay() {
    if (jobId === null) return;
    replayBtn.disabled = true;
    try {
      const r = await api.post("/viewer/replay", { job_id: jobId });
      say(
        viewerMsg,
        `Loaded ${r.loaded.join(" and ")} of job #${r.job_id} into the 3D view: pick one and press Play in its panel.`,
        "ok",
      );
    } catch (err) {
      say(viewerMsg, `The 3D view could not load job #${jobId}: ${err.message}`, "error");
    } finally {
      replayBtn.disabled = false;
    }
  }

  (async () => {
    try {
      robot = (await api.get("/robots"))[0] || null;
    } catch {
      robot = null; // limits are a nicety: plot without them
    }
    await setupViewer();
    await loadJobs();
  })();

  return {
    update(r) {
      if (r.id !== null && r.id !== jobId) show(r.id);
      return true;
    },
    cleanup() {
      stopped = true;
      for (const c of charts) c.destroy();
    },
  };
}
