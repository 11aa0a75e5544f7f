"""The operator dashboard in a real browser against the real server (issue 8).

Debian's Chromium driven by Playwright for Python: start a short optimisation from the form and see
its chart grow live (and resume after a reload), start a second one and cancel it, then open the
trajectory view of the first and check that the viser scene inside the iframe renders. Screenshots
of every step go to test-artifacts/ (and the server log, to read when something fails).

Run with ``.venv/bin/pytest -m e2e tests/web``; skipped when playwright or Chromium is missing.
"""

from __future__ import annotations

import time

import pytest

from ._support import (
    ARTIFACTS,
    VIEWPORT,
    image_spread,
    launch_chromium,
    missing_browser_reason,
    running_server,
)

pytestmark = [
    pytest.mark.e2e,
    pytest.mark.timeout(900),  # a loaded machine: the jobs below wait up to 300 s each
    pytest.mark.skipif(missing_browser_reason() is not None, reason=str(missing_browser_reason())),
]

OUT = ARTIFACTS / "e2e"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    OUT.mkdir(parents=True, exist_ok=True)
    with running_server(tmp_path_factory.mktemp("thermopt-data"), OUT / "server.log") as srv:
        yield srv


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = launch_chromium(p)
        yield b
        b.close()


@pytest.fixture
def page(browser, server):
    context = browser.new_context(viewport=VIEWPORT)
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    pg.set_default_timeout(30_000)
    yield pg
    pg.screenshot(path=str(OUT / "last.png"))
    context.close()
    assert not errors, f"uncaught errors in the page: {errors}"


def points(pg, chart: str) -> int:
    return int(pg.get_attribute(chart, "data-points") or 0)


def wait_points(pg, chart: str, more_than: int, timeout_ms: float = 30_000) -> int:
    pg.wait_for_function(
        "([sel, n]) => { const el = document.querySelector(sel); return el && +el.dataset.points > n; }",
        arg=[chart, more_than],
        timeout=timeout_ms,
    )
    return points(pg, chart)


def start_job(pg, *, task: str, max_cycles: int, pace_s: float) -> int:
    pg.select_option("#f-task_id", label=task)
    pg.select_option("#f-method", "bzb")
    pg.fill("#f-max_cycles", str(max_cycles))
    pg.fill("#f-pace_s", str(pace_s))
    before = pg.evaluate("location.hash")
    pg.click("#start-job")
    pg.wait_for_function("h => location.hash !== h && /^#\\/jobs\\/\\d+$/.test(location.hash)", arg=before)
    return int(pg.evaluate("location.hash").rsplit("/", 1)[1])


