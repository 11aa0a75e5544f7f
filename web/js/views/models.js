// Thermal models: the identification report (parameters with 95 % intervals, predicted against
// measured, the prediction error against mean squared torque and velocity — the report's Figure 1),
// and the import of a measured dataset followed by its identification.

import { api } from "../api.js";
import { axis, Chart, dashed, LIMIT_COLOUR, PALETTE, scatter, scatterData, valueFmt } from "../charts.js";
import { h, num, percent, say, sci, statusBadge, TERMINAL, when } from "../format.js";

const NAME_RE = /^[A-Za-z0-9_.\- ]+$/;

/** Tick label of a log axis: the powers of ten only. */
function decade(x) {
  if (x === null || x === undefined || x <= 0) return "";
  const e = Math.log10(x);
  return Math.abs(e - Math.round(e)) < 1e-9 ? sci(x, 1) : "";
}

export function mount(root, routeInfo) {
  const msg = h("div.msgs", { role: "status", "aria-live": "polite" });
  const picker = h("select#model-select");
  const summary = h("div#model-summary");
  const showFixed = h("input#show-fixed", { type: "checkbox" });
  const paramBody = h("tbody");
  const chartBoxes = {
    fit: h("div#chart-fit"),
    errI: h("div#chart-error-i"),
    errV: h("div#chart-error-v"),
  };
  const noReport = h("p#no-report.msg.msg-info", { hidden: true });
  const reportBlock = h("div#report");

  root.append(
    h(
      "div.view-head",
      {},
      h("h1", {}, "Thermal models"),
      h("div.row", {}, h("label", { for: "model-select" }, "Model"), picker),
      msg,
    ),
    summary,
    noReport,
    reportBlock,
  );
  reportBlock.append(
    h(
      "div.grid-params",
      {},
      h(
        "section.panel",
        { "aria-labelledby": "params-title" },
        h(
          "div.panel-head",
          {},
          h("h2#params-title", {}, "Parameters with 95 % intervals"),
          h("div.check", {}, showFixed, h("label", { for: "show-fixed" }, "show parameters fixed at 0")),
        ),
        h(
          "div.table-wrap.params",
          {},
          h(
            "table.data.compact#params-table",
            {},
            h(
              "thead",
              {},
              h(
                "tr",
                {},
                h("th", { scope: "col" }, "Parameter"),
                h("th", { scope: "col" }, "Point"),
                h("th", { scope: "col" }, "Joint"),
                h("th.num", { scope: "col" }, "Value"),
                h("th.num", { scope: "col" }, "Std. error"),
                h("th.num", { scope: "col" }, "95 % interval"),
                h("th", { scope: "col" }, "Unit"),
                h("th", { scope: "col" }, "Status"),
              ),
            ),
            paramBody,
          ),
        ),
      ),
      h(
        "section.panel",
        { "aria-labelledby": "fit-title" },
        h("h2#fit-title", {}, "Predicted against measured rise"),
        chartBoxes.fit,
        h("p.hint", {}, "Temperature rise T − T_amb per run and point; on the dashed line the model is exact."),
      ),
    ),
    h(
      "section.panel",
      { "aria-labelledby": "fig1-title" },
      h("h2#fig1-title", {}, "Held-out prediction error against mean squared torque and velocity (Figure 1)"),
      h("div.chart-pair", {}, chartBoxes.errI, chartBoxes.errV),
      h("p.hint#fig1-hint", {}, "Each run predicted by a fit without it (cross-validation), point i against joint i."),
    ),
  );

  // ----- import --------------------------------------------------------------------------------------
  const imp = {
    name: h("input", { type: "text", maxlength: "80", required: true }),
    format: h("select", {}, h("option", { value: "csv" }, "CSV"), h("option", { value: "json" }, "JSON")),
    file: h("input", { type: "file", accept: ".csv,.json,text/csv,application/json" }),
    content: h("textarea", { rows: "6", spellcheck: "false" }),
  };
  const impMsg = h("div#import-errors.msgs", { role: "alert" });
  const impSubmit = h("button#import-dataset", { type: "submit" }, "Import dataset");
  const ifield = (name, label, control, hint) => {
    control.id = `imp-${name}`;
    control.name = name;
    control.setAttribute("aria-describedby", `imp-err-${name}`);
    return h(
      "div.field",
      {},
      h("label", { for: control.id }, label),
      control,
      hint ? h("p.hint", {}, hint) : null,
      h("p.field-error", { id: `imp-err-${name}` }),
    );
  };
  const importForm = h(
    "form#import-form.form",
    { novalidate: true },
    h(
      "div.field-row",
      {},
      ifield("name", "Dataset name", imp.name),
      ifield("format", "Format", imp.format),
      ifield("file", "File (optional)", imp.file),
    ),
    ifield("content", "Content", imp.content, "CSV or JSON dataset format of docs/thermal.md (I_j, V_j, T_i per run)"),
    impMsg,
    h("div.row", {}, impSubmit),
  );
  const datasetsBody = h("tbody");
  const identifyBox = h("div#identify-box");
  root.append(
    h(
      "section.panel",
      { "aria-labelledby": "import-title" },
      h("h2#import-title", {}, "Import a measured dataset and identify it"),
      h(
        "div.grid-1-1",
        {},
        importForm,
        h(
          "div",
          {},
          h(
            "div.table-wrap",
            {},
            h(
              "table.data.compact#datasets-table",
              {},
              h("caption", {}, "Stored datasets"),
              h(
                "thead",
                {},
                h(
                  "tr",
                  {},
                  h("th.num", { scope: "col" }, "#"),
                  h("th", { scope: "col" }, "Name"),
                  h("th.num", { scope: "col" }, "Runs"),
                  h("th.num", { scope: "col" }, "Points"),
                  h("th", { scope: "col" }, "Imported"),
                  h("th", { scope: "col" }, h("span.visually-hidden", {}, "Actions")),
                ),
              ),
              datasetsBody,
            ),
          ),
          identifyBox,
        ),
      ),
    ),
  );

  let models = [];
  let charts = [];
  let current = null;
  let stopped = false;
  let pollTimer = null;

  imp.file.addEventListener("change", async () => {
    const f = imp.file.files?.[0];
    if (!f) return;
    imp.content.value = await f.text();
    if (/\.json$/i.test(f.name)) imp.format.value = "json";
    else if (/\.csv$/i.test(f.name)) imp.format.value = "csv";
    if (!imp.name.value) imp.name.value = f.name.replace(/\.(csv|json)$/i, "");
  });

  importForm.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    impMsg.replaceChildren();
    for (const el of importForm.querySelectorAll(".field-error")) el.textContent = "";
    for (const el of importForm.querySelectorAll("[aria-invalid]")) el.removeAttribute("aria-invalid");
    impSubmit.disabled = true;
    try {
      const ds = await api.post("/datasets", {
        name: imp.name.value.trim(),
        format: imp.format.value,
        content: imp.content.value,
      });
      impMsg.replaceChildren(
        h("p.msg.msg-ok", {}, `Dataset #${ds.id} “${ds.name}” stored: ${ds.runs} runs, ${ds.points} points.`),
      );
      await loadDatasets();
      showIdentify(ds);
    } catch (err) {
      const general = [];
      for (const e of err.errors) {
        const name = /^body\.([a-z_]+)/.exec(e.field || "")?.[1];
        const slot = name && importForm.querySelector(`#imp-err-${name}`);
        if (slot) {
          slot.textContent = e.message;
          importForm.querySelector(`#imp-${name}`)?.setAttribute("aria-invalid", "true");
        } else general.push(`${e.field}: ${e.message}`);
      }
      impMsg.replaceChildren(
        h("p.msg.msg-error", {}, err.message),
        ...general.map((g) => h("p.msg.msg-error", {}, g)),
      );
    } finally {
      impSubmit.disabled = false;
    }
  });

  async function loadDatasets() {
    try {
      const list = await api.get("/datasets");
      datasetsBody.replaceChildren(
        ...(list.length
          ? list
              .slice()
              .reverse()
              .map((d) =>
                h(
                  "tr",
                  {},
                  h("td.num", {}, String(d.id)),
                  h("td", {}, d.name),
                  h("td.num", {}, String(d.runs)),
                  h("td.num", {}, String(d.points)),
                  h("td", {}, when(d.created_at)),
                  h(
                    "td",
                    {},
                    h(
                      "button.small.secondary",
                      { type: "button", onclick: () => showIdentify(d), "aria-label": `Identify dataset ${d.name}` },
                      "Identify…",
                    ),
                  ),
                ),
              )
          : [h("tr", {}, h("td.muted", { colspan: 6 }, "No dataset imported yet."))]),
      );
    } catch (err) {
      say(msg, `Could not list the datasets: ${err.message}`, "error");
    }
  }

  function showIdentify(ds) {
    const defaultName = (ds.name.replace(/[^A-Za-z0-9_.\- ]+/g, "_") || "rx90").slice(0, 80);
    const nameIn = h("input#idf-name", { type: "text", value: defaultName, "aria-describedby": "idf-err-name" });
    const tmaxIn = h("input#idf-t_max_c", {
      type: "number",
      step: "0.5",
      value: "80",
      "aria-describedby": "idf-err-t_max_c",
    });
    const out = h("div#identify-status.msgs", { role: "status", "aria-live": "polite" });
    const go = h("button#start-identification", { type: "submit" }, "Start identification");
    const f = h(
      "form.form.identify",
      { novalidate: true },
      h("h3", {}, `Identify dataset #${ds.id} “${ds.name}” (${ds.runs} runs)`),
      h(
        "div.field-row",
        {},
        h(
          "div.field",
          {},
          h("label", { for: "idf-name" }, "Model name"),
          nameIn,
          h("p.field-error", { id: "idf-err-name" }),
        ),
        h(
          "div.field",
          {},
          h("label", { for: "idf-t_max_c" }, "T_max (°C)"),
          tmaxIn,
          h("p.field-error", { id: "idf-err-t_max_c" }),
        ),
      ),
      h("div.row", {}, go),
      out,
    );
    f.addEventListener("submit", async (e) => {
      e.preventDefault();
      for (const el of f.querySelectorAll(".field-error")) el.textContent = "";
      if (!NAME_RE.test(nameIn.value)) {
        f.querySelector("#idf-err-name").textContent = "letters, digits, space, _ . - only";
        nameIn.focus();
        return;
      }
      go.disabled = true;
      try {
        const job = await api.post("/jobs", {
          kind: "identification",
          source: "dataset",
          dataset_id: ds.id,
          name: nameIn.value.trim(),
          t_max_c: Number(tmaxIn.value),
        });
        follow(job, out);
      } catch (err) {
        go.disabled = false;
        const general = [];
        for (const x of err.errors) {
          const n = /^body\.([a-z_]+)/.exec(x.field || "")?.[1];
          const slot = n && f.querySelector(`#idf-err-${n}`);
          if (slot) slot.textContent = x.message;
          else general.push(`${x.field}: ${x.message}`);
        }
        out.replaceChildren(h("p.msg.msg-error", {}, err.message), ...general.map((g) => h("p.msg.msg-error", {}, g)));
      }
    });
    identifyBox.replaceChildren(f);
    nameIn.focus();
  }

  function follow(job, out) {
    const render = (j) =>
      out.replaceChildren(
        h(
          "p.msg.msg-info",
          {},
          h("a", { href: `#/jobs/${j.id}` }, `Job #${j.id}`),
          " ",
          statusBadge(j.status, j.outcome),
          ` ${percent(j.progress, 0)}`,
          j.error ? ` — ${j.error}` : "",
        ),
      );
    render(job);
    const tick = async () => {
      if (stopped) return;
      try {
        const j = await api.get(`/jobs/${job.id}`);
        render(j);
        if (TERMINAL.has(j.status)) {
          if (j.result?.thermal_model_id) {
            out.append(
              h(
                "p.msg.msg-ok",
                {},
                `Identified ${j.result.name} v${j.result.version} (#${j.result.thermal_model_id}); `,
                "it is now the newest model, used by new jobs.",
              ),
            );
            await loadModels(j.result.thermal_model_id);
          }
          return;
        }
      } catch (err) {
        out.append(h("p.msg.msg-error", {}, err.message));
      }
      pollTimer = setTimeout(tick, 1000);
    };
    pollTimer = setTimeout(tick, 500);
  }

  // ----- report --------------------------------------------------------------------------------------
  picker.addEventListener("change", () => {
    location.hash = `#/models/${picker.value}`;
  });

  async function loadModels(selectId) {
    try {
      models = await api.get("/thermal-models");
    } catch (err) {
      say(msg, `Could not list the models: ${err.message}`, "error");
      return;
    }
    if (!models.length) {
      say(msg, "No thermal model stored: import a dataset and identify it below.", "info");
      return;
    }
    const id = selectId ?? models[models.length - 1].id;
    picker.replaceChildren(
      ...models
        .slice()
        .reverse()
        .map((m) =>
          h(
            "option",
            { value: m.id, selected: m.id === id },
            `#${m.id} ${m.name} v${m.version}${m.has_report ? "" : " (no report)"}`,
          ),
        ),
    );
    if (String(picker.value) !== String(id)) picker.value = String(models[models.length - 1].id);
    await show(Number(picker.value));
    if (selectId !== undefined && location.hash !== `#/models/${picker.value}`) {
      history.replaceState(null, "", `#/models/${picker.value}`);
    }
  }

  async function show(id) {
    let detail;
    try {
      detail = await api.get(`/thermal-models/${id}`);
    } catch (err) {
      say(msg, `Could not load model #${id}: ${err.message}`, "error");
      return;
    }
    if (stopped) return;
    current = detail;
    picker.value = String(id);
    renderSummary(detail);
    renderTransient(id);
    for (const c of charts) c.destroy();
    charts = [];
    const rep = detail.report;
    noReport.hidden = Boolean(rep);
    reportBlock.hidden = !rep;
    if (!rep) {
      noReport.textContent =
        "This model has no identification report (it was imported ready-made): no intervals or residuals to show.";
      return;
    }
    renderParams(rep);
    renderCharts(rep);
  }

  async function renderTransient(id) {
    // The time constants of the warm-up (issue 17), below the summary.
    const box = h("div#transient.transient", {}, h("h3", {}, "Warm-up time constants"));
    summary.append(box);
    try {
      const t = await api.get(`/thermal-models/${id}/transient`);
      const rows = t.point_names.map((n, j) =>
        h(
          "tr",
          {},
          h("th", { scope: "row" }, n),
          h("td.tau", {}, t.time_constants_h[j].map((x) => x.toFixed(2)).join(" / ")),
          h("td", {}, t.time_constants_ci95_h[j].map((c) => `${c[0].toFixed(2)}–${c[1].toFixed(2)}`).join(" / ")),
          h("td", {}, t.weights[j].map((x) => x.toFixed(2)).join(" / ")),
        ),
      );
      box.append(
        h("p.small.muted", {}, `Source: ${t.source}.`),
        h(
          "table.table",
          {},
          h(
            "thead",
            {},
            h("tr", {}, h("th", {}, "point"), h("th", {}, "τ (h)"), h("th", {}, "95 % intervals (h)"), h("th", {}, "weights")),
          ),
          h("tbody", {}, ...rows),
        ),
      );
    } catch (err) {
      box.append(h("p.muted", {}, `No transient model: ${err.message}`));
    }
  }

  function renderSummary(d) {
    const rep = d.report;
    const pts = d.model.point_names;
    const r2 = rep?.r2 || d.provenance?.identification?.r2;
    const tmax = d.model.t_max?.value;
    summary.replaceChildren(
      h(
        "div.cards",
        {},
        h(
          "article.card",
          {},
          h("h3", {}, `${d.name} v${d.version}`),
          h(
            "dl.kv",
            {},
            h("dt", {}, "id"),
            h("dd", {}, `#${d.id}`),
            h("dt", {}, "identified"),
            h("dd", {}, d.source_job_id ? `by job #${d.source_job_id}` : "shipped"),
            h("dt", {}, "created"),
            h("dd", {}, when(d.created_at)),
            h("dt", {}, "dataset"),
            h("dd", {}, String(d.provenance?.dataset ?? "—")),
          ),
        ),
        h(
          "article.card",
          {},
          h("h3", {}, "Fit"),
          h(
            "dl.kv",
            {},
            h("dt", {}, "runs"),
            h("dd", {}, String(rep?.runs ?? d.provenance?.runs ?? "—")),
            h("dt", {}, "dof"),
            h("dd", {}, String(rep?.dof ?? "—")),
            h("dt", {}, "held-out error"),
            h(
              "dd",
              {},
              rep?.mean_rel_error !== null && rep?.mean_rel_error !== undefined
                ? `mean ${percent(rep.mean_rel_error)}, max ${percent(rep.max_rel_error)}`
                : "—",
            ),
            h("dt", {}, "validation"),
            h("dd.small", {}, rep?.heldout ?? "—"),
          ),
        ),
        h(
          "article.card.wide",
          {},
          h("h3", {}, "Per point"),
          h(
            "table.data.compact#point-table",
            {},
            h(
              "thead",
              {},
              h(
                "tr",
                {},
                h("th", { scope: "col" }, "Point"),
                h("th.num", { scope: "col" }, "R²"),
                h("th.num", { scope: "col" }, "σ"),
                h("th.num", { scope: "col" }, "Held-out"),
                h("th.num", { scope: "col" }, "T_max"),
              ),
            ),
            h(
              "tbody",
              {},
              pts.map((p, i) =>
                h(
                  "tr",
                  {},
                  h("th", { scope: "row" }, p),
                  h("td.num", {}, r2 ? num(r2[i], 3) : "—"),
                  h("td.num", {}, rep?.sigma_k ? `${num(rep.sigma_k[i], 2)} K` : "—"),
                  h("td.num", {}, rep?.mean_rel_error_per_point ? percent(rep.mean_rel_error_per_point[i]) : "—"),
                  h("td.num", {}, tmax ? `${num(tmax[i], 1)} °C` : "—"),
                ),
              ),
            ),
          ),
        ),
      ),
    );
  }

  function renderParams(rep) {
    const pts = rep.points;
    const rows = [];
    const add = (name, p, i, j) => {
      const get = (a) => (j === null ? a?.[i] : a?.[i]?.[j]);
      const est = get(p.estimated);
      const bound = get(p.at_bound);
      const lo = j === null ? p.ci95?.[0]?.[i] : p.ci95?.[0]?.[i]?.[j];
      const hi = j === null ? p.ci95?.[1]?.[i] : p.ci95?.[1]?.[i]?.[j];
      const status = !est ? "fixed at 0" : bound ? "at bound (0)" : "estimated";
      rows.push({
        fixed: !est,
        tr: h(
          `tr.${!est ? "fixed" : bound ? "at-bound" : "est"}`,
          {},
          h("th", { scope: "row" }, name),
          h("td.nowrap", {}, pts[i]),
          h("td", {}, j === null ? "—" : `J${j + 1}`),
          h("td.num", {}, sci(get(p.value))),
          h("td.num", {}, est ? sci(get(p.stderr)) : "—"),
          h("td.num", {}, est ? `[${sci(lo)}, ${sci(hi)}]` : "—"),
          h("td.small.nowrap", {}, p.unit),
          h("td.small.nowrap", {}, status),
        ),
      });
    };
    const P = rep.parameters;
    for (let i = 0; i < pts.length; i++) {
      for (const name of ["A", "B"]) {
        const p = P[name];
        for (let j = 0; j < (p.value[i] || []).length; j++) add(name, p, i, j);
      }
      add("γ", P.gamma, i, null);
    }
    const draw = () =>
      paramBody.replaceChildren(...rows.filter((r) => showFixed.checked || !r.fixed).map((r) => r.tr));
    showFixed.onchange = draw;
    draw();
  }

  function renderCharts(rep) {
    const R = rep.residuals;
    const pts = rep.points;
    const colours = pts.map((_, i) => PALETTE[i % PALETTE.length]);
    // residual = measured − predicted (least-squares residual y − Xθ), so predicted = measured − residual
    const measured = pts.map((_, i) => R.measured_rise_k.map((row) => row[i]));
    const predicted = pts.map((_, i) => R.measured_rise_k.map((row, r) => row[i] - R.fit_residual_k[r][i]));
    const fit = scatterData(pts.map((_, i) => ({ x: measured[i], y: predicted[i] })));
    const xs = fit.data[0];
    const diag = xs.length ? [xs.map((x) => x)] : [[]];
    const fitChart = new Chart(chartBoxes.fit, {
      title: "Predicted against measured rise (K)",
      height: 300,
      scales: { x: { time: false } },
      axes: [axis("measured rise (K)", { space: 50 }), axis("predicted rise (K)")],
      series: [
        { label: "measured", value: valueFmt(1, " K") },
        ...pts.map((p, i) => scatter(p, colours[i], { value: valueFmt(1, " K") })),
        dashed("predicted = measured", "#555", { value: valueFmt(1, " K") }),
      ],
    });
    fitChart.set([...fit.data, ...diag], fit.points);
    charts.push(fitChart);

    const err = R.heldout_error_k;
    const hint = root.querySelector("#fig1-hint");
    if (!err) {
      hint.textContent = "No held-out errors: too few runs for cross-validation; the in-sample residuals are shown.";
    }
    const errors = err || R.fit_residual_k.map((row) => row.map((v) => -v));
    const errLabel = err ? "held-out error (K)" : "fit error (K)";
    const make = (box, key, xLabel, title) => {
      const d = scatterData(
        pts.map((_, i) => ({ x: R[key].map((row) => row[i]), y: errors.map((row) => row[i]) })),
        { positiveX: true },
      );
      const chart = new Chart(box, {
        title,
        height: 260,
        scales: { x: { time: false, distr: 3 } },
        axes: [axis(xLabel, { space: 50, values: (u, v) => v.map(decade) }), axis(errLabel)],
        series: [
          { label: xLabel, value: (u, v) => (v === null ? "—" : sci(v, 3)) },
          ...pts.map((p, i) => scatter(p, colours[i], { value: valueFmt(2, " K") })),
          dashed("0", LIMIT_COLOUR, { value: valueFmt(0) }),
        ],
      });
      chart.set([...d.data, d.data[0].map(() => 0)], d.points);
      charts.push(chart);
    };
    make(chartBoxes.errI, "I", "mean squared torque ((N·m)²)", "Error against mean squared torque");
    make(chartBoxes.errV, "V", "mean squared velocity ((rad/s)²)", "Error against mean squared velocity");
  }

  loadModels(routeInfo.id ?? undefined);
  loadDatasets();

  return {
    update(r) {
      if (r.id !== null && r.id !== current?.id) show(r.id);
      return true;
    },
    cleanup() {
      stopped = true;
      clearTimeout(pollTimer);
      for (const c of charts) c.destroy();
    },
  };
}
