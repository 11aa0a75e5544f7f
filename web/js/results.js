// What issues 14 and 15 added to an optimisation, as the jobs and trajectory views show it: the
// result panel (expected cycle times with the measured spread, gain over the uniform derating,
// status and its message, the prediction band at the job's confidence, true margin, limit events),
// the stage/phase of a cycle, and each motion's profile status ("repaired ×1.023").

import { celsius, h, kelvin, num, percent, seconds } from "./format.js";

const NBSP = "\u202f";

/** "95 %" for a confidence of 0.95; "point estimate" for 0. */
export function confidenceText(c) {
  if (c === null || c === undefined || !Number.isFinite(c)) return "—";
  return c === 0 ? "point estimate (0)" : `${num(c * 100, c * 100 === Math.round(c * 100) ? 0 : 1)}${NBSP}%`;
}

/**
 * What the confidence costs against eq. 1's point estimate, from the corrected model searched at
 * each level from the answer: "+13.2 % of cycle time (band +1.6 %, eq. 1's bias +11.4 %; the point
 * estimate's settings expected 2.9 K over T_max)". A level the search found nothing inside every limit
 * at is "not stated"; the whole row "—" when the run states no cost (confidence 0, no band, no answer).
 */
export function confidenceCostText(cc) {
  if (!cc) return "— (not stated: point estimate, no band, or no answer)";
  const part = (v) => {
    if (!Number.isFinite(v)) return "not stated";
    const r = Math.round(v * 1000) / 10 || 0; // (a figure rounding to zero reads +0.0, never −0.0)
    return `${r >= 0 ? "+" : "\u2212"}${num(Math.abs(r), 1)}${NBSP}%`;
  };
  const total = Number.isFinite(cc.cost)
    ? `${part(cc.cost)} of cycle time`
    : "not stated (no point inside every limit at the point estimate)";
  const over = cc.point_estimate_over_k;
  const unsafe = Number.isFinite(over)
    ? `; the point estimate's settings expected ${num(Math.abs(over), 2)}${NBSP}K ${over > 0 ? "over" : "under"} T_max`
    : "";
  return h(
    "span",
    {
      title: `the corrected model's optima near the answer: ${seconds(cc.at_confidence_s)} at the confidence, ${seconds(cc.at_centre_s)} at the band's centre, ${seconds(cc.at_point_estimate_s)} at eq. 1's point estimate`,
    },
    `${total} (band ${part(cc.band_cost)}, eq. 1's bias ${part(cc.bias_cost)}${unsafe})`,
  );
}

/** The stage of a cycle: the uniform baseline of a bzb / two-level job, or the method itself. */
export function stageOf(cycle, method) {
  if (!cycle?.problem) return method ?? "—";
  return cycle.problem === "uniform" && method && method !== "uniform" ? "baseline (uniform)" : cycle.problem;
}

/** True when a cycle ran over a limit: a measured constraint > 0 or a controller limit event. */
export const overLimit = (c) => Boolean(c?.violation) || (c?.events?.length ?? 0) > 0;

/** The measured spread beside an expected figure: "measured 2.71–2.80 s (mean 2.75, n 4)". */
export function measuredText(m) {
  if (!m || !Number.isFinite(m.mean)) return "";
  const n = m.n ?? "?";
  if (m.min === m.max) return `measured ${seconds(m.mean)} (n ${n})`;
  return `measured ${num(m.min, 3)}–${seconds(m.max)} (mean ${num(m.mean, 3)}, n ${n})`;
}

/** A profile's status badge: "optimal", "repaired ×1.023" (stretched after the solver), or null. */
export function profileBadge(d) {
  if (!d?.status) return null;
  const stretched = Number.isFinite(d.stretch) && d.stretch !== 1;
  const text = d.status === "repaired" || stretched ? `${d.status} ×${num(d.stretch, 3)}` : d.status;
  const title =
    d.status === "repaired"
      ? "the solver's profile broke a limit in the dense check and was stretched in time by this factor"
      : "the solver's profile is feasible and stationary without repair";
  return h(`span.badge.profile-${d.status}`, { "data-profile-status": d.status, title }, text);
}

const row = (k, v, id) => [h("dt", {}, k), h("dd", id ? { id } : {}, v)];