def test_dashboard_end_to_end(page, server):
    t0 = time.monotonic()
    pg = page
    pg.goto(server.url + "/")
    pg.wait_for_selector("#jobs-table")
    pg.wait_for_selector("#tasks-table tbody tr")
    assert "Stäubli" in pg.inner_text("main")
    pg.screenshot(path=str(OUT / "01-overview.png"))

    # --- the form: a 422 from the server shown next to the field it names ------------------------------
    pg.click("nav a[data-view=jobs]")
    pg.wait_for_selector("#f-task_id option", state="attached")
    pg.fill("#f-max_cycles", "1")
    pg.click("#start-job")
    pg.wait_for_selector("#err-max_cycles:not(:empty)")
    # the bound is the server's (OptimisationCreate.max_cycles: ge=6 since issue 14)
    assert "greater than or equal to 6" in pg.inner_text("#err-max_cycles")
    assert pg.get_attribute("#f-max_cycles", "aria-invalid") == "true"
    pg.screenshot(path=str(OUT / "02-validation.png"))

    # --- job A: a short optimisation, its chart fed live by the SSE stream ------------------------------
    job_a = start_job(pg, task="simple (2 motions)", max_cycles=30, pace_s=0.2)
    assert pg.inner_text("#err-max_cycles") == ""
    n1 = wait_points(pg, "#chart-cycle-time", 1)
    n2 = wait_points(pg, "#chart-cycle-time", n1)
    assert n2 > n1 >= 2
    assert pg.locator("#recent-cycles tbody tr").count() >= 2
    pg.screenshot(path=str(OUT / "03-live.png"))

    # a reload rebuilds from the history and streams on from the last event
    pg.reload()
    n3 = wait_points(pg, "#chart-cycle-time", n2 - 1)
    assert n3 >= n2
    wait_points(pg, "#chart-cycle-time", n3)

    # --- job B: started and cancelled -----------------------------------------------------------------
    job_b = start_job(pg, task="simple (2 motions)", max_cycles=300, pace_s=0.2)
    assert job_b != job_a
    pg.wait_for_selector("#cancel-job:not([disabled])")
    pg.click("#cancel-job")
    pg.wait_for_selector("#live-status [data-status=cancelled]", timeout=30_000)
    pg.wait_for_selector(f"#job-list [data-job-id='{job_b}'] [data-status=cancelled]", timeout=10_000)
    assert server.get_json(f"/jobs/{job_b}")["status"] == "cancelled"
    pg.screenshot(path=str(OUT / "04-cancelled.png"))

    # --- job A finished: its gain on the overview, its trajectories and the 3D view -------------------
    done = server.wait_job(job_a, {"succeeded", "failed", "cancelled", "interrupted"}, timeout_s=300)
    assert done["status"] == "succeeded", done
    pg.goto(f"{server.url}/#/jobs/{job_a}")
    pg.wait_for_selector("#live-status [data-status=succeeded]")
    assert points(pg, "#chart-cycle-time") == done["cycles"] > 0

    pg.goto(f"{server.url}/#/trajectory/{job_a}")
    wait_points(pg, "#chart-velocity", 10)
    wait_points(pg, "#chart-torque", 10)
    assert pg.inner_text("#traj-gain").endswith("%")
    pg.wait_for_selector("#viewer-iframe", timeout=10_000)
    pg.wait_for_selector("#viewer-replay:not([disabled])")
    pg.click("#viewer-replay")
    pg.wait_for_selector("#viewer-msg .msg-ok")
    canvas = pg.frame_locator("#viewer-iframe").locator("canvas").first
    canvas.wait_for(state="visible", timeout=30_000)

    # The scene (ground grid, robot) must be drawn: the canvas's lower-left part, away from viser's
    # panel (top right) and notices (top left), is not one flat colour.
    deadline = time.monotonic() + 30
    while True:
        shot = pg.locator("#viewer-iframe").screenshot()
        distinct, spread = image_spread(shot, box=(0.02, 0.45, 0.6, 0.98))
        if distinct > 8 and spread > 2.0:
            break
        assert time.monotonic() < deadline, f"the 3D view stays blank ({distinct} colours, σ {spread:.2f})"
        pg.wait_for_timeout(1000)
    (OUT / "05-viewer-iframe.png").write_bytes(shot)
    pg.screenshot(path=str(OUT / "05-trajectory.png"))

    # --- the thermal-model view shows the warm-up time constants ---------------------------------------
    pg.goto(f"{server.url}/#/models")
    pg.wait_for_selector("#transient td.tau")
    assert pg.locator("#transient td.tau").count() == 6

    # --- the warm-up view of job A: nominal and optimised curves, time to within 1 K, time constants ------
    pg.goto(f"{server.url}/#/warmup/{job_a}")
    wait_points(pg, "[data-cycle=Nominal]", 10)
    wait_points(pg, "[data-cycle=Optimised]", 10)
    assert pg.locator(".warmup-table").count() == 2
    assert pg.locator(".warmup-table td.time-to-within").count() == 12
    pg.screenshot(path=str(OUT / "07-warmup.png"))

    # --- a monitor job paced for the eye: its alarm appears live while it runs --------------------------
    warm = server.get_json(f"/jobs/{job_a}/warmup")
    t_max = max(warm["nominal"]["stabilized_c"]) + 3.0
    monitor = server.post_json(
        "/jobs",
        {
            "kind": "monitor",
            "task_id": done["spec"]["task_id"],
            "hours": 3.0,
            "t_max_c": t_max,
            "ambient_ramp_k": 10.0,
            "ramp_start_h": 0.5,
            "ramp_hours": 1.0,
            "pace_s": 0.1,
        },
    )
    pg.goto(f"{server.url}/#/warmup/{monitor['id']}")
    pg.wait_for_selector("#alarm-list li.muted")  # the list starts empty ...
    pg.wait_for_selector("#alarm-list .alarm[data-kind=stabilized_above_limit]", timeout=60_000)  # ... then
    assert server.get_json(f"/jobs/{monitor['id']}")["status"] in ("running", "succeeded")
    pg.screenshot(path=str(OUT / "08-alarm-live.png"))

    pg.goto(server.url + "/#/overview")
    row = pg.locator(f"#jobs-table tr[data-job-id='{job_a}']")
    row.locator("td", has_text="%").first.wait_for()
    pg.screenshot(path=str(OUT / "06-overview-after.png"))
    assert time.monotonic() - t0 < 200


