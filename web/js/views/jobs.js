// Jobs: the form that starts an optimisation (server-side validation shown next to each field),
// the list of jobs, and the live view of the selected one (#/jobs/ID).

import { api } from "../api.js";
import { h, percent, say, statusBadge } from "../format.js";
import { LiveJob } from "../live.js";

const POLL_MS = 2000;
// The method / penalty / solver names are the server's (its OpenAPI schema, from the core's
// one list); only a friendlier label for a name lives here.
const LABELS = { uniform: "uniform (one factor, the baseline)" };
const CHOICES = ["method", "penalty", "solver"];

/** Fill the method, penalty and solver selects from the OpenAPI schema of OptimisationCreate. */
async function loadApiNames(c) {
  const res = await fetch("/openapi.json", { headers: { Accept: "application/json" } });
  if (!res.ok) throw new Error(`the API schema answered HTTP ${res.status}`);
  const props = (await res.json())?.components?.schemas?.OptimisationCreate?.properties;
  for (const name of CHOICES) {
    const values = props?.[name]?.enum;
    if (!Array.isArray(values) || !values.length) throw new Error(`the API schema has no ${name} names`);
    const keep = values.includes(c[name].value) ? c[name].value : props[name].default ?? values[0];
    c[name].replaceChildren(...options(values.map((v) => [v, LABELS[v] || v]), keep));
    c[name].disabled = false;
  }
}

function field(name, label, control, hint) {
  const id = `f-${name}`;
  control.id = id;
  control.name = name;
  const err = h("p.field-error", { id: `err-${name}`, "aria-live": "polite" });
  const describedBy = [hint ? `hint-${name}` : null, `err-${name}`].filter(Boolean).join(" ");
  control.setAttribute("aria-describedby", describedBy);
  return h(
    "div.field",
    { dataset: { field: name } },
    h("label", { for: id }, label),
    control,
    hint ? h("p.hint", { id: `hint-${name}` }, hint) : null,
    err,
  );
}

const options = (items, selected) =>
  items.map(([v, t]) => h("option", { value: v, selected: String(v) === String(selected) }, t));

/** The confidence of the thermal limit and the uniform baseline (issue 14). */
function confidenceFields(c) {
  c.baseline.id = "f-baseline";
  c.baseline.name = "baseline";
  return [
    field("confidence", "Confidence", c.confidence, "0–<1: T_max holds for the model's upper bound; 0: point estimate"),
    h(
      "div.field.check",
      { dataset: { field: "baseline" } },
      c.baseline,
      h("label", { for: "f-baseline" }, "Run the uniform derating first (bzb, two-level)"),
      h("p.field-error", { id: "err-baseline" }),
    ),
  ];
}

function confidenceBody(c, numberOrNull) {
  const out = {};
  const conf = numberOrNull(c.confidence);
  if (conf !== null) out.confidence = conf;
  if (c.method.value !== "uniform") out.baseline = c.baseline.checked;
  return out;
}