function statusLine(r) {
  return h(
    "p#result-status.result-status",
    {},
    h(`span.badge.result-${r.status}`, { "data-status": r.status }, r.status ?? "—"),
    " ",
    h("span#result-status-message", {}, r.status_message ?? ""),
  );
}

function figures(r) {
  const uniformStands = r.answer_source === "uniform";
  const gu = r.gain_over_uniform;
  return h(
    "dl#result-figures.stats",
    {},
    ...row("nominal (expected)", h("span", {}, seconds(r.nominal_cycle_time_s), " ", h("span.muted.small", {}, measuredText(r.measured_at_nominal))), "result-nominal"),
    ...row(
      "optimised (expected)",
      h("span", {}, seconds(r.optimized_cycle_time_s), " ", h("span.muted.small#result-measured", {}, measuredText(r.measured_at_best))),
      "result-optimised",
    ),
    ...row("gain", percent(r.gain), "result-gain"),
    ...row("uniform derating", seconds(r.uniform_cycle_time_s), "result-uniform"),
    ...row(
      "gain over uniform",
      h(
        "span",
        {},
        gu === null || gu === undefined ? "— (no uniform run)" : percent(gu),
        uniformStands ? h("span.badge.uniform-stands", { title: "the method did not beat the one-factor derating" }, " uniform answer stands") : null,
      ),
      "result-gain-uniform",
    ),
    ...row("answer from", r.answer_source || "—", "result-source"),
    ...row("confidence", confidenceText(r.confidence), "result-confidence"),
    ...row("confidence's cost", confidenceCostText(r.confidence_cost), "result-confidence-cost"),
    ...row("cycles to converge", r.cycles_to_converge ?? "—", "result-converge"),
    ...row("parts (from the torques)", partsText(r.payloads), "result-parts"),
  );
}

/** Each part: declared → identified mass (± its standard error), and whether the planner used it. */
function partsText(parts) {
  if (!Array.isArray(parts) || parts.length === 0) return "— (none carried)";
  return h(
    "span",
    {},
    ...parts.map((p, i) => {
      const id = Number.isFinite(p.identified_kg) ? `${num(p.identified_kg, 3)} ± ${num(p.sigma_kg, 3)} kg` : "not identified";
      const used = p.adopted ? " (planned with it)" : " (declaration kept)";
      return h(`span.part${p.adopted ? ".bad" : ""}`, { dataset: { adopted: String(!!p.adopted) } }, `${i ? "; " : ""}${p.label}: declared ${num(p.declared_kg, 3)} kg → ${id}${used}`);
    }),
  );
}

/**
 * Per thermal point: predicted, the one-sided bounds at the confidence, T_max, margin, true temperature
 * and margin. The band's top is the (1 + c)/2 quantile; the constraint holds the one-sided c bound
 * (the cycles' predicted_upper_c) to T_max, so the top may pass T_max at a feasible answer.
 */
function bandTable(r, pointNames) {
  const p = r.predicted_temperature_c || [];
  const lo = r.predicted_lower_c || [];
  const up = r.predicted_upper_c || [];
  const tMax = r.t_max_c || [];
  const truth = r.true_stabilized_temperature_c || [];
  const tm = r.true_margin_k || [];
  const n = Math.max(p.length, up.length, tMax.length);
  const rows = [];
  for (let i = 0; i < n; i++) {
    const margin = Number.isFinite(tMax[i]) && Number.isFinite(p[i]) ? tMax[i] - p[i] : null;
    rows.push(
      h(
        "tr",
        {},
        h("th", { scope: "row" }, pointNames?.[i] ?? `point ${i + 1}`),
        h("td.num", {}, celsius(p[i], 2)),
        h("td.num.band", {}, Number.isFinite(lo[i]) ? `${num(lo[i], 2)} … ${celsius(up[i], 2)}` : "—"),
        h("td.num", {}, celsius(tMax[i])),
        h(`td.num${margin !== null && margin < 0 ? ".bad" : ""}`, {}, kelvin(margin, 2)),
        h("td.num", { title: "simulated truth" }, celsius(truth[i], 2)),
        h(`td.num${Number.isFinite(tm[i]) && tm[i] < 0 ? ".bad" : ""}`, { title: "simulated truth" }, kelvin(tm[i], 2)),
      ),
    );
  }
  const conf = confidenceText(r.confidence);
  return h(
    "table.data.compact#result-band",
    { dataset: { points: String(n) } },
    h("caption", {}, `Stabilised temperature at the answer, bounds at ${conf}`),
    h(
      "thead",
      {},
      h(
        "tr",
        {},
        h("th", { scope: "col" }, "Point"),
        h("th.num", { scope: "col" }, "Predicted"),
        h("th.num", { scope: "col" }, `Bounds (${conf}, one-sided)`),
        h("th.num", { scope: "col" }, "T_max"),
        h("th.num", { scope: "col" }, "T_max − predicted"),
        h("th.num", { scope: "col" }, "True"),
        h("th.num", { scope: "col" }, "True margin"),
      ),
    ),
    h("tbody", {}, rows),
    h(
      "tfoot",
      {},
      h(
        "tr",
        {},
        h(
          "td.small.muted",
          { colspan: "7" },
          `The limit holds the one-sided ${conf} upper bound to T_max (the live chart's "upper" lines). ` +
            "True: the simulator's stabilised temperature of the answer's expected cycle.",
        ),
      ),
    ),
  );
}