def finished_optimisation(server) -> dict:
    """A succeeded optimisation of ``server``: one an earlier test left, else a short one run now,
    so every test here runs alone or in any order."""
    for job in server.get_json("/jobs?kind=optimisation&status=succeeded")["items"]:
        return job
    created = server.post_json("/jobs", {"kind": "optimisation", "task_id": 1, "max_cycles": 6})
    return server.wait_job(created["id"], {"succeeded"}, timeout_s=300)


def test_result_band_uniform_gain_and_profile_status(page, server):
    """Issues 14/15 in the page: a short two-level job (uniform baseline first) at confidence 0.9
    shows the upper band live, then the result's band per point, gain over uniform, status with
    its message, limit events, and each motion's profile status on the trajectory view."""
    pg = page
    pg.goto(server.url + "/#/jobs")
    pg.wait_for_selector("#f-task_id option", state="attached")
    pg.wait_for_selector("#f-solver option", state="attached")
    assert pg.locator("#f-method option[value=uniform]").count() == 1
    # The form's names are the core's, through the OpenAPI schema (no copy in the page).
    from thermopt_core.optimize.results import METHODS, PENALTIES, SOLVERS

    for name, names in (("method", METHODS), ("penalty", PENALTIES), ("solver", SOLVERS)):
        shown = pg.eval_on_selector_all(f"#f-{name} option", "els => els.map(e => e.value)")
        assert shown == list(names), (name, shown)
    assert pg.input_value("#f-penalty") == "augmented-lagrangian" and pg.input_value("#f-solver") == "newuoa"
    pg.select_option("#f-task_id", label="simple (2 motions)")
    pg.select_option("#f-method", "two-level")
    pg.fill("#f-confidence", "0.9")
    pg.fill("#f-max_cycles", "14")
    pg.fill("#f-pace_s", "0")
    before = pg.evaluate("location.hash")
    pg.click("#start-job")
    pg.wait_for_function("h => location.hash !== h && /^#\\/jobs\\/\\d+$/.test(location.hash)", arg=before)
    job_id = int(pg.evaluate("location.hash").rsplit("/", 1)[1])
    spec = server.get_json(f"/jobs/{job_id}")["spec"]
    assert spec["confidence"] == 0.9 and spec["method"] == "two-level", spec

    # live: the upper bound drawn beside each point's prediction, the stage of each cycle
    pg.wait_for_function(
        "() => +(document.querySelector('#chart-temperature')?.dataset.bandPoints || 0) > 0", timeout=60_000
    )
    assert "upper 90" in pg.inner_text("#chart-temperature")
    pg.wait_for_selector("#stat-phase")
    assert "·" in pg.inner_text("#stat-phase")

    done = server.wait_job(job_id, {"succeeded", "failed", "cancelled", "interrupted"}, timeout_s=300)
    assert done["status"] == "succeeded", done
    r = done["result"]
    pg.wait_for_selector("#result-panel", timeout=30_000)
    pg.screenshot(path=str(OUT / "10-result-panel.png"), full_page=True)

    # status badge with its message, the confidence used
    assert pg.get_attribute("#result-status [data-status]", "data-status") == r["status"]
    assert pg.inner_text("#result-status-message") == r["status_message"] != ""
    assert pg.inner_text("#result-confidence").startswith("90")
    # the band per point at the answer, from the result's lower/upper
    rows = pg.locator("#result-band tbody tr")
    assert rows.count() == len(r["predicted_upper_c"]) > 0
    band = rows.first.locator("td.band").inner_text()
    lo, up = (float(x.split()[0].replace("\u2212", "-")) for x in band.split("…"))
    assert lo == pytest.approx(r["predicted_lower_c"][0], abs=0.006)
    assert up == pytest.approx(r["predicted_upper_c"][0], abs=0.006)
    assert lo <= r["predicted_temperature_c"][0] <= up
    # gain over the uniform derating of the same task (the baseline ran first)
    assert r["gain_over_uniform"] is not None
    gu = pg.inner_text("#result-gain-uniform")
    assert f"{r['gain_over_uniform'] * 100:.1f}".replace("-", "\u2212") in gu
    assert ("uniform answer stands" in gu) == (r["answer_source"] == "uniform")
    # what the confidence costs against eq. 1's point estimate, stated by the run
    cost = r["confidence_cost"]
    assert cost is not None and cost["confidence"] == 0.9
    cct = pg.inner_text("#result-confidence-cost")
    assert f"{abs(cost['cost']) * 100:.1f}" in cct and "band" in cct and "T_max" in cct
    assert f"{r['violations']} executed cycles over a limit" in pg.inner_text("#result-violations")
    assert pg.locator("#result-events li").count() == len(r["events"])

    # the trajectory view: each motion's profile status (and stretch when repaired)
    pg.goto(f"{server.url}/#/trajectory/{job_id}")
    pg.wait_for_selector("#profiles-table tbody tr")
    descriptors = r["descriptors"]
    assert pg.locator("#profiles-table tbody tr").count() == len(descriptors)
    badges = pg.locator("#profiles-table [data-profile-status]")
    want = [d for d in descriptors if d["status"]]
    assert want, descriptors  # two-level profiles come from the spline optimum
    assert badges.count() == len(want)
    for k, d in enumerate(want):
        text = badges.nth(k).inner_text()
        assert text.startswith(d["status"])
        if d["status"] == "repaired":
            assert f"×{d['stretch']:.3f}" in text
    pg.screenshot(path=str(OUT / "11-profiles.png"), full_page=True)


