"""The NLP of one motion on fixed knots (eqs. 33–39): objective, constraints, analytic Jacobians."""

from __future__ import annotations

import copy

import numpy as np
from scipy.linalg import lapack

from ...errors import InvalidInput
from ...path import JointPath, LinearPath
from ...robot import RobotModel
from ...thermal import ThermalModel
from .coefficients import _PieceChebyshev
from .heat_terms import gauss_newton, heat_jacobian
from .options import SplineOptions
from .rows import MONOTONE_FLOOR, _gauss_nodes, _Points, _RowPlan, _State, _uniform_inner
from .scaling import scaled_min_con

_PLAN_CACHE_SIZE = 64  # row plans kept per point layout (see SplineProblem._plan)


class SplineProblem:
    """The NLP of one motion on fixed knots; :meth:`evaluate` gives values and Jacobians in h."""

    def __init__(
        self,
        robot: RobotModel,
        path: JointPath,
        thermal: ThermalModel | None,
        knots: np.ndarray,
        resource: np.ndarray | None = None,
        options: SplineOptions | None = None,
    ) -> None:
        self.robot = robot
        self.path = path
        self.options = opt = options or SplineOptions()
        self.knots = np.asarray(knots, dtype=float)
        n = self.knots.size
        self._check_resource(thermal, resource)

        self.viscous = robot.viscous
        self.coulomb = robot.coulomb
        self.gauss_points = opt.gauss_points or (6 if isinstance(path, LinearPath) else 8)
        self.vlim = robot.velocity_limit * (1 - opt.limit_margin)
        self.tlim = robot.peak_torque * (1 - opt.limit_margin)

        self._set_points(_uniform_inner(n, max(1, opt.limit_points_per_piece)))
        mid = (self.knots[:-1] + self.knots[1:]) / 2
        self._piece_sign = np.sign(path.sample(mid).dq)  # of Q' on each piece (n − 1, n_j)
        self._set_friction()
        # A straight path has constant Q' and Q'' = 0: precompute what depends on them only.
        self._const_dq = path.sample(np.zeros(1)).dq[0] if isinstance(path, LinearPath) else None
        self._set_const_path()
        # Per piece a polynomial: m, c, g are analytic on every piece (no piece straddles a path
        # breakpoint, see .knots), so the interpolant is exact to ~1e-15 (the heat to ~1e-14).
        self._coef = _PieceChebyshev(robot, path, self)
        # The interior pieces, each with a row on the middle Bernstein coefficient of its λ̇
        # (see :meth:`constraint_blocks`); the end pieces leave or reach rest, where λ̇ = 0 at
        # the end and END_SHARE's check point holds the sign of the end acceleration.
        self._hull_pieces = np.arange(1, max(1, n - 2))
        self._bind(thermal, resource)

    def with_inner_points(self, inner_tau: np.ndarray, heat_nodes: bool = True) -> SplineProblem:
        """The same problem with the limit points between the knots at ``inner_tau`` (n − 1, k),
        any k; shares the path coefficients (their interpolant does not depend on the points).
        Without ``heat_nodes`` it has no Gauss nodes: a problem for :meth:`_limit_state` and
        :meth:`_limit_slack` only (the limit points' values are the same to the bit)."""
        inner_tau = np.asarray(inner_tau, dtype=float)
        if inner_tau.ndim != 2 or inner_tau.shape[0] != self.knots.size - 1:
            raise InvalidInput(f"inner_tau: expected shape ({self.knots.size - 1}, k), got {inner_tau.shape}")
        other = copy.copy(self)
        other._set_points(inner_tau, heat_nodes)
        other._set_friction()
        other._set_const_path()
        if hasattr(other._coef, "for_points"):
            other._coef = other._coef.for_points(other)
        other._bind(other.thermal, other.resource)
        return other

    def _set_const_path(self) -> None:
        """On a straight path, the Q'-dependent terms of :meth:`_path_terms` at every point (Q' is
        the same everywhere, Q'' = 0); None on other paths."""
        self._const_path = None
        if self._const_dq is not None:
            dq = np.repeat(self._const_dq[:, None], self.points.piece.size, axis=1)  # (n_j, P)
            self._const_path = self._path_terms(dq, None)

    def _set_friction(self) -> None:
        """Coulomb torque F_s sign(q̇) per point, (n_j, P), from the sign of Q' on its piece (a
        piece holds no reversal, see :mod:`.knots`), and at each reversal knot the mean of its two
        sides, with half their difference kept as a margin of the torque rows (both sides hold)."""
        n = self.knots.size
        sign = self._piece_sign  # (n − 1, n_j)
        coul = self.coulomb[:, None] * sign.T[:, self.points.piece]  # (n_j, P)
        left = self.coulomb[:, None] * sign[:-1].T  # inner knots 1 … n − 2: the piece before …
        right = self.coulomb[:, None] * sign[1:].T  # … and after
        coul[:, 1 : n - 1] = (left + right) / 2
        margin = np.zeros((self.robot.n_joints, self._n_limit))
        margin[:, 1 : n - 1] = np.abs(right - left) / 2
        self._coul = coul
        self._rev_margin = (margin / self.tlim[:, None]).T.ravel()  # point-major, like the torque rows

    def _set_points(self, inner_tau: np.ndarray, heat_nodes: bool = True) -> None:
        """Every point-dependent array, for limit points at fractions ``inner_tau`` (n − 1, k) of
        each piece besides the knots (the same k on every piece); no Gauss nodes without
        ``heat_nodes``."""
        opt, n = self.options, self.knots.size
        # Points: the knots (τ = 0 of each piece, τ = 1 of the last) and evenly spaced points
        # inside each piece carry the limit checks; the Gauss nodes carry the heat integral.
        gx, gw = _gauss_nodes(self.gauss_points) if heat_nodes else (np.zeros(0), np.zeros(0))
        self._plan_cache: dict = {}  # see _plan; a new point layout starts an empty one
        pieces = np.arange(n - 1)
        inside = np.asarray(inner_tau, dtype=float)  # (n − 1, per piece)
        self.inner_tau = inside
        self.points = _Points(
            np.concatenate([pieces, [n - 2], np.repeat(pieces, inside.shape[1]), np.repeat(pieces, gx.size)]),
            np.concatenate([np.zeros(n - 1), [1.0], inside.ravel(), np.tile(gx, n - 1)]),
        )
        self._n_knot_pts = n
        self._n_limit = nl = n + inside.size
        self._inner = np.ones(self._n_limit, dtype=bool)
        self._inner[[0, n - 1]] = False
        self._inner_idx = np.flatnonzero(self._inner)
        self._gauss_w = np.tile(gw, n - 1)
        self.n_var = n - 1

        # Eq. (34) as constant maps of h and of the slopes ΔΛ/h: d = D s, diag(C) = E h.
        self._dk = np.diff(self.knots)
        self._eye = np.eye(n - 1)
        self._d_of_s = np.zeros((n, n - 1))
        self._d_of_s[pieces, pieces] = 6.0
        self._d_of_s[pieces + 1, pieces] = -6.0
        self._diag_of_h = np.abs(self._d_of_s) / 3.0

        # h-independent parts of eq. (33) at every point (τ fixed within its piece):
        # λ = Λ_i u + Λ_{i+1} τ + h_i² (a0 α0 + a1 α1), λ̇ = ΔΛ_i / h_i + h_i (a0 β0 + a1 β1),
        # λ̈ = a0 u + a1 τ with u = 1 − τ and a0, a1 the knot accelerations of the piece; the
        # three combinations of (a0, a1) come from one product with the knot accelerations.
        piece, tau = self.points.piece, self.points.tau
        p_all = piece.size
        u = 1.0 - tau
        self._u, self._w = u, tau
        self._al0, self._al1 = (u**3 - u) / 6, (tau**3 - tau) / 6
        self._be0, self._be1 = 1 / 6 - u**2 / 2, tau**2 / 2 - 1 / 6
        self._al01, self._be01 = np.stack([self._al0, self._al1]), np.stack([self._be0, self._be1])
        pairs = ((self._al0, self._al1), (self._be0, self._be1), (u, tau))
        self._combine = self._combine_rows(pairs, piece, n)
        self._combine_limit = (
            self._combine
            if p_all == nl
            else self._combine_rows([(c0[:nl], c1[:nl]) for c0, c1 in pairs], piece[:nl], n)
        )
        l0, l1 = self.knots[piece], self.knots[piece + 1]
        self._base = l0 * u + l1 * tau
        self._dl = l1 - l0
        self._ldd_x = np.stack([np.zeros(p_all), u, tau])  # ∂λ̈/∂(h_i, a0, a1)

        # Quadrature of the heat integral: points and ∂w_p/∂h_i (constant: w is linear in h).
        if opt.quadrature == "gauss":
            self._quad = slice(nl, p_all)
            dw = np.zeros((n - 1, p_all - nl))
            dw[piece[nl:], np.arange(p_all - nl)] = self._gauss_w
        else:
            self._quad = slice(0, n)
            dw = np.zeros((n - 1, n))
            dw[pieces, pieces] += 0.5
            dw[pieces, pieces + 1] += 0.5
        self._dweights = dw
        self._dweights_t = np.ascontiguousarray(dw.T)
        qp = piece[self._quad]
        self._by_piece_t = np.zeros((qp.size, n - 1))  # sums over the points of each piece
        self._by_piece_t[np.arange(qp.size), qp] = 1.0
        self._by_piece = np.ascontiguousarray(self._by_piece_t.T)
        # Piece i's point values depend on (h_i, a0 = Λ̈_i, a1 = Λ̈_{i+1}): positions n + i, i,
        # i + 1 of u = [Λ̈; h]; the flat indices of their 3 × 3 blocks in a (2n−1)² matrix.
        lifted = np.stack([n + pieces, pieces, pieces + 1], axis=1)
        self._lifted_flat = (lifted[:, :, None] * (2 * n - 1) + lifted[:, None, :]).ravel()

    @staticmethod
    def _combine_rows(pairs, piece: np.ndarray, n: int) -> np.ndarray:
        """(3P, n): row r·P + p holds c0_r[p], c1_r[p] in columns piece[p], piece[p] + 1, for
        the three pairs (c0_r, c1_r) of (P,) arrays (flat-index writes, no 2-D fancy indexing)."""
        p_all = piece.size
        out = np.zeros(3 * p_all * n)
        base = np.arange(p_all) * n + piece
        for row, (c0, c1) in enumerate(pairs):
            flat = base + row * p_all * n
            out[flat] = c0
            out[flat + 1] += c1
        return out.reshape(3 * p_all, n)

    @staticmethod
    def _check_resource(thermal: ThermalModel | None, resource: np.ndarray | None) -> np.ndarray:
        m = thermal.n_points if thermal is not None else 0
        out = np.zeros(m) if resource is None else np.asarray(resource, dtype=float)
        if out.shape != (m,):
            raise InvalidInput(f"resource: expected {m} values (one per thermal point), got {out.shape}")
        return out

    def _bind(self, thermal: ThermalModel | None, resource: np.ndarray | None) -> None:
        """Set what depends on the thermal model and the resource (the rest depends on the
        robot, the path, the knots and the options only)."""
        self.thermal = thermal
        self.resource = self._check_resource(thermal, resource)
        if thermal is not None:
            self._ab = np.vstack([thermal.A.T, thermal.B.T])  # (2n, m)
            self._budget = thermal.budget_rate
        self._blocks = self.constraint_blocks()
        self._n_con = self._blocks["monotone_hull"].stop
        self._plans: dict[bytes, _RowPlan] = {}
        self._q: np.ndarray | None = None
        self._q_key: bytes | None = None

    @property
    def coefficients(self):
        """The interpolant of m, c, g (eq. 37) per piece, for :func:`.verify.dense_violation`."""
        return self._coef if hasattr(self._coef, "values_at") else None

    def rebound(self, thermal: ThermalModel | None, resource: np.ndarray | None = None) -> SplineProblem:
        """The same problem (robot, path, knots, options) for another thermal model or resource,
        sharing everything that does not depend on them (the path coefficients above all)."""
        other = copy.copy(self)
        other._bind(thermal, resource)
        return other

    # ----- the model along the path at the check points -----------------------------------
    def _path_terms(self, dq: np.ndarray, ddq: np.ndarray | None):
        """Q'-dependent terms, each (n, P): Q', Q'', F_v Q', F_s sign(Q'); and (P_limit,) the
        velocity-limit κ = max_j |Q'_j| / v_j and ∂κ/∂λ."""
        nl = self._n_limit
        kappa_j = np.abs(dq[:, :nl]) / self.vlim[:, None]
        jstar = np.argmax(kappa_j, axis=0)
        lim = np.arange(nl)
        kappa = kappa_j[jstar, lim]
        dkappa = None
        if ddq is not None:
            dkappa = np.sign(dq[jstar, lim]) * ddq[jstar, lim] / self.vlim[jstar]
        # λ̇ ≥ 0 is a constraint, so q̇_j has the sign of Q'_j (eq. 39): Coulomb friction is
        # smooth in h, including at the end points where the motion starts from rest.
        return dq, ddq, self.viscous[:, None] * dq, self._coul, kappa, dkappa

    def constraint_blocks(self) -> dict[str, slice]:
        """Where each family of constraints sits in the vector returned by :meth:`evaluate`."""
        n_pts, n_j = self._n_limit, self.robot.n_joints
        sizes = [("thermal", self.thermal.n_points if self.thermal is not None else 0)]
        sizes.append(("velocity", n_pts if self.options.velocity_limits else 0))
        sizes.append(("torque_upper", n_pts * n_j if self.options.torque_limits else 0))
        sizes.append(("torque_lower", n_pts * n_j if self.options.torque_limits else 0))
        sizes.append(("monotone", int(self._inner.sum())))
        # λ̇ is quadratic on a piece: its Bernstein coefficients are λ̇ at the two knots and
        # b1 = ΔΛ/h + h (Λ̈_i − Λ̈_{i+1}) / 6; all three ≥ 0 hold λ̇ ≥ 0 on the whole piece. The
        # knots' rows are in "monotone"; this block is b1's, one per interior piece. Rows at
        # check points alone let a pressed crawl re-form its dip between them in every round
        # (a review's 6 kg zig-zag cooling motion: solver_stopped at −7e-7).
        sizes.append(("monotone_hull", int(self._hull_pieces.size)))
        out, start = {}, 0
        for name, size in sizes:
            out[name] = slice(start, start + size)
            start += size
        return out

    def _state(self, h: np.ndarray) -> _State:
        """Values of the objective and constraints at h, with the intermediates the Jacobian needs."""
        s = _State()
        s.h = h = np.asarray(h, dtype=float)
        # Knot accelerations, eq. (34): C(h) Λ̈ = d(h), tridiagonal (LAPACK gtsv).
        s.diag = self._diag_of_h @ h
        *_, acc, info = lapack.dgtsv(h, s.diag, h, self._d_of_s @ (self._dk / h))
        if info != 0:  # pragma: no cover - C is strictly diagonally dominant for h > 0
            raise np.linalg.LinAlgError(f"tridiagonal solve failed (info={info})")
        s.acc = acc
        s.hi = hi = h[self.points.piece]
        p_all = hi.size
        s.s_lam, s.s_ld, s.ldd = (self._combine @ acc).reshape(3, p_all)
        s.lam = self._base + hi * hi * s.s_lam
        s.ld = ld = self._dl / hi + hi * s.s_ld
        lam = np.minimum(np.maximum(s.lam, 0.0), 1.0)
        v, s.coef_aux = self._coef(lam)  # (3n, P)
        n = self.robot.n_joints
        s.m, s.c = v[:n], v[n : 2 * n]
        if self._const_path is not None:
            dq, ddq, visc_dq, coul, kappa, dkappa = self._const_path
        else:
            ps = self.path.sample(lam)
            dq, ddq, visc_dq, coul, kappa, dkappa = self._path_terms(
                np.ascontiguousarray(ps.dq.T), np.ascontiguousarray(ps.ddq.T)
            )
        s.dq, s.ddq, s.visc_dq, s.kappa, s.dkappa = dq, ddq, visc_dq, kappa, dkappa
        s.qd = dq * ld
        # Γ = m λ̈ + c λ̇² + g + F_v Q' λ̇ + F_s sign(Q') (eq. 37), each (n, P).
        s.tau_c = v[2 * n :] + coul
        torque = s.m * s.ldd
        torque += s.c * (ld * ld)
        torque += s.tau_c
        torque += visc_dq * ld
        s.torque = torque
        s.t_f = t_f = float(h.sum())
        s.t_scale = t_scale = max(t_f, 1e-3)
        blocks, nl = self._blocks, self._n_limit
        con = np.empty(self._n_con)
        s.heat = s.weights = None
        if self.thermal is not None:
            q = self._quad
            s.weights = w = self._dweights_t @ h
            tq, vq = torque[:, q], s.qd[:, q]
            s.heat = self._ab.T @ np.concatenate([(tq * tq) @ w, (vq * vq) @ w])
            budget = self._budget
            con[blocks["thermal"]] = (budget * t_f + self.resource - s.heat) / budget
        if self.options.velocity_limits:
            con[blocks["velocity"]] = 1.0 - ld[:nl] * kappa
        if self.options.torque_limits:
            ratio = (torque[:, :nl] / self.tlim[:, None]).T.ravel()  # point-major
            con[blocks["torque_upper"]] = 1.0 - ratio - self._rev_margin
            con[blocks["torque_lower"]] = 1.0 + ratio - self._rev_margin
        # Monotone time law; the two end points are at rest by construction (λ̇ ≡ 0 there).
        con[blocks["monotone"]] = ld[self._inner_idx] * t_scale - MONOTONE_FLOOR
        hp = self._hull_pieces
        s.hull = self._dk[hp] / h[hp] + h[hp] * (acc[hp] - acc[hp + 1]) / 6.0
        con[blocks["monotone_hull"]] = s.hull * t_scale - MONOTONE_FLOOR
        s.con = con
        s.eq = np.array([acc[0], acc[-1]]) * t_scale**2 if self.options.zero_end_acceleration else None
        return s

    def _limit_state(self, h: np.ndarray) -> _State:
        """The part of :meth:`_state` at the P_limit limit points (the knots, then the inner
        points): h, acc, hi, s_lam, s_ld, ldd, lam, ld, m, c, tau_c, dq, ddq, visc_dq, kappa,
        dkappa, each over those points only; for the start's passes that look at the velocity
        and torque rows alone (:func:`.start._equalised_start`)."""
        s = _State()
        s.h = h = np.asarray(h, dtype=float)
        s.diag = self._diag_of_h @ h
        *_, acc, info = lapack.dgtsv(h, s.diag, h, self._d_of_s @ (self._dk / h))
        if info != 0:  # pragma: no cover - see _state
            raise np.linalg.LinAlgError(f"tridiagonal solve failed (info={info})")
        s.acc = acc
        nl = self._n_limit
        s.hi = hi = h[self.points.piece[:nl]]
        s.s_lam, s.s_ld, s.ldd = (self._combine_limit @ acc).reshape(3, nl)
        s.lam = self._base[:nl] + hi * hi * s.s_lam
        s.ld = self._dl[:nl] / hi + hi * s.s_ld
        lam = np.minimum(np.maximum(s.lam, 0.0), 1.0)
        if hasattr(self._coef, "limit_values"):
            v = self._coef.limit_values(lam)
        else:  # pragma: no cover - every problem has the piecewise interpolant
            v = self._coef(np.concatenate([lam, self.points.tau[nl:]]))[0][:, :nl]
        n = self.robot.n_joints
        s.m, s.c = v[:n], v[n : 2 * n]
        if self._const_path is not None:
            dq, ddq, visc_dq, coul, kappa, dkappa = self._const_path
            dq, visc_dq = dq[:, :nl], visc_dq[:, :nl]
        else:
            ps = self.path.sample(lam)
            dq, ddq, visc_dq, coul, kappa, dkappa = self._path_terms(
                np.ascontiguousarray(ps.dq.T), np.ascontiguousarray(ps.ddq.T)
            )
        s.dq, s.ddq, s.visc_dq, s.kappa, s.dkappa = dq, ddq, visc_dq, kappa, dkappa
        s.tau_c = v[2 * n :] + coul[:, :nl]
        return s

    def _limit_slack(self, h: np.ndarray) -> np.ndarray:
        """min over its velocity and torque rows of c at each limit point, (P_limit,): what
        :meth:`_state` gives those rows, from :meth:`_limit_state` (no heat, no Gauss nodes)."""
        s = self._limit_state(h)
        nl = self._n_limit
        out = np.full(nl, np.inf)
        if self.options.velocity_limits:
            out = np.minimum(out, 1.0 - s.ld * s.kappa)
        if self.options.torque_limits:
            ld = s.ld
            torque = s.m * s.ldd
            torque += s.c * (ld * ld)
            torque += s.tau_c
            torque += s.visc_dq * ld
            ratio = (torque / self.tlim[:, None]).T.ravel()  # point-major, as in _state
            # min(1 − r − margin, 1 + r − margin) = 1 − |r| − margin, to the bit
            worst = (1.0 - np.abs(ratio) - self._rev_margin).reshape(nl, -1).min(axis=1)
            out = np.minimum(out, worst)
        return out

    def _plan(self, rows: np.ndarray) -> _RowPlan:
        key = rows.tobytes()
        plan = self._plans.get(key)
        if plan is None:
            # The plans of this point layout, shared by every problem rebound from it: a plan
            # depends on the rows, the layout and the thermal model (kept, compared by identity).
            shared = self._plan_cache.get((key, id(self.thermal)))
            if shared is not None and shared[0] is self.thermal:
                plan = shared[1]
            else:
                plan = _RowPlan(self, rows)
                if len(self._plan_cache) > _PLAN_CACHE_SIZE:
                    self._plan_cache.clear()
                self._plan_cache[(key, id(self.thermal))] = (self.thermal, plan)
            if len(self._plans) > 16:
                self._plans.clear()
            self._plans[key] = plan
        return plan

    def _q_buffer(self, col_scale: np.ndarray | None) -> np.ndarray:
        """Q = [∂Λ̈/∂h; I; 1ᵀ] of :class:`_RowPlan` with its columns scaled; rows [n:] filled."""
        key = None if col_scale is None else col_scale.tobytes()
        if self._q_key != key or self._q is None:
            n = self.knots.size
            q = np.empty((2 * n, n - 1))
            q[n : 2 * n - 1] = self._eye
            q[-1] = 1.0
            if col_scale is not None:
                q[n:] *= col_scale
            self._q, self._q_key = q, key
        return self._q

    def _acc_sensitivity(self, s: _State) -> np.ndarray:
        """∂Λ̈/∂h (n, n−1): C ∂Λ̈/∂h_k = ∂d/∂h_k − (∂C/∂h_k) Λ̈, one banded solve for all k."""
        h, acc = s.h, s.acc
        n = acc.size
        s6 = 6 * self._dk / (h * h)
        a0, a1 = acc[:-1], acc[1:]
        rhs = np.zeros((n, n - 1))
        flat = rhs.reshape(-1)
        # h_k appears in rows k and k+1 of C (2, 1 / 1, 2) and in d through the slope ΔΛ_k / h_k:
        # entries (k, k) and (k + 1, k), every n-th of the flat array from 0 and from n − 1.
        flat[::n] = -(s6 + 2 * a0 + a1)
        flat[n - 1 :: n] = s6 - (a0 + 2 * a1)
        *_, x, info = lapack.dgtsv(h, s.diag, h, rhs, overwrite_b=True)
        if info != 0:  # pragma: no cover - see _state
            raise np.linalg.LinAlgError(f"tridiagonal solve failed (info={info})")
        return x

    def _jacobian(
        self, s: _State, plan: _RowPlan, col_scale: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Rows ``plan`` of ∂c/∂h and ∂eq/∂h (eqs. 38–39 with the points moving in λ), each
        column times ``col_scale`` if given."""
        dacc = self._acc_sensitivity(s)  # (n, n−1)
        # Every point depends on h through (h_i, a0, a1) of its piece: ∂x/∂h = x_h e_i +
        # x_a0 ∂a0/∂h + x_a1 ∂a1/∂h. The partials of λ and λ̇ (λ̈ = a0 u + a1 τ), each (3, P),
        # at every point, or (no thermal row in the plan) at the P_limit limit points only:
        p_all = plan.n_points
        pts = slice(0, p_all)
        hi = s.hi[pts]
        hi2 = hi * hi
        lam_x = np.empty((3, p_all))
        np.multiply(hi2, self._al01[:, pts], out=lam_x[1:])
        np.multiply(2 * hi, s.s_lam[pts], out=lam_x[0])
        ld_x = np.empty((3, p_all))
        np.multiply(hi, self._be01[:, pts], out=ld_x[1:])
        np.subtract(s.s_ld[pts], self._dl[pts] / hi2, out=ld_x[0])
        ld = s.ld[pts]
        # ∂Γ = g_lam ∂λ + g_ld ∂λ̇ + m ∂λ̈ (eq. 38), per (direction, point, joint).
        n = self.robot.n_joints
        dv = self._coef.derivative(s.coef_aux, p_all)  # (3n, P)
        g_lam = dv[:n] * s.ldd[pts]
        g_lam += dv[n : 2 * n] * (ld * ld)
        g_lam += dv[2 * n :]
        if s.ddq is not None:
            g_lam += self.viscous[:, None] * s.ddq[:, pts] * ld
        g_ld = 2 * s.c[:, pts] * ld
        g_ld += s.visc_dq[:, pts]
        tq_x = g_lam[:, None, :] * lam_x  # (n, 3, P)
        tq_x += g_ld[:, None, :] * ld_x
        tq_x[:, 1:] += s.m[:, None, pts] * self._ldd_x[1:, pts]
        s.partials = (dacc, lam_x, ld_x, tq_x) if p_all == s.hi.size else None

        n = self.knots.size
        q = self._q_buffer(col_scale)
        if col_scale is None:
            q[:n] = dacc
        else:
            np.multiply(dacc, col_scale, out=q[:n])
        jac = np.empty((plan.n_rows, n - 1))
        n_th = plan.thermal.size
        if n_th:
            y = heat_jacobian(self, s, plan, lam_x, ld_x, tq_x)  # (rows, 3, n−1)
            y_h, y_0, y_1 = y[:, 0], y[:, 1], y[:, 2]
            w = np.zeros((n_th, 2 * n))
            w[:, : n - 1] = y_0
            w[:, 1:n] += y_1
            w[:, n : 2 * n - 1] = y_h
            w[:, -1] = 1.0
            np.matmul(w, q, out=jac[:n_th])
        if plan.n_limit_rows:
            parts = []
            if plan.vel.size:
                p = plan.vel
                val = -s.kappa[p] * ld_x[:, p]
                if s.dkappa is not None:
                    val -= (ld[p] * s.dkappa[p]) * lam_x[:, p]
                parts.append(val)
            if plan.tq_flat.size:
                parts.append(tq_x.reshape(-1)[plan.tq_flat] * plan.tq_fac)
            if plan.mono.size:
                parts.append(s.t_scale * ld_x[:, plan.mono])
            if plan.hull.size:
                hp = plan.hull_pieces
                hh, sixth = s.h[hp], s.t_scale / 6.0
                a0, a1 = s.acc[hp], s.acc[hp + 1]
                x_h = (a0 - a1) * sixth - self._dk[hp] / (hh * hh) * s.t_scale
                parts.append(np.stack([x_h, hh * sixth, -hh * sixth]))
            x_h, x_0, x_1 = np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0]
            # row r at a point of piece i: x_a0 ∂Λ̈_i/∂h + x_a1 ∂Λ̈_{i+1}/∂h + x_h e_i (+ λ̇ 1ᵀ for
            # λ̇ ≥ 0), each column times col_scale: the rows of Q = q picked and combined
            pc = plan.limit_piece
            lim = jac[n_th:]
            np.multiply(x_0[:, None], q[pc], out=lim)
            lim += x_1[:, None] * q[pc + 1]
            lim.reshape(-1)[plan.limit_h_flat] += x_h * q[n + pc, pc]
            if (plan.mono.size or plan.hull.size) and s.t_f > 1e-3:
                # (through t_scale = t_f: the λ̇ rows, then the hull rows, close the block)
                tail = np.concatenate([ld[plan.mono], s.hull[plan.hull]])
                lim[lim.shape[0] - tail.size :] += tail[:, None] * q[-1]
        jac_eq = None
        if s.eq is not None:
            jac_eq = np.vstack([dacc[0], dacc[-1]]) * s.t_scale**2 + 2 * s.eq[:, None] / s.t_scale
            if col_scale is not None:
                jac_eq *= col_scale
        return jac, jac_eq

    def _gauss_newton(
        self, s: _State, a: np.ndarray, b: np.ndarray, col_scale: np.ndarray | None = None
    ) -> np.ndarray:
        """:func:`.heat_terms.gauss_newton` of this problem (at a state :meth:`_jacobian` has seen)."""
        return gauss_newton(self, s, a, b, col_scale)

    def _scaled(self, s: _State, limits: bool = True):
        """min c(k) over every c of :meth:`evaluate` for the time-scaled intervals k·h, in closed form
        (with ``limits=False`` over the thermal and λ̇ ≥ 0 rows only): :func:`.scaling.scaled_min_con`."""
        return scaled_min_con(self, s, limits)

    def evaluate(self, h: np.ndarray, with_jacobian: bool = True, rows: np.ndarray | None = None):
        """Objective t_f, constraints c(h) ≥ 0 (normalised), equalities, and Jacobians in h.

        Returns ``(t_f, c, eq, jac, jac_eq)``, or ``(t_f, c, eq, extra)`` without Jacobians.
        ``rows`` (bool mask over c) restricts the Jacobian to those constraints.
        """
        s = self._state(h)
        if not with_jacobian:
            return s.t_f, s.con, s.eq, {"heat": s.heat, "torque": s.torque.T}
        rows = np.ones(self._n_con, dtype=bool) if rows is None else np.asarray(rows, dtype=bool)
        jac, jac_eq = self._jacobian(s, self._plan(rows))
        return s.t_f, s.con, s.eq, jac, jac_eq

    # ----- helpers for the solver -----------------------------------------------------------
    def feasible(self, h: np.ndarray, tol: float = 0.0) -> bool:
        return bool(np.all(self._state(h).con >= -tol))

    def thermal_residual(self, h: np.ndarray) -> np.ndarray:
        """T(M) − budget·d(M) (K·s) per point for the spline with intervals h."""
        s = self._state(h)
        return s.heat - self.thermal.budget_rate * s.t_f