function limits(r) {
  const events = r.events || [];
  return h(
    "div#result-limits",
    {},
    h(
      "p",
      {},
      h("span", { id: "result-violations", class: r.violations ? "bad-text" : "" }, `${r.violations ?? 0} executed cycles over a limit`),
      ", ",
      h("span", { id: "result-limit-events", class: r.limit_events ? "bad-text" : "" }, `${r.limit_events ?? 0} with a torque or velocity event`),
    ),
    events.length
      ? h("ul#result-events.events", {}, events.map((e) => h("li", {}, e)))
      : h("p#result-events.muted.small", {}, "No limit event from the controller."),
  );
}

function allowances(r) {
  const a = r.noise_allowance || [];
  if (!a.length) return null;
  const names = r.constraint_names || [];
  const outliers = r.noise_outliers || [];
  return h(
    "details#result-noise",
    {},
    h("summary", {}, "Noise allowances (from the cell's repeated cycles)"),
    h(
      "table.data.compact",
      {},
      h("tbody", {}, a.map((v, i) => h("tr", {}, h("th", { scope: "row" }, names[i] ?? `g${i + 1}`), h("td.num", {}, num(v, 4))))),
    ),
    outliers.length
      ? h(
          "p#result-noise-outliers.small",
          {},
          "Left out as outliers of their repeats (still counted as measured): ",
          outliers.map((o) => `cycle ${o.cycle ?? "?"} ${o.constraint} (${num(o.value, 3)}, the others ${num(o.others_mean, 3)})`).join("; "),
        )
      : null,
  );
}

/** The result panel of a finished optimisation job (``job.result``); null when there is none. */
export function resultPanel(job, pointNames) {
  const r = job?.result;
  if (job?.kind !== "optimisation" || !r || typeof r !== "object") return null;
  return h(
    "section#result-panel.panel.result-panel",
    { "aria-labelledby": "result-title" },
    h("h3#result-title", {}, "Result"),
    statusLine(r),
    figures(r),
    bandTable(r, pointNames),
    limits(r),
    allowances(r),
  );
}

/** Per motion: its generator, duration and the profile generator's status with the stretch. */
export function profileTable(descriptors) {
  if (!Array.isArray(descriptors) || !descriptors.length) return null;
  return h(
    "table.data.compact#profiles-table",
    {},
    h("caption", {}, "Profiles of the answer (per motion)"),
    h(
      "thead",
      {},
      h(
        "tr",
        {},
        h("th", { scope: "col" }, "Motion"),
        h("th", { scope: "col" }, "Generator"),
        h("th.num", { scope: "col" }, "Duration"),
        h("th", { scope: "col" }, "Profile status"),
      ),
    ),
    h(
      "tbody",
      {},
      descriptors.map((d) =>
        h(
          "tr",
          {},
          h("th", { scope: "row" }, d.motion ?? "—"),
          h("td", {}, d.generator ?? "—"),
          h("td.num", {}, seconds(d.duration_s)),
          h("td", {}, profileBadge(d) ?? h("span.muted", { title: "closed-form profile: no solver status" }, "closed form")),
        ),
      ),
    ),
  );
}
