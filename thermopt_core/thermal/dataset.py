"""Measured identification campaigns: the runs' mean squares and stabilised temperatures (report §2.2).

:class:`ThermalDataset` validates a campaign (finite values, signs, shapes) and reads and writes it
as CSV or JSON; :mod:`.identification` fits the thermal model to it.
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

from .._json import DuplicateKeyError, strict_loads
from ..errors import ThermoptError
from .model import TEMPERATURE_RANGE_C

__all__ = ["DATASET_SCHEMA", "IdentificationError", "ThermalDataset"]

DATASET_SCHEMA = "thermopt.thermal_dataset/1"


class IdentificationError(ThermoptError, ValueError):
    """Bad identification data or an unidentifiable design; the message names the problem.

    ``path`` is the place in a JSON dataset the error is about (``runs[3].duration_s``), when it is
    one value; the message then starts with it.
    """

    def __init__(self, message: str = "", path: str | None = None) -> None:
        super().__init__(message)
        self.path = path


# ----- JSON values, read strictly -----------------------------------------------------------------------
def _kind(value: Any) -> str:
    """What a JSON value is, for a message: ``a string ('21600')``, ``a boolean (true)``, ``null``."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, str):
        return f"a string ({value[:40]!r})"
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, int | float):
        return f"a number ({value:g})" if isinstance(value, float) else f"a number ({str(value)[:40]})"
    return type(value).__name__


