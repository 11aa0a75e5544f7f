"""Identification of the steady-state thermal model from stabilised-temperature runs (report §2.2).

A :class:`ThermalDataset` holds K runs: per run the cycle's mean squared joint torques I (K, n) in
(N·m)², mean squared joint velocities V (K, n) in (rad/s)², the ambient t_amb (K,) °C, the measured
stabilised temperatures of the m representative points (K, m) °C and the run's duration (K,) s.
For point i, whose actuator sits in casing c(i), the fit is eq. (1) restricted to that casing,

    T_i − T_amb = Σ_{j∈c(i)} A_ij I_j + Σ_{j∈c(i)} B_ij V_j + γ_i,    A, B, γ ≥ 0,

a bounded least squares per point (five unknowns for a pair), with OLS standard errors and Student-t
95 % intervals. The prediction error is cross-validated: each run is predicted by a fit without it.
The CSV/JSON formats are documented in ``docs/thermal.md``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import scipy.optimize
import scipy.stats

from ..errors import ThermoptError
from .model import RX90_CASINGS, ThermalModel, casing_mask, now_iso
from .uncertainty import PredictionUncertainty

__all__ = [
    "DATASET_SCHEMA",
    "IdentificationError",
    "IdentificationReport",
    "ParameterEstimate",
    "PointFit",
    "ThermalDataset",
    "fit_point",
    "identify",
    "prediction_uncertainty",
]

DATASET_SCHEMA = "thermopt.thermal_dataset/1"


class IdentificationError(ThermoptError, ValueError):
    """Bad identification data or an unidentifiable design; the message names the problem."""


# ----- dataset -----------------------------------------------------------------------------------------
def _describe_bad(x: float) -> str:
    return "NaN" if math.isnan(x) else "infinite"


def _check_finite_and_signs(run: np.ndarray, arr: dict[str, np.ndarray]) -> None:
    """Refuse the first run (in order) with a non-finite value, a duration <= 0 or a negative mean square."""
    columns = [
        ("t_amb_c", arr["t_amb_c"][:, None], False),
        ("duration_s", arr["duration_s"][:, None], False),
        ("I", arr["mean_sq_torque"], True),
        ("V", arr["mean_sq_velocity"], True),
        ("T", arr["t_meas_c"], False),
    ]
    bad_rows = np.zeros(run.size, bool)
    for _, a, mean_square in columns:
        bad_rows |= ~np.isfinite(a).all(axis=1) | ((a < 0).any(axis=1) if mean_square else False)
    bad_rows |= arr["duration_s"] <= 0
    if not bad_rows.any():
        return
    r = int(np.argmax(bad_rows))
    for name, a, mean_square in columns:
        for j, x in enumerate(a[r]):
            col = name if a.shape[1] == 1 and name in ("t_amb_c", "duration_s") else f"{name}_{j + 1}"
            if not np.isfinite(x):
                raise IdentificationError(f"run {run[r]}: {col} is {_describe_bad(x)}")
            if name == "duration_s" and x <= 0:
                raise IdentificationError(f"run {run[r]}: duration must be > 0, got {x:g}")
            if mean_square and x < 0:
                raise IdentificationError(f"run {run[r]}: {col} must be >= 0 (a mean square), got {x:g}")


@dataclass(frozen=True)
class ThermalDataset:
    """K identification runs (shapes and units in the module docstring); ``run`` labels (K,) ints."""

    mean_sq_torque: np.ndarray
    mean_sq_velocity: np.ndarray
    t_amb_c: np.ndarray
    t_meas_c: np.ndarray
    duration_s: np.ndarray
    run: np.ndarray | None = None
    point_names: tuple[str, ...] = ()
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        arr = {
            k: np.asarray(getattr(self, k), dtype=float)
            for k in ("mean_sq_torque", "mean_sq_velocity", "t_amb_c", "t_meas_c", "duration_s")
        }
        i2, v2, tm = arr["mean_sq_torque"], arr["mean_sq_velocity"], arr["t_meas_c"]
        if i2.ndim != 2 or i2.shape[0] == 0 or i2.shape[1] == 0:
            raise IdentificationError(f"shapes: mean_sq_torque must be (K runs, n joints), got {i2.shape}")
        k, n = i2.shape
        if v2.shape != (k, n):
            raise IdentificationError(f"shapes: mean_sq_velocity is {v2.shape}, expected {(k, n)} like I")
        if tm.ndim != 2 or tm.shape[0] != k or tm.shape[1] == 0:
            raise IdentificationError(f"shapes: t_meas_c is {tm.shape}, expected ({k}, m points)")
        for name in ("t_amb_c", "duration_s"):
            if arr[name].shape != (k,):
                raise IdentificationError(f"shapes: {name} is {arr[name].shape}, expected ({k},) one per run")
        run = np.arange(1, k + 1) if self.run is None else np.asarray(self.run)
        if run.shape != (k,):
            raise IdentificationError(f"shapes: run is {run.shape}, expected ({k},) one label per run")
        if not np.all(np.isfinite(run.astype(float))) or np.any(
            run.astype(float) != np.round(run.astype(float))
        ):
            raise IdentificationError("run: labels must be integers")
        run = run.astype(int)
        uniq, counts = np.unique(run, return_counts=True)
        if np.any(counts > 1):
            raise IdentificationError(f"run: labels must be unique, run {uniq[counts > 1][0]} appears twice")
        _check_finite_and_signs(run, arr)
        names = tuple(self.point_names) or tuple(f"point_{i + 1}" for i in range(tm.shape[1]))
        if len(names) != tm.shape[1]:
            raise IdentificationError(f"shapes: {len(names)} point_names for {tm.shape[1]} points")
        for key, value in arr.items():
            object.__setattr__(self, key, value)
        object.__setattr__(self, "run", run)
        object.__setattr__(self, "point_names", names)

    # ----- shape ------------------------------------------------------------------------------------------
    @property
    def n_runs(self) -> int:
        return self.mean_sq_torque.shape[0]

    @property
    def n_joints(self) -> int:
        return self.mean_sq_torque.shape[1]

    @property
    def n_points(self) -> int:
        return self.t_meas_c.shape[1]

    @property
    def rise(self) -> np.ndarray:
        """Measured rise T_meas − T_amb (K), (K, m): the target of the fit."""
        return self.t_meas_c - self.t_amb_c[:, None]

    def subset(self, index: np.ndarray | Sequence[int]) -> ThermalDataset:
        """The runs at positions ``index`` (not labels)."""
        idx = np.asarray(index, dtype=int)
        return replace(
            self,
            mean_sq_torque=self.mean_sq_torque[idx],
            mean_sq_velocity=self.mean_sq_velocity[idx],
            t_amb_c=self.t_amb_c[idx],
            t_meas_c=self.t_meas_c[idx],
            duration_s=self.duration_s[idx],
            run=self.run[idx],
        )

    def with_sensor_noise(self, sigma_k: float, rng: np.random.Generator) -> ThermalDataset:
        """The same runs with independent Gaussian sensor noise of ``sigma_k`` K added to every T."""
        if not (np.isfinite(sigma_k) and sigma_k >= 0):
            raise IdentificationError(f"sensor noise: sigma must be >= 0 K, got {sigma_k}")
        noisy = (
            self.t_meas_c + rng.normal(0.0, sigma_k, self.t_meas_c.shape) if sigma_k > 0 else self.t_meas_c
        )
        return replace(self, t_meas_c=noisy, metadata=self.metadata | {"sensor_noise_k": sigma_k})

    # ----- CSV / JSON -------------------------------------------------------------------------------------
    def columns(self) -> list[str]:
        """The CSV header: run, duration_s, t_amb_c, I_1..I_n, V_1..V_n, T_1..T_m."""
        n, m = self.n_joints, self.n_points
        return (
            ["run", "duration_s", "t_amb_c"]
            + [f"I_{j + 1}" for j in range(n)]
            + [f"V_{j + 1}" for j in range(n)]
            + [f"T_{i + 1}" for i in range(m)]
        )

    def to_csv(self) -> str:
        """CSV text (``#`` comment lines carry the schema and point names), floats written exactly."""
        buf = io.StringIO()
        buf.write(f"# {DATASET_SCHEMA}\n")
        buf.write("# points: " + ", ".join(self.point_names) + "\n")
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.columns())
        for r in range(self.n_runs):
            row = [str(self.run[r]), repr(float(self.duration_s[r])), repr(float(self.t_amb_c[r]))]
            row += [repr(float(x)) for x in self.mean_sq_torque[r]]
            row += [repr(float(x)) for x in self.mean_sq_velocity[r]]
            row += [repr(float(x)) for x in self.t_meas_c[r]]
            w.writerow(row)
        return buf.getvalue()

    @classmethod
    def from_csv(cls, text: str) -> ThermalDataset:
        """Read :meth:`to_csv` text; columns may come in any order, ``#`` lines are comments."""
        lines = text.splitlines()
        names: tuple[str, ...] = ()
        for line in lines:
            if line.startswith("# points:"):
                names = tuple(s.strip() for s in line[len("# points:") :].split(",") if s.strip())
        body = [ln for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
        if not body:
            raise IdentificationError("csv: no header row")
        rows = list(csv.reader(body))
        header = [h.strip() for h in rows[0]]
        n = _count_columns(header, "I")
        m = _count_columns(header, "T")
        need = ["run", "duration_s", "t_amb_c"] + [f"V_{j + 1}" for j in range(n)]
        for col in need:
            if col not in header:
                raise IdentificationError(f"csv columns: missing {col}")
        if n == 0 or m == 0:
            raise IdentificationError("csv columns: need I_1..I_n and T_1..T_m columns")
        pos = {h: i for i, h in enumerate(header)}
        data = rows[1:]
        if not data:
            raise IdentificationError("need at least one run, the csv has only a header")

        def cell(r: int, col: str) -> float:
            row = data[r]
            if len(row) != len(header):
                raise IdentificationError(f"csv line {r + 2}: {len(row)} cells for {len(header)} columns")
            s = row[pos[col]].strip()
            label = row[pos["run"]].strip() or str(r + 1)
            if s == "":
                raise IdentificationError(f"run {label}: {col} is empty")
            try:
                return float(s)
            except ValueError:
                raise IdentificationError(f"run {label}: {col} is not a number ({s!r})") from None

        k = len(data)
        get = lambda cols: np.array([[cell(r, c) for c in cols] for r in range(k)])  # noqa: E731
        return cls(
            mean_sq_torque=get([f"I_{j + 1}" for j in range(n)]),
            mean_sq_velocity=get([f"V_{j + 1}" for j in range(n)]),
            t_amb_c=get(["t_amb_c"])[:, 0],
            t_meas_c=get([f"T_{i + 1}" for i in range(m)]),
            duration_s=get(["duration_s"])[:, 0],
            run=get(["run"])[:, 0],
            point_names=names if len(names) == m else (),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict: schema, point_names, metadata and one object per run."""
        return {
            "schema": DATASET_SCHEMA,
            "point_names": list(self.point_names),
            "metadata": self.metadata,
            "units": {
                "I": "(N·m)^2",
                "V": "(rad/s)^2",
                "T": "°C",
                "t_amb_c": "°C",
                "duration_s": "s",
            },
            "runs": [
                {
                    "run": int(self.run[r]),
                    "duration_s": float(self.duration_s[r]),
                    "t_amb_c": float(self.t_amb_c[r]),
                    "I": self.mean_sq_torque[r].tolist(),
                    "V": self.mean_sq_velocity[r].tolist(),
                    "T": self.t_meas_c[r].tolist(),
                }
                for r in range(self.n_runs)
            ],
        }

    @classmethod
    def from_dict(cls, d: Any) -> ThermalDataset:
        """Read :meth:`to_dict` output; names the missing or malformed field."""
        if not isinstance(d, dict):
            raise IdentificationError("dataset: expected a JSON object")
        if d.get("schema", DATASET_SCHEMA) != DATASET_SCHEMA:
            raise IdentificationError(f"schema: expected {DATASET_SCHEMA!r}, got {d.get('schema')!r}")
        runs = d.get("runs")
        if not isinstance(runs, list) or not runs:
            raise IdentificationError("runs: expected a non-empty list of run objects")
        cols: dict[str, list[Any]] = {k: [] for k in ("run", "duration_s", "t_amb_c", "I", "V", "T")}
        for r, item in enumerate(runs):
            if not isinstance(item, dict):
                raise IdentificationError(f"runs[{r}]: expected an object")
            for key in cols:
                if key not in item:
                    if key == "run":
                        cols[key].append(r + 1)
                        continue
                    raise IdentificationError(f"run {item.get('run', r + 1)}: {key} missing")
                cols[key].append(item[key])
        try:
            arrays = {k: np.array(v, dtype=float) for k, v in cols.items()}
        except (TypeError, ValueError) as exc:
            lengths = {k: sorted({len(x) for x in v}) for k, v in cols.items() if k in ("I", "V", "T")}
            raise IdentificationError(
                f"shapes: runs have differing I/V/T lengths {lengths} ({exc})"
            ) from None
        return cls(
            mean_sq_torque=arrays["I"],
            mean_sq_velocity=arrays["V"],
            t_amb_c=arrays["t_amb_c"],
            t_meas_c=arrays["T"],
            duration_s=arrays["duration_s"],
            run=arrays["run"],
            point_names=tuple(d.get("point_names", ())),
            metadata=dict(d.get("metadata", {})),
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> ThermalDataset:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise IdentificationError(f"dataset: not valid JSON ({exc})") from exc
        except RecursionError:
            raise IdentificationError("dataset: JSON nested too deeply to be a dataset") from None
        return cls.from_dict(data)

    def write(self, path: str | Path) -> Path:
        """Write as ``.csv`` or ``.json`` (by the file's extension)."""
        path = Path(path)
        text = self.to_csv() if path.suffix.lower() == ".csv" else self.to_json()
        if path.suffix.lower() not in (".csv", ".json"):
            raise IdentificationError(f"{path}: use a .csv or .json file name")
        path.write_text(text)
        return path

    @classmethod
    def read(cls, path: str | Path) -> ThermalDataset:
        """Read a ``.csv`` or ``.json`` dataset file."""
        path = Path(path)
        if not path.is_file():
            raise IdentificationError(f"data: {path} is not a file")
        text = path.read_text()
        if path.suffix.lower() == ".csv":
            return cls.from_csv(text)
        if path.suffix.lower() == ".json":
            return cls.from_json(text)
        raise IdentificationError(f"data: {path} must end in .csv or .json")


def _count_columns(header: list[str], prefix: str) -> int:
    """Number of consecutive ``prefix_1..prefix_n`` columns; refuses gaps."""
    found = sorted(int(h[2:]) for h in header if h.startswith(prefix + "_") and h[2:].isdigit())
    if found != list(range(1, len(found) + 1)):
        missing = sorted(set(range(1, (max(found) if found else 0) + 1)) - set(found))
        raise IdentificationError(f"csv columns: missing {prefix}_{missing[0]}")
    return len(found)


# ----- least squares -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class PointFit:
    """Bounded least squares of one point: θ (p,), covariance (p, p), residuals (K,), RSS, dof, R²."""

    theta: np.ndarray
    cov: np.ndarray
    residuals: np.ndarray
    rss: float
    dof: int
    r2: float
    at_bound: np.ndarray


def fit_point(
    x: np.ndarray, y: np.ndarray, nonnegative: bool = True, names: Sequence[str] | None = None
) -> PointFit:
    """θ = argmin ‖Xθ − y‖², θ ≥ 0 if ``nonnegative``; covariance σ²(XᵀX)⁻¹, σ² = RSS/(K − p).

    ``x`` (K, p), ``y`` (K,); ``names`` label the columns in messages. Columns are scaled to unit norm
    first: I ~ 10⁴ (N·m)² and V ~ 1 (rad/s)² differ by orders of magnitude. At an active bound the OLS
    covariance is the usual approximation.
    """
    k, p = x.shape
    names = list(names) if names is not None else [f"regressor {c + 1}" for c in range(p)]
    norms = np.linalg.norm(x, axis=0)
    if np.any(norms == 0):
        raise IdentificationError(f"design: {names[int(np.argmin(norms))]} is zero in every run")
    z = x / norms
    if np.linalg.matrix_rank(z) < p:
        raise IdentificationError(
            f"design: the {p} regressors are linearly dependent (rank {np.linalg.matrix_rank(z)}); "
            "the runs must vary every I_j and V_j independently"
        )
    if nonnegative:
        w, _ = scipy.optimize.nnls(z, y)
    else:
        w = np.linalg.lstsq(z, y, rcond=None)[0]
    theta = w / norms
    resid = y - x @ theta
    rss = float(resid @ resid)
    dof = k - p
    zinv = np.linalg.inv(z.T @ z)
    sigma2 = rss / dof if dof > 0 else math.nan
    cov = sigma2 * zinv / np.outer(norms, norms)
    tss = float(((y - y.mean()) ** 2).sum())
    r2 = 1.0 - rss / tss if tss > 0 else math.nan
    return PointFit(theta, cov, resid, rss, dof, r2, (w == 0) if nonnegative else np.zeros(p, bool))


def _design(i2: np.ndarray, v2: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Regressors [I_j (j in casing), V_j (j in casing), 1] of eq. (1) for one point, (K, 2c + 1)."""
    return np.hstack([i2[:, joints], v2[:, joints], np.ones((i2.shape[0], 1))])


def _fit_all(
    ds: ThermalDataset, mask: np.ndarray, nonnegative: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[PointFit]]:
    """A, B (m, n), γ (m,) and the per-point fits."""
    m, n = mask.shape
    A, B, g = np.zeros((m, n)), np.zeros((m, n)), np.zeros(m)
    fits = []
    for i in range(m):
        joints = np.flatnonzero(mask[i])
        names = [f"I_{j + 1}" for j in joints] + [f"V_{j + 1}" for j in joints] + ["the constant"]
        x = _design(ds.mean_sq_torque, ds.mean_sq_velocity, joints)
        try:
            fit = fit_point(x, ds.rise[:, i], nonnegative, names)
        except IdentificationError as exc:
            raise IdentificationError(f"{ds.point_names[i]}: {exc}") from None
        c = joints.size
        A[i, joints], B[i, joints], g[i] = fit.theta[:c], fit.theta[c : 2 * c], fit.theta[-1]
        fits.append(fit)
    return A, B, g, fits


@dataclass(frozen=True)
class ParameterEstimate:
    """One coefficient array (A, B (m, n) or γ (m,)) with standard errors and 95 % intervals.

    Entries outside the casing structure are exactly 0 with ``estimated`` False; ``at_bound`` marks
    estimates held at 0 by the non-negativity constraint.
    """

    value: np.ndarray
    stderr: np.ndarray
    ci95_low: np.ndarray
    ci95_high: np.ndarray
    estimated: np.ndarray
    at_bound: np.ndarray
    unit: str

    def covers(self, truth: np.ndarray) -> np.ndarray:
        """Boolean array: the interval contains ``truth`` (masked-out entries: truth must be 0)."""
        return (self.ci95_low <= truth) & (truth <= self.ci95_high)

    def to_dict(self) -> dict[str, Any]:
        return {
            "unit": self.unit,
            "value": _jsonable(self.value),
            "stderr": _jsonable(self.stderr),
            "ci95": [_jsonable(self.ci95_low), _jsonable(self.ci95_high)],
            "estimated": self.estimated.tolist(),
            "at_bound": self.at_bound.tolist(),
        }


def _jsonable(a: np.ndarray) -> Any:
    """Nested lists with NaN as None (JSON has no NaN)."""
    return [_jsonable(x) for x in a] if np.ndim(a) else (None if not np.isfinite(a) else float(a))


@dataclass(frozen=True)
class IdentificationReport:
    """Everything report §2.2 asks of an identification (shapes: K runs, m points, n joints).

    ``heldout_error`` (K, m) K is the cross-validated prediction error of the rise ΔT of every run,
    ``heldout_rel_error`` the same relative to the measured rise; ``fit_residuals`` (K, m) K are
    in-sample. ``mean_rel_error``/``max_rel_error`` pool the held-out relative errors of every run and
    point. Together with I and V they are the data of the report's Figure 1.
    """

    model: ThermalModel
    A: ParameterEstimate
    B: ParameterEstimate
    gamma: ParameterEstimate
    r2: np.ndarray
    sigma_k: np.ndarray
    dof: int
    dataset: ThermalDataset
    fit_residuals: np.ndarray
    heldout_error: np.ndarray | None
    heldout_rel_error: np.ndarray | None
    heldout_method: str

    @property
    def n_runs(self) -> int:
        return self.dataset.n_runs

    @property
    def mean_rel_error(self) -> float | None:
        return None if self.heldout_rel_error is None else float(np.mean(np.abs(self.heldout_rel_error)))

    @property
    def max_rel_error(self) -> float | None:
        return None if self.heldout_rel_error is None else float(np.max(np.abs(self.heldout_rel_error)))

    def band_near_limit(self, confidence: float = 0.95) -> dict[str, Any] | None:
        """The prediction band per point at its typical near-limit load: the run whose predicted temperature
        at that point is nearest T_max (°C, the run's ambient). None without a band."""
        model, ds = self.model, self.dataset
        if not model.has_uncertainty:
            return None
        pred = ds.t_amb_c[:, None] + model.rise(ds.mean_sq_torque, ds.mean_sq_velocity)
        runs = np.argmin(np.abs(pred - model.t_max_c), axis=0)
        i2, v2 = ds.mean_sq_torque[runs], ds.mean_sq_velocity[runs]
        idx = np.arange(model.n_points)
        std = model.rise_std(i2, v2)[idx, idx]
        k = model.quantile_factor(confidence)
        u = model.uncertainty
        assert u is not None
        return {
            "confidence": confidence,
            "one_sided_factor": k.tolist(),
            "run": ds.run[runs].tolist(),
            "t_amb_c": ds.t_amb_c[runs].tolist(),
            "predicted_c": pred[runs, idx].tolist(),
            "sigma_k": std.tolist(),
            "upper_c": (pred[runs, idx] + k * std).tolist(),
            "model_error_k": u.model_error_k(pred[runs, idx] - ds.t_amb_c[runs]).tolist(),
            "residual_sigma_k": u.sigma_residual_k.tolist(),
            "sensor_sigma_k": u.sigma_sensor_k,
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary: parameters with ci95, r2, held-out errors, residuals per run, the band."""
        ds = self.dataset
        rel = self.heldout_rel_error
        return {
            "prediction_band_near_limit": self.band_near_limit(),
            "runs": ds.n_runs,
            "points": list(ds.point_names),
            "parameters": {"A": self.A.to_dict(), "B": self.B.to_dict(), "gamma": self.gamma.to_dict()},
            "r2": _jsonable(self.r2),
            "sigma_k": _jsonable(self.sigma_k),
            "dof": self.dof,
            "heldout": self.heldout_method,
            "target": "rise T_meas − T_amb (K)",
            "mean_rel_error": self.mean_rel_error,
            "max_rel_error": self.max_rel_error,
            "mean_rel_error_per_point": None if rel is None else np.mean(np.abs(rel), axis=0).tolist(),
            "residuals": {
                "run": ds.run.tolist(),
                "I": ds.mean_sq_torque.tolist(),
                "V": ds.mean_sq_velocity.tolist(),
                "measured_rise_k": ds.rise.tolist(),
                "fit_residual_k": self.fit_residuals.tolist(),
                "heldout_error_k": None if self.heldout_error is None else self.heldout_error.tolist(),
                "heldout_rel_error": None if rel is None else rel.tolist(),
            },
            "model": self.model.to_dict(),
        }


def relative_model_error(
    fitted: np.ndarray, resid: np.ndarray, sigma_sensor_k: float, dof: int
) -> tuple[float, float]:
    """(s₀, ρ) of s(x)² = s₀² + ρ²·ΔT̂(x)² (uncertainty.py): non-negative least squares of E[r_k²] =
    σ_s² + s₀² + ρ²ΔT̂_k² over the runs, × K/dof (the residuals' lost degrees of freedom)."""
    x = np.column_stack([np.ones_like(fitted), fitted**2])
    scale = np.linalg.norm(x, axis=0)
    w, _ = scipy.optimize.nnls(x / scale, resid**2 * resid.size / dof)
    s0_2, rho2 = w / scale
    return math.sqrt(max(s0_2 - sigma_sensor_k**2, 0.0)), math.sqrt(rho2)


def prediction_uncertainty(
    fits: list[PointFit],
    mask: np.ndarray,
    sigma_sensor_k: float = 0.0,
    rises: np.ndarray | None = None,
) -> PredictionUncertainty | None:
    """The band's data: each point's θ covariance placed in the full [A_i·, B_i·, γ_i] layout (zeros outside
    its casing), residual σ and dof; with the measured ``rises`` (K, m) also the relative model error.
    None when a fit has no residual degree of freedom."""
    m, n = mask.shape
    if any(f.dof < 1 for f in fits):
        return None
    cov = np.zeros((m, 2 * n + 1, 2 * n + 1))
    for i, fit in enumerate(fits):
        joints = np.flatnonzero(mask[i])
        idx = np.concatenate([joints, n + joints, [2 * n]])
        cov[i][np.ix_(idx, idx)] = fit.cov
    sigma = np.array([math.sqrt(f.rss / f.dof) for f in fits])
    rel = base = None
    if rises is not None:
        pairs = np.array(
            [
                relative_model_error(rises[:, i] - f.residuals, f.residuals, sigma_sensor_k, f.dof)
                for i, f in enumerate(fits)
            ]
        )
        base, rel = pairs[:, 0], pairs[:, 1]
    return PredictionUncertainty(cov, sigma, np.array([f.dof for f in fits]), sigma_sensor_k, rel, base)


def _folds(k: int, p: int, n_folds: int, rng: np.random.Generator) -> list[np.ndarray] | None:
    """Seeded k-fold split whose training sets keep at least p runs; leave-one-out when folds > K."""
    if k <= p or n_folds < 2:
        return None
    n_folds = min(n_folds, k)
    while n_folds < k and k - math.ceil(k / n_folds) < p:
        n_folds += 1
    return np.array_split(rng.permutation(k), n_folds)


def _estimates(
    A: np.ndarray, B: np.ndarray, g: np.ndarray, fits: list[PointFit], mask: np.ndarray
) -> dict[str, ParameterEstimate]:
    """Standard errors and Student-t 95 % intervals (K − p dof) of A, B, γ from the per-point fits."""
    m, n = mask.shape
    se = {"A": np.zeros((m, n)), "B": np.zeros((m, n)), "gamma": np.zeros(m)}
    bound = {"A": np.zeros((m, n), bool), "B": np.zeros((m, n), bool), "gamma": np.zeros(m, bool)}
    half = {"A": np.zeros((m, n)), "B": np.zeros((m, n)), "gamma": np.zeros(m)}
    for i, fit in enumerate(fits):
        joints = np.flatnonzero(mask[i])
        c = joints.size
        s = np.sqrt(np.diag(fit.cov)) if fit.dof > 0 else np.full(fit.theta.size, math.nan)
        tq = scipy.stats.t.ppf(0.975, fit.dof) if fit.dof > 0 else math.nan
        for name, sl in (("A", slice(0, c)), ("B", slice(c, 2 * c))):
            se[name][i, joints], half[name][i, joints] = s[sl], tq * s[sl]
            bound[name][i, joints] = fit.at_bound[sl]
        se["gamma"][i], half["gamma"][i], bound["gamma"][i] = s[-1], tq * s[-1], fit.at_bound[-1]
    units = {"A": "K/(N·m)^2", "B": "K/(rad/s)^2", "gamma": "K"}
    values = {"A": A, "B": B, "gamma": g}
    estimated = {"A": mask, "B": mask, "gamma": np.ones(m, bool)}
    return {
        k: ParameterEstimate(
            values[k], se[k], values[k] - half[k], values[k] + half[k], estimated[k], bound[k], units[k]
        )
        for k in values
    }


def check_identifiable(
    dataset: ThermalDataset, casings: tuple[tuple[int, ...], ...] = RX90_CASINGS
) -> np.ndarray:
    """The casing mask (m, n) if ``dataset`` can be fitted (enough runs, positive rises), else
    :class:`IdentificationError` naming the reason; checked at import as well as before a fit."""
    mask = casing_mask(dataset.n_points, dataset.n_joints, casings)
    p_max = int(mask.sum(axis=1).max()) * 2 + 1
    if dataset.n_runs < p_max:
        raise IdentificationError(
            f"need at least {p_max} runs to fit {p_max} parameters per point, got {dataset.n_runs}"
        )
    if np.any(dataset.rise <= 0):
        r, i = np.argwhere(dataset.rise <= 0)[0]
        raise IdentificationError(
            f"run {dataset.run[r]}: T_{i + 1} = {dataset.t_meas_c[r, i]:g} °C is not above the ambient "
            f"{dataset.t_amb_c[r]:g} °C; a stabilised rise must be positive"
        )
    return mask


def identify(
    dataset: ThermalDataset,
    casings: tuple[tuple[int, ...], ...] = RX90_CASINGS,
    folds: int = 5,
    seed: int = 0,
    t_max_c: float | np.ndarray | None = None,
    t_amb_c: float = 25.0,
    provenance: dict[str, Any] | None = None,
    nonnegative: bool = True,
    sensor_noise_k: float | None = None,
    model_error: str = "relative",
) -> IdentificationReport:
    """Fit A, B, γ of eq. (1) per point with non-negativity, intervals and k-fold held-out errors.

    ``t_max_c``: the limit written into the model (default: the calibrated Rx90 limit of
    ``thermopt_core.thermal.defaults``); ``t_amb_c`` the model's nominal ambient. ``sensor_noise_k``: the
    σ (K) of the sensor that read the runs (default: the dataset's ``metadata["sensor_noise_k"]``, else 0),
    taken out of the residual σ in the model's prediction band (``thermopt_core/thermal/uncertainty.py``),
    whose model-error term is ``model_error`` "relative" (∝ the predicted rise) or "constant".
    """
    if model_error not in ("relative", "constant"):
        raise IdentificationError(f"model_error: expected 'relative' or 'constant', got {model_error!r}")
    if sensor_noise_k is None:
        sensor_noise_k = float(dataset.metadata.get("sensor_noise_k", 0.0) or 0.0)
    if not (math.isfinite(sensor_noise_k) and sensor_noise_k >= 0):
        raise IdentificationError(f"sensor_noise_k: must be a finite σ >= 0 K, got {sensor_noise_k}")
    mask = check_identifiable(dataset, casings)
    p_max = int(mask.sum(axis=1).max()) * 2 + 1
    A, B, g, fits = _fit_all(dataset, mask, nonnegative)
    params = _estimates(A, B, g, fits, mask)
    m = mask.shape[0]

    rng = np.random.default_rng(seed)
    split = _folds(dataset.n_runs, p_max, folds, rng)
    heldout = rel = None
    method = "none (too few runs)"
    if split is not None:
        heldout = np.zeros((dataset.n_runs, m))
        for test in split:
            train = np.setdiff1d(np.arange(dataset.n_runs), test)
            a_f, b_f, g_f, _ = _fit_all(dataset.subset(train), mask, nonnegative)
            pred = dataset.mean_sq_torque[test] @ a_f.T + dataset.mean_sq_velocity[test] @ b_f.T + g_f
            heldout[test] = pred - dataset.rise[test]
        rel = heldout / dataset.rise
        method = f"{len(split)}-fold cross-validation (seed {seed}): each run predicted by a fit without it"

    if t_max_c is None:
        from .defaults import T_MAX_C

        t_max_c = T_MAX_C
    prov = {
        "dataset": dataset.metadata.get("source", "measured"),
        "runs": dataset.n_runs,
        "date": now_iso(),
        "method": "per-point non-negative least squares of eq. (1) on the casing's joints",
    } | (provenance or {})
    model = ThermalModel(
        A,
        B,
        g,
        t_amb_c=t_amb_c,
        t_max_c=t_max_c,
        point_names=dataset.point_names,
        provenance=prov,
        uncertainty=prediction_uncertainty(
            fits, mask, sensor_noise_k, dataset.rise if model_error == "relative" else None
        ),
    )
    resid = np.column_stack([f.residuals for f in fits])
    return IdentificationReport(
        model=model,
        A=params["A"],
        B=params["B"],
        gamma=params["gamma"],
        r2=np.array([f.r2 for f in fits]),
        sigma_k=np.array([math.sqrt(f.rss / f.dof) if f.dof > 0 else math.nan for f in fits]),
        dof=min(f.dof for f in fits),
        dataset=dataset,
        fit_residuals=resid,
        heldout_error=heldout,
        heldout_rel_error=rel,
        heldout_method=method,
    )