export function mount(root, routeInfo) {
  const msg = h("div.msgs", { role: "status", "aria-live": "polite" });
  const formMsg = h("div#form-errors.msgs", { role: "alert" });
  const c = {
    task_id: h("select", { required: true }),
    method: h("select", { disabled: true }),
    penalty: h("select", { disabled: true }),
    solver: h("select", { disabled: true }),
    thermal_model_id: h("select", {}, h("option", { value: "" }, "newest")),
    t_max_c: h("input", { type: "number", step: "0.5", inputmode: "decimal", placeholder: "model's T_max" }),
    max_cycles: h("input", { type: "number", step: "1", value: "60", inputmode: "numeric" }),
    pace_s: h("input", { type: "number", step: "0.05", value: "0.2", inputmode: "decimal" }),
    seed: h("input", { type: "number", step: "1", value: "0", inputmode: "numeric" }),
    safety_screen: h("input", { type: "checkbox", checked: true }),
    confidence: h("input", { type: "number", step: "0.01", min: "0", max: "0.99", value: "0.95", inputmode: "decimal" }),
    baseline: h("input", { type: "checkbox", checked: true }),
    label: h("input", { type: "text", maxlength: "200", placeholder: "default: task · method · penalty" }),
  };
  const submit = h("button#start-job", { type: "submit" }, "Start optimisation");
  const form = h(
    "form#job-form.panel.form",
    { novalidate: true, "aria-labelledby": "job-form-title" },
    h("h2#job-form-title", {}, "Start an optimisation"),
    field("task_id", "Task", c.task_id),
    h(
      "div.field-row",
      {},
      field("method", "Method", c.method, "bzb: accel/vel/decel %; two-level: thermal budgets; uniform: one factor"),
      field("solver", "Solver", c.solver),
    ),
    field("penalty", "Penalty", c.penalty),
    h(
      "div.field-row",
      {},
      field("max_cycles", "Cycle budget (cycles)", c.max_cycles),
      field("pace_s", "Pace (s per cycle)", c.pace_s, "least wall time per cycle, for demos"),
    ),
    h(
      "div.field-row",
      {},
      field("t_max_c", "T_max (°C)", c.t_max_c, "blank: the model's limit"),
      field("seed", "Cell seed", c.seed),
    ),
    field("thermal_model_id", "Thermal model", c.thermal_model_id),
    confidenceFields(c),
    h(
      "div.field.check",
      { dataset: { field: "safety_screen" } },
      c.safety_screen,
      h("label", { for: "f-safety_screen" }, "Screen candidates with the model before running them"),
      h("p.field-error", { id: "err-safety_screen" }),
    ),
    field("label", "Label (optional)", c.label),
    formMsg,
    h("div.row", {}, submit),
  );
  c.safety_screen.id = "f-safety_screen";
  c.safety_screen.name = "safety_screen";

  const list = h("ul#job-list.job-list");
  const liveBox = h("section#live.panel.live", { "aria-labelledby": "live-title" });
  root.append(
    h("div.view-head", {}, h("h1", {}, "Jobs"), msg),
    h(
      "div.jobs-layout",
      {},
      h(
        "div.jobs-side",
        {},
        form,
        h(
          "section.panel",
          { "aria-labelledby": "job-list-title" },
          h("h2#job-list-title", {}, "Jobs"),
          h("div.list-wrap", {}, list),
        ),
      ),
      liveBox,
    ),
  );

  let live = null;
  let selected = routeInfo.id;
  let timer = null;
  let stopped = false;
  let jobs = [];

  function clearErrors() {
    formMsg.replaceChildren();
    for (const el of form.querySelectorAll(".field-error")) el.textContent = "";
    for (const el of form.querySelectorAll("[aria-invalid]")) el.removeAttribute("aria-invalid");
  }

  function showErrors(err) {
    const general = [];
    for (const e of err.errors) {
      const m = /^body\.([a-z_]+)/.exec(e.field || "");
      const name = m?.[1];
      const slot = name && form.querySelector(`#err-${name}`);
      if (slot) {
        slot.textContent = slot.textContent ? `${slot.textContent}; ${e.message}` : e.message;
        form.querySelector(`#f-${name}`)?.setAttribute("aria-invalid", "true");
      } else {
        general.push(`${e.field}: ${e.message}`);
      }
    }
    const first = form.querySelector("[aria-invalid=true]");
    formMsg.replaceChildren(
      h("p.msg.msg-error", {}, err.status === 422 ? "Check the fields marked below." : err.message),
      ...general.map((g) => h("p.msg.msg-error", {}, g)),
    );
    if (first) first.focus();
  }

  const numberOrNull = (input) => {
    const v = input.value.trim();
    if (v === "") return null;
    const n = Number(v);
    return Number.isFinite(n) ? n : v; // the server names the field if it is not a number
  };

  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    clearErrors();
    // a number input holding text reads as "": say so rather than send a default
    const bad = Object.entries(c).filter(([, el]) => el.type === "number" && el.validity?.badInput);
    if (bad.length) {
      showErrors({
        status: 422,
        message: "",
        errors: bad.map(([name]) => ({ field: `body.${name}`, message: "enter a number" })),
      });
      return;
    }
    const body = {
      kind: "optimisation",
      task_id: numberOrNull(c.task_id),
      method: c.method.value,
      penalty: c.penalty.value,
      solver: c.solver.value,
      max_cycles: numberOrNull(c.max_cycles),
      pace_s: numberOrNull(c.pace_s) ?? 0,
      seed: numberOrNull(c.seed) ?? 0,
      safety_screen: c.safety_screen.checked,
    };
    Object.assign(body, confidenceBody(c, numberOrNull));
    const tmax = numberOrNull(c.t_max_c);
    if (tmax !== null) body.t_max_c = tmax;
    const model = numberOrNull(c.thermal_model_id);
    if (model !== null) body.thermal_model_id = model;
    if (c.label.value.trim()) body.label = c.label.value.trim();
    submit.disabled = true;
    try {
      const job = await api.post("/jobs", body);
      say(msg, `Job #${job.id} queued: ${job.label}`, "ok");
      await refresh();
      location.hash = `#/jobs/${job.id}`;
    } catch (err) {
      showErrors(err);
    } finally {
      submit.disabled = false;
    }
  });

  async function loadChoices() {
    try {
      const [tasks, models] = await Promise.all([api.get("/tasks"), api.get("/thermal-models")]);
      const want = routeInfo.params?.task;
      c.task_id.replaceChildren(
        ...tasks.map((t) =>
          h(
            "option",
            { value: t.id, selected: want ? String(t.id) === String(want) : t.name === "simple" },
            `${t.name} (${t.motions} motions)`,
          ),
        ),
      );
      const newest = models[models.length - 1];
      c.thermal_model_id.replaceChildren(
        h("option", { value: "" }, newest ? `newest (#${newest.id} ${newest.name} v${newest.version})` : "newest"),
        ...models
          .slice()
          .reverse()
          .map((m) => h("option", { value: m.id }, `#${m.id} ${m.name} v${m.version}`)),
      );
      const tm = newest?.model?.t_max?.value;
      if (Array.isArray(tm)) c.t_max_c.placeholder = `model's: ${Math.min(...tm)} °C`;
    } catch (err) {
      say(msg, `Could not load tasks and models: ${err.message}`, "error");
    }
    try {
      await loadApiNames(c);
    } catch (err) {
      say(msg, `Could not read the method, penalty and solver names: ${err.message}`, "error");
    }
  }

  function renderList() {
    if (!jobs.length) {
      list.replaceChildren(h("li.muted", {}, "No job yet."));
      return;
    }
    const items = jobs.map((j) => {
      const a = h(
        "a.job-item",
        { href: `#/jobs/${j.id}`, "aria-current": j.id === selected ? "true" : null, dataset: { jobId: j.id } },
        h("span.job-id", {}, `#${j.id}`),
        h("span.job-label", {}, j.label),
        statusBadge(j.status, j.outcome),
        h("span.job-progress.small.muted", {}, j.kind === "optimisation" ? `${j.cycles} cyc · ${percent(j.progress, 0)}` : j.kind),
      );
      return h("li", {}, a);
    });
    // keep the focused link focused across refreshes
    const focused = document.activeElement?.closest?.(".job-item")?.dataset.jobId;
    list.replaceChildren(...items);
    if (focused) list.querySelector(`[data-job-id="${focused}"]`)?.focus();
  }

  async function refresh() {
    try {
      const page = await api.get("/jobs?limit=50");
      jobs = page.items;
      renderList();
      if (selected === null && jobs.length && !live) select(jobs[0].id, false);
    } catch (err) {
      say(msg, `Could not list the jobs: ${err.message}`, "error");
    }
  }

  async function poll() {
    await refresh();
    if (!stopped) timer = setTimeout(poll, POLL_MS);
  }

  function select(id, fromRoute = true) {
    if (live && live.jobId === id) return;
    live?.stop();
    live = null;
    selected = id;
    if (id === null) {
      liveBox.replaceChildren(
        h("h2#live-title", {}, "Live view"),
        h("p.muted", {}, "Start an optimisation or choose a job in the list."),
      );
      return;
    }
    live = new LiveJob(liveBox, id);
    live.start();
    renderList();
    if (!fromRoute) history.replaceState(null, "", `#/jobs/${id}`);
  }

  loadChoices();
  select(selected);
  poll();

  return {
    update(r) {
      if (r.id !== null) select(r.id);
      return true;
    },
    cleanup() {
      stopped = true;
      clearTimeout(timer);
      live?.stop();
    },
  };
}
