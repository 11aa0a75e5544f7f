"""Write docs/screenshots/*.png: every view of the dashboard at 1280×800, on fresh demo data.

    .venv/bin/python -m tests.web.screenshots [--out docs/screenshots]

Starts the real server on free ports with a temporary data directory, runs an optimisation to
the end (pick_and_place, bzb) and a second one that is caught mid-run for the live view, then
photographs the overview, the thermal model (report and Figure 1, the import form with a
validation message), the jobs live view and the trajectory view with the 3D scene.
Needs what the e2e test needs: playwright (pip) and Debian's Chromium.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from ._support import REPO, VIEWPORT, image_spread, launch_chromium, missing_browser_reason, running_server


def _wait_points(pg, selector: str, more_than: int, timeout_ms: float = 60_000) -> None:
    pg.wait_for_function(
        "([sel, n]) => { const el = document.querySelector(sel); return el && +el.dataset.points > n; }",
        arg=[selector, more_than],
        timeout=timeout_ms,
    )


def _settle(pg, ms: int = 600) -> None:
    pg.evaluate("window.scrollTo(0, 0)")
    pg.wait_for_timeout(ms)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "screenshots")
    args = ap.parse_args(argv)
    reason = missing_browser_reason()
    if reason:
        print(f"screenshots: {reason}", file=sys.stderr)
        return 2
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)

    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory(prefix="thermopt-shots-") as tmp:
        with running_server(Path(tmp) / "data", Path(tmp) / "server.log") as srv:
            tasks = {t["name"]: t["id"] for t in srv.get_json("/tasks")}
            done = srv.post_json(
                "/jobs",
                {
                    "kind": "optimisation",
                    "task_id": tasks["pick_and_place"],
                    "method": "bzb",
                    "max_cycles": 120,
                },
            )
            srv.wait_job(done["id"], {"succeeded"}, timeout_s=300)
            live = srv.post_json(
                "/jobs",
                {
                    "kind": "optimisation",
                    "task_id": tasks["simple"],
                    "method": "bzb",
                    "max_cycles": 80,
                    "pace_s": 0.2,
                },
            )
            with sync_playwright() as p:
                browser = launch_chromium(p)
                pg = browser.new_context(viewport=VIEWPORT).new_page()

                pg.goto(f"{srv.url}/#/jobs/{live['id']}")
                _wait_points(pg, "#chart-cycle-time", 30)
                _settle(pg, 300)
                pg.screenshot(path=str(out / "jobs-live.png"))
                print("jobs-live.png")

                pg.goto(f"{srv.url}/#/models/1")
                _wait_points(pg, "#chart-fit", 10)
                _wait_points(pg, "#chart-error-v", 10)
                _settle(pg)
                pg.screenshot(path=str(out / "thermal-model.png"))
                print("thermal-model.png")
                pg.locator("#fig1-title").scroll_into_view_if_needed()
                pg.fill("#imp-name", "lab campaign 3")
                pg.fill("#imp-content", "run,duration_s,I_1\n1,21600,3748\n")
                pg.click("#import-dataset")
                pg.wait_for_selector("#import-errors .msg-error")
                pg.evaluate("document.querySelector('#fig1-title').scrollIntoView({block: 'start'})")
                pg.wait_for_timeout(400)
                pg.screenshot(path=str(out / "thermal-model-figure1-import.png"))
                print("thermal-model-figure1-import.png")

                srv.wait_job(live["id"], {"succeeded"}, timeout_s=120)
                pg.goto(f"{srv.url}/#/overview")
                pg.wait_for_selector(
                    f"#jobs-table tr[data-job-id='{live['id']}'] td:nth-child(7):has-text('%')"
                )
                _settle(pg)
                pg.screenshot(path=str(out / "overview.png"))
                print("overview.png")

                pg.goto(f"{srv.url}/#/trajectory/{done['id']}")
                _wait_points(pg, "#chart-velocity", 10)
                pg.click("label[for=joint-2]")
                _wait_points(pg, "#chart-torque", 10)
                pg.wait_for_selector("#viewer-replay:not([disabled])")
                pg.click("#viewer-replay")
                pg.wait_for_selector("#viewer-msg .msg-ok")
                frame = pg.frame_locator("#viewer-iframe")
                frame.locator("canvas").first.wait_for(state="visible", timeout=30_000)
                try:  # viser's "software WebGL" notice hides part of the scene: close it
                    frame.locator(".mantine-Notification-closeButton").first.click(timeout=5000)
                except Exception:
                    pass
                try:  # play the optimised cycle for a moment so that the arm is mid-motion
                    frame.get_by_role("button", name="Play").click(timeout=5000)
                    pg.wait_for_timeout(1800)
                    frame.get_by_role("button", name="Pause").click(timeout=5000)
                except Exception:
                    pass
                deadline = time.monotonic() + 30
                while (
                    image_spread(pg.locator("#viewer-iframe").screenshot(), (0.02, 0.45, 0.6, 0.98))[0] <= 8
                ):
                    if time.monotonic() > deadline:
                        print("warning: the 3D view looks blank", file=sys.stderr)
                        break
                    pg.wait_for_timeout(1000)
                _settle(pg)
                pg.screenshot(path=str(out / "trajectory.png"))
                print("trajectory.png")
                browser.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
