"""An independent verifier of a time law along a path: none of the optimiser's code.

Torques by per-sample ``pinocchio.rnea`` on the robot's Pinocchio model, friction re-implemented
from the model's own damping and friction arrays (F_v q̇ + F_s sign q̇), the thermal model's
A, B and budget applied by hand. The heat integral ∫(AΓ² + Bq̇²) dt is Gauss–Legendre (8 nodes)
on sub-intervals of at most ``dt`` that are split at every knot of the time law, at every
breakpoint of a via-point path and at every joint reversal (a root of q̇_j(t), found in time by
sign changes on a fine grid and Brent's method), so the Coulomb jump never falls inside one.
Limits are checked every ``dt``, at every Gauss node, and on both sides of every split point.
Used by the tests and by ``benchmarks/profiles.py``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.optimize import brentq

GAUSS_NODES = 8
_SIDE = 1e-10  # s, the offset of the two sides of a split point


def _state(path, law, t):
    lam, ld, ldd = law.evaluate(np.atleast_1d(t))
    s = path.sample(np.clip(lam, 0.0, 1.0))
    qd = s.dq * ld[:, None]
    qdd = s.ddq * (ld * ld)[:, None] + s.dq * ldd[:, None]
    return s.q, qd, qdd


def _torque(robot, q, qd, qdd):
    model = robot.model
    data = model.createData()
    tau = np.array([pin.rnea(model, data, q[i], qd[i], qdd[i]) for i in range(q.shape[0])])
    return tau + np.asarray(model.damping) * qd + np.asarray(model.friction) * np.sign(qd)


def _time_of_lambda(law, lam_target: float) -> float:
    def f(t: float) -> float:
        return float(law.evaluate(np.array([t]))[0][0]) - lam_target

    return brentq(f, 0.0, law.duration, xtol=1e-15)


def split_times(path, law, fine: float = 1e-4) -> np.ndarray:
    """0, t_f, the knot times, the path's breakpoints and every root of each q̇_j (sorted)."""
    t_f = law.duration
    cuts = [0.0, t_f, *np.asarray(getattr(law, "times", []), dtype=float)]
    for lam_b in np.asarray(getattr(path, "knots", []), dtype=float)[1:-1]:
        cuts.append(_time_of_lambda(law, float(lam_b)))
    t = np.linspace(0.0, t_f, max(3, int(np.ceil(t_f / fine)) + 1))
    qd = _state(path, law, t)[1]
    for j in range(qd.shape[1]):
        sign = np.sign(qd[1:-1, j])
        idx = np.flatnonzero(sign[:-1] * sign[1:] < 0) + 1
        for i in idx:

            def f(x, j=j):
                return float(_state(path, law, np.array([x]))[1][0, j])

            cuts.append(brentq(f, t[i], t[i + 1], xtol=1e-15))
    return np.unique(np.array(cuts))


def verify(robot, path, thermal, law, resource=None, dt: float = 1e-3) -> dict[str, float]:
    """Largest relative violations (≤ 0: none) and the heat per thermal point (K·s)."""
    cuts = split_times(path, law)
    xg, wg = np.polynomial.legendre.leggauss(GAUSS_NODES)
    nodes, weights = [], []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        k = max(1, int(np.ceil((b - a) / dt)))
        edges = np.linspace(a, b, k + 1)
        half = np.diff(edges) / 2
        mid = (edges[:-1] + edges[1:]) / 2
        nodes.append((mid[:, None] + half[:, None] * xg[None, :]).ravel())
        weights.append((half[:, None] * wg[None, :]).ravel())
    t_nodes, w = np.concatenate(nodes), np.concatenate(weights)
    q, qd, qdd = _state(path, law, t_nodes)
    tau = _torque(robot, q, qd, qdd)
    sides = np.concatenate([cuts[1:] - _SIDE, cuts[:-1] + _SIDE, law.grid(dt)[1:-1]])
    qs, qds, qdds = _state(path, law, sides)
    tau_s = _torque(robot, qs, qds, qdds)
    all_tau, all_qd = np.vstack([tau, tau_s]), np.vstack([qd, qds])
    model = robot.model
    out = {
        "velocity": float(np.max(np.abs(all_qd) / np.asarray(model.velocityLimit)) - 1),
        "torque": float(np.max(np.abs(all_tau) / np.asarray(model.effortLimit)) - 1),
        # λ̇ ≥ 0 (the law never runs back along the path), relative: −min λ̇·t_f at the nodes
        "monotone": float(-min(0.0, law.evaluate(t_nodes)[1].min()) * law.duration),
    }
    if thermal is not None:
        heat = thermal.A @ (w @ tau**2) + thermal.B @ (w @ qd**2)
        p = np.zeros(thermal.n_points) if resource is None else np.asarray(resource)
        budget = thermal.budget_rate * law.duration
        out["thermal"] = float(np.max((heat - budget - p) / budget))
        out["heat"] = heat
    return out


def worst(violation: dict) -> float:
    """The largest of the relative violations (thermal, torque, velocity, monotone)."""
    return max(v for k, v in violation.items() if k in ("thermal", "torque", "velocity", "monotone"))