def _number(value: Any, path: str) -> float:
    """A JSON number as a finite float; a string, a boolean, null or a non-finite is refused by ``path``.

    ``"21600"`` is not 21600 and ``true`` is not 1: a file that writes numbers as strings has lost
    track of its columns somewhere, and reading it anyway would hide that.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise IdentificationError(f"{path}: expected a number, got {_kind(value)}", path)
    try:
        x = float(value)
    except OverflowError:  # an integer of more than ~308 digits
        raise IdentificationError(
            f"{path}: an integer of {len(str(abs(value)))} digits is too large for a number", path
        ) from None
    if not math.isfinite(x):  # json.loads reads NaN, Infinity and -Infinity
        raise IdentificationError(f"{path}: expected a finite number, got {_describe_bad(x)}", path)
    return x


def _numbers(value: Any, path: str) -> list[float]:
    """A JSON list of numbers (each as :func:`_number`)."""
    if not isinstance(value, list):
        raise IdentificationError(f"{path}: expected a list of numbers, got {_kind(value)}", path)
    return [_number(x, f"{path}[{j}]") for j, x in enumerate(value)]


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
        # Temperatures a factory's motors and air can have (a 5000 °C reading is a sensor fault or
        # a unit slip: an identification from it is no model; review 16).
        lo, hi = TEMPERATURE_RANGE_C
        for name, a in (("t_amb_c", arr["t_amb_c"][:, None]), ("T", arr["t_meas_c"])):
            out = np.argwhere((a <= lo) | (a >= hi))
            if out.size:
                r, j = (int(v) for v in out[0])
                col = name if name == "t_amb_c" else f"T_{j + 1}"
                raise IdentificationError(
                    f"run {run[r]}: {col} is {a[r, j]:g} °C, outside ({lo:g}, {hi:g}) °C (a sensor fault?)"
                )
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
    # Optional: mean |q̇_j| (K, n) rad/s of each run's cycle, what the Coulomb and iron losses follow; eq. 1
    # does not use it, the band's discrepancy term does (discrepancy.py). CSV columns W_1..W_n, JSON "W".
    mean_abs_velocity: np.ndarray | None = None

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
        if self.mean_abs_velocity is not None:
            w = np.asarray(self.mean_abs_velocity, dtype=float)
            if w.shape != (k, n):
                raise IdentificationError(f"shapes: mean_abs_velocity is {w.shape}, expected {(k, n)} like I")
            bad = ~np.isfinite(w) | (w < 0)
            if bad.any():
                r, j = np.argwhere(bad)[0]
                raise IdentificationError(
                    f"run {run[r]}: W_{j + 1} must be a finite mean |q̇| >= 0, got {w[r, j]:g}"
                )
            object.__setattr__(self, "mean_abs_velocity", w)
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
            mean_abs_velocity=None if self.mean_abs_velocity is None else self.mean_abs_velocity[idx],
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
            + ([f"W_{j + 1}" for j in range(n)] if self.mean_abs_velocity is not None else [])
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
            if self.mean_abs_velocity is not None:
                row += [repr(float(x)) for x in self.mean_abs_velocity[r]]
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
        n_w = _count_columns(header, "W")
        if n_w not in (0, n):
            raise IdentificationError(f"csv columns: {n_w} W_j columns for {n} joints (give all or none)")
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
            mean_abs_velocity=get([f"W_{j + 1}" for j in range(n)]) if n_w else None,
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
                "W": "rad/s",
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
                | ({} if self.mean_abs_velocity is None else {"W": self.mean_abs_velocity[r].tolist()})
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
        scalars, vectors = ("run", "duration_s", "t_amb_c"), ("I", "V", "T")
        cols: dict[str, list[Any]] = {k: [] for k in scalars + vectors}
        for r, item in enumerate(runs):
            if not isinstance(item, dict):
                raise IdentificationError(f"runs[{r}]: expected an object, got {_kind(item)}", f"runs[{r}]")
            for key in cols:
                if key not in item:
                    if key == "run":
                        cols[key].append(float(r + 1))
                        continue
                    raise IdentificationError(f"run {item.get('run', r + 1)}: {key} missing")
                where = f"runs[{r}].{key}"
                cols[key].append(_number(item[key], where) if key in scalars else _numbers(item[key], where))
        has_w = [isinstance(item, dict) and "W" in item for item in runs]
        if any(has_w) and not all(has_w):
            first = has_w.index(False) + 1
            raise IdentificationError(f"run {first}: W missing (give W in every run or none)")
        w_rows = [_numbers(item["W"], f"runs[{r}].W") for r, item in enumerate(runs)] if all(has_w) else None
        try:
            arrays = {k: np.array(v, dtype=float) for k, v in cols.items()}
            w_arr = None if w_rows is None else np.array(w_rows, dtype=float)
        except ValueError as exc:  # rows of differing lengths
            lengths = {k: sorted({len(x) for x in v}) for k, v in cols.items() if k in vectors}
            raise IdentificationError(
                f"shapes: runs have differing I/V/T lengths {lengths} ({exc})"
            ) from None
        names = d.get("point_names", [])
        if not isinstance(names, list):
            raise IdentificationError(
                f"point_names: expected a list of strings, got {_kind(names)}", "point_names"
            )
        for i, name in enumerate(names):
            if not isinstance(name, str):
                where = f"point_names[{i}]"
                raise IdentificationError(f"{where}: expected a string, got {_kind(name)}", where)
        metadata = d.get("metadata", {})
        if not isinstance(metadata, dict):
            raise IdentificationError(f"metadata: expected an object, got {_kind(metadata)}", "metadata")
        return cls(
            mean_sq_torque=arrays["I"],
            mean_sq_velocity=arrays["V"],
            t_amb_c=arrays["t_amb_c"],
            t_meas_c=arrays["T"],
            duration_s=arrays["duration_s"],
            run=arrays["run"],
            point_names=tuple(names),
            metadata=dict(metadata),
            mean_abs_velocity=w_arr,
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> ThermalDataset:
        try:
            data = strict_loads(text)
        except DuplicateKeyError as exc:
            raise IdentificationError(f"{exc.path}: {exc}", exc.path) from None
        except json.JSONDecodeError as exc:
            raise IdentificationError(f"dataset: not valid JSON ({exc})") from exc
        except RecursionError:
            raise IdentificationError("dataset: JSON nested too deeply to be a dataset") from None
        except ValueError as exc:  # Python's limit on the digits of an integer
            raise IdentificationError(f"dataset: {exc}") from None
        try:
            return cls.from_dict(data)
        except IdentificationError:
            raise
        except (OverflowError, TypeError, ValueError) as exc:  # a value no float can hold, a string
            raise IdentificationError(f"dataset: a value is not a number ({exc})") from None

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
