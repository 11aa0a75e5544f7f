// What the overview shows of a finished optimisation: gain and the temperature margin of its best cycle.
//
// The gain comes from the job's result. The margin is T_max − the temperature the model predicts for
// the best cycle, taken from the cycle event that first measured the final best cycle time (the
// result does not carry it). Finished jobs never change, so their summaries are cached for the tab.

import { api, jobHistory } from "./api.js";
import { gainOf, marginOf, TERMINAL } from "./format.js";

const KEY = "thermopt.summaries.v1";
const cache = new Map(loadCache());
const inflight = new Map();

function loadCache() {
  try {
    return Object.entries(JSON.parse(sessionStorage.getItem(KEY) || "{}"));
  } catch {
    return [];
  }
}

function saveCache() {
  try {
    sessionStorage.setItem(KEY, JSON.stringify(Object.fromEntries(cache)));
  } catch {
    /* full or disabled: keep it in memory */
  }
}

/** The cycle event of the best cycle among ``cycles`` (events' data), or null. */
export function bestCycleEvent(cycles) {
  if (!cycles.length) return null;
  const best = cycles[cycles.length - 1].best_cycle_time_s;
  if (!Number.isFinite(best)) return null;
  return (
    cycles.find((c) => c.best_cycle_time_s === best && c.cycle_time_s === best) ||
    cycles.find((c) => c.best_cycle_time_s === best) ||
    null
  );
}

export function summarise(result, cycles) {
  const ev = bestCycleEvent(cycles);
  const tMax = result?.t_max_c ?? ev?.t_max_c;
  // a result of issue 14 carries the prediction at its answer (predicted_temperature_c)
  const atAnswer = result?.best_predicted_temperature_c ?? result?.predicted_temperature_c;
  return {
    nominal: result?.nominal_cycle_time_s ?? cycles[0]?.cycle_time_s ?? null,
    best: result?.optimized_cycle_time_s ?? ev?.best_cycle_time_s ?? null,
    gain: gainOf(result),
    bestCycle: ev?.cycle ?? null,
    predicted: atAnswer ?? ev?.predicted_temperature_c ?? null,
    margin: marginOf(tMax, atAnswer ?? ev?.predicted_temperature_c),
    trueMargin: result ? marginOf(tMax, result.true_stabilized_temperature_c) : null,
    violations: result?.violations ?? null,
  };
}

/** The summary of an optimisation job (a JobPublic from the list); null for other jobs. */
export function jobSummary(job) {
  if (job.kind !== "optimisation" || !TERMINAL.has(job.status)) return Promise.resolve(null);
  const key = `${job.id}@${job.created_at}`; // ids restart with a new data directory
  if (cache.has(key)) return Promise.resolve(cache.get(key));
  if (inflight.has(key)) return inflight.get(key);
  const p = (async () => {
    const full = job.result !== undefined && job.result !== null ? job : await api.get(`/jobs/${job.id}`);
    // a result that names the best cycle's predicted temperatures spares reading the history
    const known =
      Array.isArray(full.result?.best_predicted_temperature_c) || Array.isArray(full.result?.predicted_temperature_c);
    const { items } = known ? { items: [] } : await jobHistory(job.id, { kind: "cycle" });
    const s = summarise(
      full.result,
      items.map((e) => e.data),
    );
    cache.set(key, s);
    saveCache();
    return s;
  })().finally(() => inflight.delete(key));
  inflight.set(key, p);
  return p;
}