def test_trajectory_view_without_webgl(browser, server):
    """A browser without WebGL: the 3D view says so, the plots still work."""
    job = finished_optimisation(server)
    context = browser.new_context(viewport=VIEWPORT)
    context.add_init_script(
        """(() => {
          const real = HTMLCanvasElement.prototype.getContext;
          HTMLCanvasElement.prototype.getContext = function (kind, ...rest) {
            return /webgl/i.test(kind) ? null : real.call(this, kind, ...rest);
          };
        })();"""
    )
    pg = context.new_page()
    try:
        pg.goto(f"{server.url}/#/trajectory/{job['id']}")
        pg.wait_for_selector("#viewer-frame[data-state=no-webgl]", state="attached")
        assert "WebGL" in pg.inner_text("#viewer-msg")
        assert pg.locator("#viewer-iframe").count() == 0
        wait_points(pg, "#chart-velocity", 10)
        assert pg.get_attribute("#viewer-replay", "disabled") is not None
        pg.screenshot(path=str(OUT / "09-no-webgl.png"))
    finally:
        context.close()


# ----- a server that wants a token for writes: import a dataset, identify it ---------------------------
TOKEN = "e2e-secret-token"


@pytest.fixture(scope="module")
def token_server(tmp_path_factory):
    OUT.mkdir(parents=True, exist_ok=True)
    with running_server(
        tmp_path_factory.mktemp("thermopt-token-data"),
        OUT / "server-token.log",
        extra_env={"THERMOPT_API_TOKEN": TOKEN, "THERMOPT_VIEWER_ENABLED": "false"},
    ) as srv:
        yield srv


