// Overview: the cell (robot, payload, thermal model in use), the tasks, and every job with its gain
// and temperature margin.

import { api } from "../api.js";
import {
  celsius,
  h,
  num,
  payloadText,
  percent,
  say,
  seconds,
  statusBadge,
  statusKey,
  TERMINAL,
  when,
} from "../format.js";
import { jobSummary } from "../summaries.js";

const POLL_MS = 2500;

export function mount(root) {
  const msg = h("div.msgs", { role: "status", "aria-live": "polite" });
  const cell = h("div.cards");
  const tasksBody = h("tbody");
  const jobsBody = h("tbody");
  const jobsCount = h("span.muted");
  root.append(
    h("div.view-head", {}, h("h1", {}, "Overview"), msg),
    h("section", { "aria-labelledby": "ov-cell" }, h("h2#ov-cell", {}, "Cell"), cell),
    h(
      "div",
      {},
      h(
        "section.panel",
        { "aria-labelledby": "ov-jobs" },
        h("h2#ov-jobs", {}, "Jobs ", jobsCount),
        h(
          "div.table-wrap.tall",
          {},
          h(
            "table.data#jobs-table",
            {},
            h(
              "thead",
              {},
              h(
                "tr",
                {},
                h("th", { scope: "col" }, "#"),
                h("th", { scope: "col" }, "Job"),
                h("th", { scope: "col" }, "Status"),
                h("th.num", { scope: "col" }, "Cycles"),
                h("th.num", { scope: "col" }, "Nominal"),
                h("th.num", { scope: "col" }, "Best"),
                h("th.num", { scope: "col", title: "1 − t_opt / t_nominal" }, "Gain"),
                h("th.num", { scope: "col", title: "T_max − predicted temperature of the best cycle" }, "Margin"),
                h("th", { scope: "col" }, "Open"),
              ),
            ),
            jobsBody,
          ),
        ),
      ),
      h(
        "section.panel",
        { "aria-labelledby": "ov-tasks" },
        h("h2#ov-tasks", {}, "Tasks"),
        h(
          "div.table-wrap",
          {},
          h(
            "table.data.compact#tasks-table",
            {},
            h(
              "thead",
              {},
              h(
                "tr",
                {},
                h("th", { scope: "col" }, "Task"),
                h("th", { scope: "col" }, "Description"),
                h("th.num", { scope: "col" }, "Motions"),
                h("th", { scope: "col" }, "Payload"),
                h("th", { scope: "col" }, h("span.visually-hidden", {}, "Actions")),
              ),
            ),
            tasksBody,
          ),
        ),
      ),
    ),
  );

  const state = { tasks: new Map(), models: [], robot: null, health: null, jobs: [], rows: new Map() };
  let timer = null;
  let stopped = false;

  async function loadStatic() {
    try {
      const [robots, models, tasks, health] = await Promise.all([
        api.get("/robots"),
        api.get("/thermal-models"),
        api.get("/tasks"),
        api.get("/health"),
      ]);
      state.robot = robots[0] || null;
      state.models = models;
      state.health = health;
      const newest = models[models.length - 1];
      state.modelDetail = newest ? await api.get(`/thermal-models/${newest.id}`) : null;
      for (const t of tasks) state.tasks.set(t.id, t);
      renderTasks(tasks);
      renderCell();
    } catch (err) {
      say(msg, `Could not load the cell: ${err.message}`, "error");
    }
  }

  function renderTasks(tasks) {
    tasksBody.replaceChildren(
      ...tasks.map((t) =>
        h(
          "tr",
          {},
          h("th.nowrap", { scope: "row" }, h("span.strong", {}, t.name)),
          h("td.muted.small", {}, t.definition.description || ""),
          h("td.num", {}, String(t.motions)),
          h("td.nowrap", {}, payloadText(t.definition)),
          h("td", {}, h("a.button.small", { href: `#/jobs?task=${t.id}` }, "Optimise…")),
        ),
      ),
    );
  }

  function renderCell() {
    const r = state.robot;
    const model = state.models[state.models.length - 1];
    const running = state.jobs.filter((j) => j.status === "running");
    const runningOpt = running.find((j) => j.kind === "optimisation");
    const task = runningOpt ? state.tasks.get(runningOpt.spec.task_id) : null;
    const tMax = model?.model?.t_max?.value;
    const tMaxText = Array.isArray(tMax)
      ? new Set(tMax).size === 1
        ? celsius(tMax[0])
        : tMax.map((v) => num(v, 0)).join(" / ") + " °C"
      : "—";
    const report = state.modelDetail?.id === model?.id ? state.modelDetail?.report : null;
    const r2 = report?.r2 ?? model?.provenance?.identification?.r2;
    cell.replaceChildren(
      card(
        "Robot",
        r
          ? [
              h("p.big", {}, r.name),
              h("p.muted.small", {}, r.description),
              h("dl.kv", {}, kv("id", r.id), kv("joints", String(r.parameters?.joints?.length ?? "—"))),
            ]
          : [h("p.muted", {}, "no robot stored")],
      ),
      card(
        "Thermal model in use",
        model
          ? [
              h("p.big", {}, h("a", { href: `#/models/${model.id}` }, `${model.name} v${model.version}`), ` (#${model.id})`),
              h(
                "dl.kv",
                {},
                kv("points", String(model.model.point_names.length)),
                kv("T_max", tMaxText),
                kv("runs", String(report?.runs ?? model.provenance?.runs ?? "—")),
                kv("R² (min)", Array.isArray(r2) ? num(Math.min(...r2), 3) : "—"),
                kv("source", model.source_job_id ? `job #${model.source_job_id}` : "shipped with thermopt"),
              ),
              h("p.muted.small", {}, "New jobs use the newest model unless they name one."),
            ]
          : [h("p.muted", {}, "no thermal model: identify one first")],
      ),
      card("Now running", [
        runningOpt
          ? h("p.big", {}, h("a", { href: `#/jobs/${runningOpt.id}` }, `#${runningOpt.id} ${runningOpt.label}`))
          : h("p.big", {}, running.length ? `${running.length} identification job(s)` : "idle"),
        h(
          "dl.kv",
          {},
          kv("payload", task ? payloadText(task.definition) : "—"),
          kv(
            "progress",
            runningOpt ? `${percent(runningOpt.progress, 0)} · ${runningOpt.cycles} cycles` : "—",
          ),
          kv(
            "jobs",
            `${running.length} running, ${state.jobs.filter((j) => j.status === "queued").length} queued` +
              (state.health ? ` (${state.health.max_workers} at once)` : ""),
          ),
          kv("3D viewer", state.health ? (state.health.viewer ? "running" : "off") : "—"),
          kv("service", state.health ? `thermopt ${state.health.version}` : "—"),
        ),
      ]),
    );
  }

  function rowFor(job) {
    let row = state.rows.get(job.id);
    if (row) return row;
    const cells = {
      status: h("td"),
      cycles: h("td.num", {}, "—"),
      nominal: h("td.num", {}, "—"),
      best: h("td.num", {}, "—"),
      gain: h("td.num", {}, "—"),
      margin: h("td.num", {}, "—"),
    };
    const links = h("td.links", {}, h("a", { href: `#/jobs/${job.id}` }, "live"));
    if (job.kind === "optimisation") links.append(" · ", h("a", { href: `#/trajectory/${job.id}` }, "trajectory"));
    const tr = h(
      "tr",
      { dataset: { jobId: job.id } },
      h("td.num", {}, String(job.id)),
      h("td", {}, h("span", {}, job.label), h("span.muted.small", {}, ` — ${job.kind}, ${when(job.created_at)}`)),
      cells.status,
      cells.cycles,
      cells.nominal,
      cells.best,
      cells.gain,
      cells.margin,
      links,
    );
    row = { tr, cells, status: null, summary: null };
    state.rows.set(job.id, row);
    return row;
  }

  function setText(el, text) {
    if (el.textContent !== text) el.textContent = text;
  }

  function renderJobs() {
    jobsCount.textContent = `(${state.jobs.length}${state.total > state.jobs.length ? ` of ${state.total}` : ""})`;
    if (!state.jobs.length) {
      jobsBody.replaceChildren(h("tr", {}, h("td.muted", { colspan: 9 }, "No job yet: start one under Jobs.")));
      state.rows.clear();
      return;
    }
    const wanted = state.jobs.map((j) => rowFor(j).tr);
    if (wanted.length !== jobsBody.children.length || wanted.some((tr, i) => jobsBody.children[i] !== tr)) {
      jobsBody.replaceChildren(...wanted);
    }
    for (const job of state.jobs) {
      const row = rowFor(job);
      if (row.status !== statusKey(job)) {
        row.status = statusKey(job);
        row.cells.status.replaceChildren(statusBadge(job.status, job.outcome));
      }
      setText(row.cells.cycles, job.kind === "optimisation" ? String(job.cycles) : "—");
      if (!TERMINAL.has(job.status)) {
        setText(row.cells.gain, job.status === "running" ? percent(job.progress, 0) + " done" : "—");
        continue;
      }
      if (row.summary === null && job.kind === "optimisation") {
        row.summary = "loading";
        jobSummary(job)
          .then((s) => {
            row.summary = s;
            if (!s) return;
            setText(row.cells.nominal, seconds(s.nominal));
            setText(row.cells.best, seconds(s.best));
            setText(row.cells.gain, percent(s.gain));
            setText(row.cells.margin, celsius(s.margin));
            row.cells.margin.classList.toggle("bad", s.margin !== null && s.margin < 0);
            row.cells.margin.title =
              s.trueMargin === null ? "" : `simulated truth: ${celsius(s.trueMargin)} below T_max`;
          })
          .catch((err) => {
            row.summary = null;
            setText(row.cells.gain, "?");
            row.cells.gain.title = err.message;
          });
      } else if (job.kind !== "optimisation") {
        setText(row.cells.gain, "—");
      }
    }
  }

  async function poll() {
    try {
      const [page, health] = await Promise.all([api.get("/jobs?limit=50"), api.get("/health")]);
      state.jobs = page.items;
      state.total = page.total;
      state.health = health;
      renderJobs();
      renderCell();
      if (msg.querySelector(".msg-error")) say(msg, "");
    } catch (err) {
      say(msg, `Could not reach the server: ${err.message}`, "error");
    }
    if (!stopped) timer = setTimeout(poll, POLL_MS);
  }

  loadStatic().then(poll);
  return {
    cleanup() {
      stopped = true;
      clearTimeout(timer);
    },
  };
}

function card(title, body) {
  return h("article.card", {}, h("h3", {}, title), ...body);
}

function kv(k, v) {
  return [h("dt", {}, k), h("dd", {}, v)];
}
