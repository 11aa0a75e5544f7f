// The dashboard's shell: hash routes (#/overview, #/models/ID, #/jobs/ID, #/trajectory/ID), the token.

import { getToken, setToken } from "./api.js";
import { say } from "./format.js";
import * as jobs from "./views/jobs.js";
import * as models from "./views/models.js";
import * as overview from "./views/overview.js";
import * as trajectory from "./views/trajectory.js";
import * as warmup from "./views/warmup.js";

const VIEWS = { overview, models, jobs, trajectory, warmup };
const TITLES = {
  overview: "Overview",
  models: "Thermal models",
  jobs: "Jobs",
  trajectory: "Trajectory",
  warmup: "Warm-up",
};

const main = document.getElementById("main");
const notice = document.getElementById("notice");
let current = null; // {name, id, cleanup}

export function parseRoute(hash) {
  const [path, query = ""] = hash.replace(/^#\/?/, "").split("?");
  const [name, id] = path.split("/");
  const params = Object.fromEntries(new URLSearchParams(query));
  return { name: VIEWS[name] ? name : "overview", id: id ? Number(id) : null, params };
}

function route() {
  const r = parseRoute(location.hash);
  if (current && current.name === r.name && current.update) {
    // same view, other item: let the view switch without a rebuild
    if (current.update(r) !== false) {
      highlight(r.name);
      return;
    }
  }
  if (current?.cleanup) current.cleanup();
  main.replaceChildren();
  say(notice, "");
  document.title = `${TITLES[r.name]} · thermopt`;
  highlight(r.name);
  const handle = VIEWS[r.name].mount(main, r) || {};
  current = { name: r.name, ...handle };
}

function highlight(name) {
  for (const a of document.querySelectorAll("nav a[data-view]")) {
    if (a.dataset.view === name) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  }
}

function tokenUi() {
  const panel = document.getElementById("token-panel");
  const form = document.getElementById("token-form");
  const input = document.getElementById("token-input");
  const state = document.getElementById("token-state");
  const show = () => {
    const set = Boolean(getToken());
    state.textContent = set ? "set" : "not set";
    state.classList.toggle("on", set);
  };
  form.addEventListener("submit", (e) => {
    e.preventDefault();
    setToken(input.value.trim());
    input.value = "";
    panel.open = false;
    say(notice, "API token saved for this tab.", "ok");
  });
  document.getElementById("token-clear").addEventListener("click", () => {
    setToken("");
    input.value = "";
    say(notice, "API token cleared.", "info");
  });
  document.addEventListener("thermopt:token", show);
  document.addEventListener("thermopt:unauthorized", () => {
    say(notice, "This server needs an API token for writes: enter it under “API token”.", "error");
    panel.open = true;
    input.focus();
  });
  show();
}

document.querySelector(".skip-link").addEventListener("click", (e) => {
  e.preventDefault();
  main.focus();
});

tokenUi();
window.addEventListener("hashchange", route);
if (!location.hash) history.replaceState(null, "", "#/overview");
route();
