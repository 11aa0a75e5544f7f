"""The integrator's baseline: one derating factor on every descriptor, found on the cell.

An integrator who cannot tune 3N descriptors scales them all by one factor f — accel, vel and
decel of every motion at f × their nominal %, each capped at the hardware maxima (vel where its
motion's velocity stays inside the limit by twice its noise allowance) and floored at the
tuning's lower bounds — and looks for the largest f whose cycle stays inside every limit.
:class:`UniformFactor` is that one-parameter problem (x = [ln f]); :class:`FactorSearch` is its
search, stepped by the cycle loop of :class:`~.run.CellOptimisation` like any solver (ask/tell),
so the baseline gets the same nominal repeats, noise allowances, modifier-adapted start, limit
events, expected figures and checkpoints as the other methods.

The search keeps a bracket [u_lo, u_hi] of u = ln f: u_lo the largest factor measured inside
every limit by its allowance with no limit event, u_hi the smallest above it that was not. Each
new factor is the corrected model's boundary inside the bracket (modifier adaptation in one
dimension), kept a tenth of the bracket away from its ends, and plain bisection when the model
gives no sign change or the bracket did not halve in two steps. It stops when the bracket is
narrower than ``rel_tol`` in f, or at the hardware maxima.

A factor measured inside every limit but not kept (inside by less than one cycle's allowance) is
not yet a failure: it is run again, up to :data:`CONFIRM_REPEATS` times, while the mean of its
cycles stays inside, and the kept test judges the mean (its allowance shrinks as 1/√n). Taken as
the bracket's upper end at once, one unlucky reading at a velocity cap — where every faster
factor reads the same velocity — closed the bracket far short (a review's 5-via J1 swing:
9.272 s on one cell seed where the others reach 5.39 s).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.optimize import brentq

from ..cell import CycleCommand, Descriptor
from .bridge import SolverFinished
from .problems import BangZeroBangTuning

__all__ = ["UniformFactor", "FactorSearch", "CONFIRM_REPEATS"]

#: Runs of a factor measured inside but not kept, beyond its first, before it counts as failed.
#: Two more give a mean over three cycles, whose allowance is 1/√3 of one cycle's.
CONFIRM_REPEATS = 2


class UniformFactor(BangZeroBangTuning):
    """One factor f on every nominal descriptor: x = [ln f] (report §6.3's descriptors, derated)."""

    name = "uniform"
    model_start_evaluations = 60
    search = "factor"

    _vel_room: np.ndarray | None = None  # (N,) share of each vel maximum usable, once frozen

    @property
    def velocity_caps(self) -> np.ndarray | None:
        """(N,) each motion's vel cap as a share of its hardware maximum, once frozen (else
        ``None``: the cap follows the live noise allowance, 1 − 2a)."""
        return None if self._vel_room is None else self._vel_room.copy()

    def set_velocity_caps(self, room: np.ndarray | list[float]) -> None:
        """Freeze each motion's vel cap at ``room`` (N,) × its hardware maximum.

        The cycle loop sets it once, at the end of the nominal repeats (:meth:`velocity_room`
        of that allowance and of the read-out bias measured there), before any other command
        runs: the factor's bounds and :meth:`descriptors` then stay those of every command the
        search measures, and the top factor is the one the cell ran."""
        r = np.asarray(room, dtype=float).ravel()
        if r.size != len(self.motions) or not np.all(np.isfinite(r)):
            raise ValueError(f"set_velocity_caps: one finite share per motion, got {r.tolist()}")
        self._vel_room = np.clip(r, 0.0, 1.0)

    def velocity_room(
        self, read_out_bias: np.ndarray | None = None, read_out_floor: np.ndarray | None = None
    ) -> np.ndarray:
        """(N,) 1 − 2a − b: the share of its velocity limit each motion's predicted peak may use.

        a: the live noise allowance of the motion's velocity constraint, at least
        ``read_out_floor`` (N,), shares of the limit (z × the read-out noise σ of the motion's
        fastest joint, measured within the nominal's cycles: a few repeats can read a spread far
        below it, and the search's later, pooled allowance then judged every capped factor as
        inside by less than one allowance); b (N,): the measured
        constraint's bias over the model's prediction, in shares of the limit (≥ 0). The
        measured constraint is the largest of the controller's noisy samples, so over a long
        cruise it reads about 3σ of the noise high — as much as 2a: capped at 1 − 2a alone such
        a motion measures ≈ −a, fails the kept test, and the factor stops where it reaches full
        speed (a 5.2 rad J1 sweep: 1.99 where 22.5 is feasible). The bias is additive (sensor
        noise does not grow with the speed), so the one measured at the nominal holds at full
        speed; a slower nominal cruises longer over more samples, so it reads a little higher
        there (safe)."""
        a = self.noise_allowance()[self.velocity_slice]
        if read_out_floor is not None:
            a = np.maximum(a, np.asarray(read_out_floor, dtype=float))
        a = np.clip(a, 0.0, 0.5)
        b = np.zeros_like(a) if read_out_bias is None else np.asarray(read_out_bias, dtype=float)
        return np.clip(1.0 - 2.0 * a - np.clip(b, 0.0, 0.5), 0.0, 1.0)

    def _descriptor_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(3N,) floors and caps of the descriptors: the tuning's bounds, each vel capped where its
        motion's velocity stays inside the limit by twice that constraint's noise allowance
        (and the velocity read-out's bias, once :meth:`set_velocity_caps` froze them).

        A motion at the controller's 100 % runs at its velocity limit, which the measured
        constraint (mean plus allowance) reads as over: f would stop at the first motion to reach
        full speed while every other one could still go faster (a baseline 1.9 where 5.0 is
        feasible on a generated task). Twice the allowance is the two-level splines' own rule
        (a limit-bound motion must stay inside the screen's judgement of it). A bang-zero-bang
        motion's peak velocity ratio is vel / 100 on a straight path; on a via path the path's
        largest slope is sampled, so it can exceed that (+1.8 % at ~30 via points): the measured
        constraint still judges it, the cap then keeps less room (docs/optimize.md).
        """
        lo, hi = super().bounds()
        room = self.velocity_room() if self._vel_room is None else self._vel_room
        hi = hi.copy()
        hi[1::3] = np.maximum(lo[1::3], hi[1::3] * room)
        return lo, hi

    def descriptors(self, x: np.ndarray) -> np.ndarray:
        """(3N,) f × nominal clipped to the tuning's bounds (% of the nominal joint limits)."""
        lo, hi = self._descriptor_bounds()
        nominal = super().nominal()
        return np.clip(nominal * math.exp(float(np.asarray(x, dtype=float).ravel()[0])), lo, hi)

    @property
    def labels(self) -> list[str]:
        return ["ln_factor"]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """ln f from where every descriptor sits at its floor to where all are at their maxima."""
        lo, hi = self._descriptor_bounds()
        nominal = super().nominal()
        return np.array([math.log(np.min(lo / nominal))]), np.array([math.log(np.max(hi / nominal))])

    def nominal(self) -> np.ndarray:
        return np.zeros(1)

    def command(self, x: np.ndarray) -> CycleCommand:
        d = self.descriptors(x)
        return CycleCommand.bang_zero_bang(
            [Descriptor(accel=a, vel=v, decel=e) for a, v, e in d.reshape(-1, 3)]
        )

    def safe_point(self) -> np.ndarray:
        return np.zeros(1)


class FactorSearch:
    """A bracketing search for the largest feasible u = ln f, stepped by ask/tell.

    ``margin_of(u)``: the corrected model's max over constraints of prediction + allowance at u
    (≤ 0: predicted inside), evaluated with the loop's current modifier.
    """

    def __init__(
        self,
        lower: float,
        upper: float,
        feasible_u: float | None,
        margin_of: Callable[[float], float],
        rel_tol: float = 0.005,
        state: dict[str, Any] | None = None,
    ) -> None:
        self.lower, self.upper = float(lower), float(upper)
        self.margin_of = margin_of
        self.tol = math.log1p(rel_tol)
        self.lo = feasible_u
        self.hi: float | None = None
        # Set when the bracket's upper end is a factor the screen refused (never measured): the
        # model that refused it may be anchored far below it, so it is re-judged once the model
        # learns more, where a measured failure stays the upper end.
        self.hi_screened = False
        self.widths: list[float] = []
        self.pending: float | None = None
        self.confirms = 0  # repeats of the pending factor so far (it measured inside, not kept)
        self.stop_reason = ""
        if state is not None:
            self.lo, self.hi, self.widths = state["lo"], state["hi"], list(state["widths"])
            self.pending = state["pending"]
            self.hi_screened = bool(state.get("hi_screened", False))
            self.confirms = int(state.get("confirms", 0))

    @property
    def started(self) -> bool:
        return True

    def state(self) -> dict[str, Any]:
        return {
            "lo": self.lo,
            "hi": self.hi,
            "hi_screened": self.hi_screened,
            "widths": self.widths,
            "pending": self.pending,
            "confirms": self.confirms,
        }

    @property
    def confirming(self) -> bool:
        """Whether the pending factor is a repeat of one measured inside: the measurement, not
        the screen's model, judges it, so it runs."""
        return self.pending is not None and self.confirms > 0

    def _root(self, a: float, b: float) -> float | None:
        ga, gb = self.margin_of(a), self.margin_of(b)
        if (ga > 0) == (gb > 0):
            return None
        return float(brentq(self.margin_of, a, b, xtol=1e-5, rtol=1e-8))

    def _release_screened_hi(self, lo: float) -> None:
        """Drop an upper end only the screen set once the corrected model judges it inside."""
        if self.hi_screened and self.hi is not None and self.margin_of(self.hi) <= 0:
            self.hi, self.hi_screened = None, False
            self.widths.append(self.upper - lo)  # the bracket re-opened: not a halving

    def _next(self) -> float:
        lo = self.lower if self.lo is None else self.lo
        self._release_screened_hi(lo)
        if self.hi is None:
            if self.lo is not None and self.lo >= self.upper - 1e-12:
                raise SolverFinished(
                    "the factor is at its top: every descriptor at its hardware maximum (vel at its "
                    "velocity cap, inside the limit by twice its noise allowance)"
                )
            root = self._root(lo, self.upper)
            if root is None and self.margin_of(self.upper) <= 0:
                return self.upper  # the model says the maxima are inside
            if root is None or root < lo + self.tol:
                # Nothing above lo is inside, by the model: a small step. (With the screen's
                # allowance at the best point, a constraint that grows with f puts the boundary
                # at lo itself; a step of one tolerance, refused, closed the bracket after two
                # refusals, before the allowance had shrunk with the repeats: review 19, an 11 kg
                # part stopped at the task's own settings on 2 of 8 seeds.)
                return min(lo + 2 * self.tol, self.upper)
            return min(root, self.upper)
        width = self.hi - lo
        if width < self.tol:
            if self.lo is None:
                raise SolverFinished("no factor down to the lowest one was kept inside every limit")
            raise SolverFinished(f"bracket below {math.expm1(self.tol):.2%} of the factor")
        halved = len(self.widths) < 2 or width <= 0.5 * self.widths[-2]
        root = self._root(lo, self.hi) if halved else None
        if root is None or root < lo + self.tol:  # (no room above lo by the model: see above)
            return lo + 0.5 * width
        return min(max(root, lo + 0.1 * width), self.hi - 0.1 * width)

    def sync(self, kept_u: float | None) -> None:
        """The bracket's lower end is the factor the run keeps now (it falls back when repeats
        raise the allowance, and the bracket re-opens below what was believed feasible)."""
        if (
            self.pending is None
            and kept_u != self.lo
            and (kept_u is None or self.lo is None or kept_u < self.lo)
        ):
            self.lo = kept_u
            if self.hi is not None and self.lo is not None and self.hi <= self.lo:
                self.hi, self.hi_screened = None, False

    def ask(self) -> np.ndarray:
        if self.pending is None:
            self.pending = self._next()
        return np.array([self.pending])

    def tell(
        self,
        f: float,
        c: np.ndarray,
        feasible: bool = False,
        screened: bool = False,
        inside: bool = False,
    ) -> None:
        """``feasible``: kept inside every limit; ``screened``: refused by the screen, not run;
        ``inside``: run, no limit event, and the mean of its cycles inside every limit (not
        necessarily by the allowance)."""
        u, self.pending = self.pending, None
        if u is None:
            raise RuntimeError("tell() without ask()")
        if not feasible and inside and not screened and self.confirms < CONFIRM_REPEATS:
            self.pending, self.confirms = u, self.confirms + 1
            return
        self.confirms = 0
        if feasible and (self.lo is None or u > self.lo):
            self.lo = u
        elif not feasible and (self.hi is None or u < self.hi or (u == self.hi and not screened)):
            self.hi, self.hi_screened = u, screened
        if self.hi is not None and self.lo is not None and self.hi <= self.lo:
            self.hi, self.hi_screened = None, False  # noise: a factor below the kept one failed
        if self.hi is not None:
            self.widths.append(self.hi - (self.lower if self.lo is None else self.lo))

    def close(self) -> None:
        return None