def dataset_csv(report: dict, runs: int = 20, t_amb_c: float = 25.0) -> str:
    """A measured campaign in the CSV format of docs/thermal.md, from the shipped model's report."""
    r = report["residuals"]
    header = ["run", "duration_s", "t_amb_c"]
    header += (
        [f"I_{j}" for j in range(1, 7)] + [f"V_{j}" for j in range(1, 7)] + [f"T_{i}" for i in range(1, 7)]
    )
    lines = ["# points: " + ", ".join(report["points"]), ",".join(header)]
    for k in range(runs):
        row = [
            r["run"][k],
            21600,
            t_amb_c,
            *r["I"][k],
            *r["V"][k],
            *(t_amb_c + x for x in r["measured_rise_k"][k]),
        ]
        lines.append(",".join(str(v) for v in row))
    return "\n".join(lines) + "\n"


def test_dataset_import_and_identification_with_a_token(browser, token_server):
    srv = token_server
    context = browser.new_context(viewport=VIEWPORT)
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    pg.set_default_timeout(30_000)
    try:
        csv = dataset_csv(srv.get_json("/thermal-models/1")["report"])
        pg.goto(srv.url + "/#/models")
        pg.wait_for_selector("#params-table tbody tr")

        # without the token the write is refused, and the page asks for it
        pg.fill("#imp-name", "lab campaign")
        pg.fill("#imp-content", "run,duration_s,I_1\n1,21600,3748\n")
        pg.click("#import-dataset")
        pg.wait_for_selector("#notice .msg-error")
        assert "token" in pg.inner_text("#notice").lower()
        assert pg.locator("#token-panel").get_attribute("open") is not None
        pg.fill("#token-input", TOKEN)
        pg.click("#token-form button[type=submit]")
        assert pg.inner_text("#token-state") == "set"

        # the server's validation message, next to the field it names
        pg.click("#import-dataset")
        pg.wait_for_selector("#imp-err-content:not(:empty)")
        assert "t_amb_c" in pg.inner_text("#imp-err-content")
        pg.screenshot(path=str(OUT / "07-import-invalid.png"))

        pg.fill("#imp-content", csv)
        pg.click("#import-dataset")
        pg.wait_for_selector("#import-errors .msg-ok")
        assert "20 runs" in pg.inner_text("#import-errors")
        pg.fill("#idf-name", "rx90 lab")
        pg.click("#start-identification")
        pg.wait_for_selector("#identify-status .msg-ok", timeout=60_000)
        models = srv.get_json("/thermal-models")
        new = models[-1]
        assert new["name"] == "rx90 lab" and new["has_report"]
        pg.wait_for_function(
            "id => document.querySelector('#model-select').value === String(id)", arg=new["id"]
        )
        pg.wait_for_selector("#params-table tbody tr")
        assert int(pg.get_attribute("#chart-fit", "data-points")) == 20 * 6
        pg.screenshot(path=str(OUT / "08-identified.png"), full_page=True)

        # the 3D view is off on this server: the trajectory view says so
        pg.goto(srv.url + "/#/trajectory")
        pg.wait_for_selector("#viewer-frame[data-state=disabled]", state="attached")
        assert "not running" in pg.inner_text("#viewer-msg")
    finally:
        context.close()
    assert not errors, f"uncaught errors in the page: {errors}"
