"""The dashboard's status badge (web/js/format.js) with a job's outcome (issue 14): an infeasible
optimisation is "finished — no feasible answer", not a green "succeeded". Runs the module in Node
with a minimal DOM (no browser); skipped without Node."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

WEB = Path(__file__).resolve().parents[2] / "web"
NODE = shutil.which("node")

_SCRIPT = """
class Node {}
class El extends Node {
  constructor(tag) { super(); this.tag = tag; this.classes = []; this.attrs = {}; this.children = [];
    this.dataset = {}; this.id = ""; this.classList = { add: (c) => this.classes.push(c) }; }
  setAttribute(k, v) { this.attrs[k] = v; }
  addEventListener() {}
  append(...c) { this.children.push(...c); }
  get textContent() { return this.children.map((c) => c.text ?? c.textContent).join(""); }
}
globalThis.Node = Node;
globalThis.document = { createElement: (t) => new El(t), createTextNode: (text) => ({ text }) };
const { statusBadge, statusKey } = await import(process.argv[1]);
const cases = JSON.parse(process.argv[2]);
const out = cases.map(([status, outcome]) => {
  const el = statusBadge(status, outcome);
  return { classes: el.classes, attrs: el.attrs, text: el.textContent, key: statusKey({ status, outcome }) };
});
console.log(JSON.stringify(out));
"""

INFEASIBLE = {"value": "infeasible", "answer": False, "message": "finished — no feasible answer"}
CONVERGED = {"value": "converged", "answer": True, "message": "finished: converged to a feasible answer"}


def _badges(cases: list) -> list[dict]:
    module = (WEB / "js" / "format.js").as_uri()
    run = subprocess.run(
        [NODE, "--input-type=module", "-e", _SCRIPT, module, json.dumps(cases)],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout)


@pytest.mark.skipif(NODE is None, reason="needs node")
def test_an_infeasible_job_is_not_shown_as_a_success():
    infeasible, converged, plain, running, failed = _badges(
        [
            ["succeeded", INFEASIBLE],
            ["succeeded", CONVERGED],
            ["succeeded", None],
            ["running", None],
            ["failed", {"value": "failed", "answer": False, "message": "worker died"}],
        ]
    )
    assert infeasible["text"] == "finished — no feasible answer"
    assert "status-no-answer" in infeasible["classes"] and "status-succeeded" not in infeasible["classes"]
    # the e2e tests' selectors keep working: data-status is still the job's status
    assert (
        infeasible["attrs"]["data-status"] == "succeeded"
        and infeasible["attrs"]["data-outcome"] == "infeasible"
    )
    assert infeasible["attrs"]["title"] == INFEASIBLE["message"]
    assert converged["text"] == "succeeded" and "status-succeeded" in converged["classes"]
    assert (
        converged["attrs"]["data-outcome"] == "converged"
        and converged["attrs"]["title"] == CONVERGED["message"]
    )
    assert plain == {
        "classes": ["badge", "status-succeeded"],
        "attrs": {"data-status": "succeeded"},
        "text": "succeeded",
        "key": "succeeded/",
    }
    assert running["text"] == "running" and "data-outcome" not in running["attrs"]
    assert failed["text"] == "failed" and "status-failed" in failed["classes"]  # a failure says so itself
    assert infeasible["key"] != converged["key"]  # the overview redraws when the outcome arrives


def test_every_view_that_shows_a_job_status_passes_its_outcome():
    calls = []
    for js in (WEB / "js").rglob("*.js"):
        if "vendor" in js.parts:
            continue
        text = js.read_text(encoding="utf-8")
        calls += [
            (js.name, line.strip())
            for line in text.splitlines()
            if "statusBadge(" in line and "function" not in line
        ]
    assert len(calls) >= 5, calls
    assert all("outcome" in line for _, line in calls), calls
    css = (WEB / "css" / "dashboard.css").read_text(encoding="utf-8")
    assert ".status-no-answer" in css
