# ruff: noqa  (the review's script, copied as it was: /work/wt/review16b/review/ext_boundary.py)
"""External-cell checks at their boundaries (review 16b; copied for issue 14, PORT from the environment). Plays an external job with the simulator;
at cycle 0 posts bad bodies (each must be 422), then at cycles 0..4 one near-boundary valid body each
(must be 201); every other cycle honest.   usage: ext_boundary.py JOB_ID [SCALE_CYCLE SCALE]
SCALE_CYCLE/SCALE: multiply every torque of that cycle by SCALE (a within-5x unit slip)."""

import copy, json, sys, time, urllib.request
import numpy as np
from thermopt_core.cell import CycleCommand, MotionCommand, SimulatedCell, load_task
from thermopt_core.robot import default_rx90
from server.cell_client import measurement_body

J = int(sys.argv[1])
SC = int(sys.argv[2]) if len(sys.argv) > 2 else -1
SCALE = float(sys.argv[3]) if len(sys.argv) > 3 else 1
PLAIN = len(sys.argv) > 4 and sys.argv[4] == "plain"  # no boundary variants, only the scaled cycle
SPIKE = (
    len(sys.argv) > 4 and sys.argv[4] == "spike"
)  # SCALE x peak at ONE sample of joint 1 instead of scaling
URL = f"http://127.0.0.1:{__import__('os').environ.get('PORT', '8017')}/api/v1/jobs/{J}"
R = default_rx90()
PK = np.asarray(R.peak_torque)
VL = np.asarray(R.velocity_limit)
UP = np.asarray(R.model.upperPositionLimit)
LO = np.asarray(R.model.lowerPositionLimit)


def post(body):
    r = urllib.request.Request(
        URL + "/cell/measurements",
        data=json.dumps(body).encode(),
        method="POST",
        headers={"Content-Type": "application/json"},
    )
    try:
        with urllib.request.urlopen(r) as f:
            return f.status, ""
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read().decode()).get("detail", "")[:230]


def bad_variants(b):
    dt = b["t_s"][1] - b["t_s"][0]
    out = []

    def v(name, fn):
        c = copy.deepcopy(b)
        fn(c)
        out.append((name, c))

    v("torque 5.01x peak", lambda c: c["torque_nm"][5].__setitem__(0, 5.01 * PK[0]))
    v("torque -5.01x peak", lambda c: c["torque_nm"][5].__setitem__(1, -5.01 * PK[1]))
    v("qd 5.01x limit", lambda c: c["qd_rad_s"][5].__setitem__(2, 5.01 * VL[2]))
    v("q upper+0.051", lambda c: c["q_rad"][5].__setitem__(0, UP[0] + 0.051))
    v("q lower-0.051", lambda c: c["q_rad"][5].__setitem__(3, LO[3] - 0.051))
    v("all-zero torque", lambda c: c.__setitem__("torque_nm", [[0.0] * 6 for _ in c["torque_nm"]]))
    v("durations count-1", lambda c: c["motion_durations_s"].pop())
    v("duration negative", lambda c: c["motion_durations_s"].__setitem__(0, -0.1))
    v("cycle_time x1000", lambda c: c.__setitem__("cycle_time_s", c["cycle_time_s"] * 1000))
    v("cycle_time /60", lambda c: c.__setitem__("cycle_time_s", c["cycle_time_s"] / 60))
    v("cycle_time t[-1]+3dt", lambda c: c.__setitem__("cycle_time_s", c["t_s"][-1] + 3 * dt))
    v("cycle_time t[-1]-3dt", lambda c: c.__setitem__("cycle_time_s", c["t_s"][-1] - 3 * dt))
    return out


def good_variant(k, b):
    c = copy.deepcopy(b)
    dt = b["t_s"][1] - b["t_s"][0]
    if k == 0:
        c["cycle_time_s"] = b["t_s"][-1] + dt
        return "cycle_time = t[-1]+dt (N*dt)", c
    if k == 1:
        c["torque_nm"][5][0] = 4.9 * PK[0]
        c["torque_nm"][6][1] = -4.9 * PK[1]
        return "torque 4.9x peak (2 samples)", c
    if k == 2:
        c["q_rad"][5][0] = UP[0] + 0.049
        c["q_rad"][6][3] = LO[3] - 0.049
        return "q range+-0.049", c
    if k == 3:
        c["qd_rad_s"][5][2] = 4.9 * VL[2]
        return "qd 4.9x limit", c
    if k == 4:
        c["cycle_time_s"] = b["t_s"][-1] + 1.9 * dt
        return "cycle_time = t[-1]+1.9dt", c
    return None, c


cell = None
last = None
tested = False
while True:
    with urllib.request.urlopen(URL + "/cell/next-cycle") as f:
        st, status = f.status, f.headers.get("x-job-status")
        req = json.load(f) if st == 200 else None
    if st == 204:
        if status in ("succeeded", "failed", "cancelled", "interrupted"):
            break
        time.sleep(0.05)
        continue
    if cell is None:
        cell = SimulatedCell(load_task(req["task"]), seed=4)
    k = req["cycle_index"]
    if k == last:
        time.sleep(0.05)
        continue
    m = cell.execute(CycleCommand(motions=tuple(MotionCommand(**x) for x in req["motions"])))
    b = measurement_body(k, m)
    if not tested and not (PLAIN or SPIKE):
        tested = True
        print("peak", PK.tolist(), "vel", VL.tolist(), "dt", b["t_s"][1], "n", len(b["t_s"]))
        for name, c in bad_variants(b):
            print(f"  BAD  {name:28s} -> {post(c)}")
    name, c = good_variant(k, b) if not (PLAIN or SPIKE) else (None, copy.deepcopy(b))
    if k == SC and SPIKE:
        c["torque_nm"][100][0] = SCALE * PK[0]
        name = f"one sample J1 torque {SCALE}x peak"
    elif k == SC:
        c["torque_nm"] = [[x * SCALE for x in r] for r in c["torque_nm"]]
        name = f"every torque x{SCALE}"
    st, d = post(c)
    last = k
    if name or st != 201:
        print(f"  cycle {k} {name or 'honest'} -> {st} {d}")
with urllib.request.urlopen(URL) as f:
    j = json.load(f)
r = j.get("result") or {}
print("job", J, j["status"], "cycles", j["cycles"], "error:", (j.get("error") or "")[:300])
print(
    "  nominal",
    r.get("nominal_cycle_time_s"),
    "best",
    r.get("optimized_cycle_time_s"),
    "gain",
    r.get("gain"),
    "status",
    r.get("status"),
    "|",
    r.get("status_message"),
)
