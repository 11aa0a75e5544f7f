// REST client of /api/v1: JSON in and out, problem+json errors, the bearer token for writes.

const BASE = "/api/v1";
const TOKEN_KEY = "thermopt.apiToken";

export class ApiError extends Error {
  /** A non-2xx answer: status, the problem's detail and its field errors [{field, message}]. */
  constructor(status, problem) {
    super(problem?.detail || `HTTP ${status}`);
    this.status = status;
    this.problem = problem || {};
    this.errors = Array.isArray(problem?.errors) ? problem.errors : [];
  }
}

export function getToken() {
  try {
    return sessionStorage.getItem(TOKEN_KEY) || "";
  } catch {
    return "";
  }
}

export function setToken(token) {
  try {
    if (token) sessionStorage.setItem(TOKEN_KEY, token);
    else sessionStorage.removeItem(TOKEN_KEY);
  } catch {
    /* storage disabled: the token lives for this page only */
  }
  document.dispatchEvent(new CustomEvent("thermopt:token"));
}

const WRITES = new Set(["POST", "PUT", "PATCH", "DELETE"]);

/** fetch() a path under /api/v1; resolves to the parsed JSON (null for 204), rejects with ApiError. */
export async function request(method, path, body, { signal } = {}) {
  const headers = { Accept: "application/json, application/problem+json" };
  const init = { method, headers, signal };
  if (body !== undefined) {
    headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  const token = getToken();
  if (token && WRITES.has(method)) headers.Authorization = `Bearer ${token}`;
  let res;
  try {
    res = await fetch(BASE + path, init);
  } catch (err) {
    if (err.name === "AbortError") throw err;
    throw new ApiError(0, { detail: `the server did not answer (${err.message}); is thermopt running?` });
  }
  if (res.status === 204) return null;
  const text = await res.text();
  let data = null;
  try {
    data = text ? JSON.parse(text) : null;
  } catch {
    data = { detail: text.slice(0, 300) };
  }
  if (!res.ok) {
    const err = new ApiError(res.status, data);
    if (res.status === 401) document.dispatchEvent(new CustomEvent("thermopt:unauthorized", { detail: err }));
    throw err;
  }
  return data;
}

export const api = {
  get: (path, opts) => request("GET", path, undefined, opts),
  post: (path, body, opts) => request("POST", path, body ?? {}, opts),
  put: (path, body, opts) => request("PUT", path, body, opts),
  del: (path, opts) => request("DELETE", path, undefined, opts),
};

export const eventsUrl = (jobId, after) => `${BASE}/jobs/${jobId}/events${after ? `?after=${after}` : ""}`;

/** Every event of a job's log after ``after`` (paged), optionally of one kind. */
export async function jobHistory(jobId, { after = 0, kind, signal, onPage } = {}) {
  const items = [];
  let pos = after;
  let jobStatus = null;
  for (;;) {
    const q = new URLSearchParams({ after: String(pos), limit: "1000" });
    if (kind) q.set("kind", kind);
    const page = await api.get(`/jobs/${jobId}/history?${q}`, { signal });
    items.push(...page.items);
    jobStatus = page.job_status;
    if (onPage) onPage(page.items);
    if (!page.items.length || page.next_after === pos) break;
    pos = page.next_after;
    if (page.items.length < 1000) break;
  }
  return { items, last: pos, jobStatus };
}
