// Numbers with their units, and small DOM helpers shared by the views.

const NBSP = "\u202f"; // narrow no-break space between a number and its unit

export function num(v, digits = 3) {
  if (v === null || v === undefined || Number.isNaN(v)) return "—";
  if (!Number.isFinite(v)) return v > 0 ? "∞" : "−∞";
  const s = Number(v).toFixed(digits);
  return (Number(s) === 0 ? s.replace("-", "") : s).replace("-", "−");
}

export function sci(v, digits = 3) {
  if (v === null || v === undefined || !Number.isFinite(v)) return "—";
  if (v === 0) return "0";
  const a = Math.abs(v);
  if (a >= 1e-2 && a < 1e4) return Number(v.toPrecision(digits)).toString().replace("-", "−");
  return v.toExponential(digits - 1).replace("e+", "e").replace(/-/g, "−");
}

export const unit = (v, u, digits) => (v === null || v === undefined ? "—" : `${num(v, digits)}${NBSP}${u}`);
export const seconds = (v, digits = 3) => unit(v, "s", digits);
export const celsius = (v, digits = 1) => unit(v, "°C", digits);
export const kelvin = (v, digits = 1) => unit(v, "K", digits);
export const percent = (fraction, digits = 1) =>
  fraction === null || fraction === undefined ? "—" : `${num(fraction * 100, digits)}${NBSP}%`;

export function duration(s) {
  if (s === null || s === undefined || !Number.isFinite(s)) return "—";
  if (s < 60) return `${num(s, s < 10 ? 1 : 0)}${NBSP}s`;
  const m = Math.floor(s / 60);
  const r = Math.round(s - 60 * m);
  if (m < 60) return `${m}${NBSP}min ${r}${NBSP}s`;
  return `${Math.floor(m / 60)}${NBSP}h ${m % 60}${NBSP}min`;
}

export function when(iso) {
  if (!iso) return "—";
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return iso;
  return d.toLocaleString(undefined, {
    year: "numeric",
    month: "2-digit",
    day: "2-digit",
    hour: "2-digit",
    minute: "2-digit",
    second: "2-digit",
  });
}

/** h("tag.class#id", {attrs}, children…): a DOM element; strings become text nodes. */
export function h(spec, attrs = {}, ...children) {
  const m = /^([a-z0-9-]+)?((?:[.#][\w-]+)*)$/i.exec(spec);
  const el = document.createElement(m?.[1] || "div");
  for (const part of (m?.[2] || "").match(/[.#][\w-]+/g) || []) {
    if (part[0] === ".") el.classList.add(part.slice(1));
    else el.id = part.slice(1);
  }
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === false || v === null || v === undefined) continue;
    if (k.startsWith("on") && typeof v === "function") el.addEventListener(k.slice(2), v);
    else if (k === "dataset") Object.assign(el.dataset, v);
    else if (k === "text") el.textContent = v;
    else if (v === true) el.setAttribute(k, "");
    else el.setAttribute(k, String(v));
  }
  for (const c of children.flat(Infinity)) {
    if (c === null || c === undefined || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

/**
 * A job's status badge. With the job's ``outcome`` (issue 14) a finished job without an answer (an
 * optimisation whose result is infeasible) reads "finished — no feasible answer" in the no-answer
 * colour, not a green success; ``data-status`` stays the job's status, ``data-outcome`` is the
 * outcome's value, and the title its message.
 */
export function statusBadge(status, outcome = null) {
  const noAnswer = status === "succeeded" && outcome?.answer === false;
  const attrs = { "data-status": status };
  if (outcome) {
    attrs["data-outcome"] = outcome.value;
    attrs.title = outcome.message;
  }
  return h(`span.badge.status-${noAnswer ? "no-answer" : status}`, attrs, noAnswer ? outcome.message : status);
}

/** The status and outcome of a job as one key: a view redraws its badge when this changes. */
export function statusKey(job) {
  return `${job.status}/${job.outcome?.value ?? ""}`;
}

export const TERMINAL = new Set(["succeeded", "failed", "cancelled", "interrupted"]);

/** One message line in a live region: kind = info | ok | error. */
export function say(region, text, kind = "info") {
  region.replaceChildren(text ? h(`p.msg.msg-${kind}`, {}, text) : "");
}

/** Gain 1 − t_opt/t_nominal of an optimisation result (null when unknown). */
export function gainOf(result) {
  if (!result) return null;
  if (typeof result.gain === "number") return result.gain;
  const { nominal_cycle_time_s: n, optimized_cycle_time_s: o } = result;
  return n && o ? 1 - o / n : null;
}

/** min over points of T_max − predicted (°C), or null. */
export function marginOf(tMax, predicted) {
  if (!Array.isArray(predicted) || !predicted.length) return null;
  let m = Infinity;
  predicted.forEach((t, i) => {
    const lim = Array.isArray(tMax) ? tMax[i] : tMax;
    if (Number.isFinite(t) && Number.isFinite(lim)) m = Math.min(m, lim - t);
  });
  return Number.isFinite(m) ? m : null;
}

/** Payload of a task definition: the heaviest part gripped (true and declared masses). */
export function payloadOf(definition) {
  let mass = 0;
  let declared = 0;
  for (const step of definition?.cycle || []) {
    if (step.kind === "gripper" && step.action === "grip") {
      mass = Math.max(mass, step.mass_kg ?? 0);
      declared = Math.max(declared, step.declared_mass_kg ?? step.mass_kg ?? 0);
    }
  }
  return { mass, declared };
}

export function payloadText(definition) {
  const { mass, declared } = payloadOf(definition);
  if (!mass && !declared) return "none";
  const d = declared === mass ? "" : ` (planner told ${num(declared, 1)}${NBSP}kg)`;
  return `${num(mass, 1)}${NBSP}kg${d}`;
}
