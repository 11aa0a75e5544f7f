"""``thermopt identify``: identify the thermal model (report §2.2) from simulated or measured runs."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..thermal.defaults import DEFAULT_SEED, T_AMB_C, T_MAX_C
from ..thermal.identification import IdentificationReport, ThermalDataset, identify
from . import UsageError
from ._output import print_json, seed_arg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "identify",
        help="identify A, B, γ of the thermal model from 6 h runs (simulated, or measured with --data)",
        description="Identify the steady-state thermal model T = T_amb + A·I + B·V + γ (report eq. 1) by "
        "per-point non-negative least squares, with 95 % intervals and cross-validated errors. "
        "Without --data, runs the simulated campaign on the simulated Rx90 (docs/thermal.md).",
    )
    p.add_argument("--runs", type=int, default=None, help="number of simulated runs (default 100)")
    p.add_argument(
        "--seed", type=seed_arg, default=DEFAULT_SEED, help=f"seed of the campaign (default {DEFAULT_SEED})"
    )
    p.add_argument("--data", metavar="FILE", help="identify measured runs from a .csv or .json file instead")
    p.add_argument(
        "--t-max",
        type=float,
        default=T_MAX_C,
        help=f"limit written into the model and aimed at by the simulated runs, °C ({T_MAX_C:g})",
    )
    p.add_argument("--save-data", metavar="FILE", help="also write the dataset used (.csv or .json)")
    p.add_argument("--save-model", metavar="FILE", help="also write the identified model (JSON)")
    p.add_argument(
        "--confidence",
        type=float,
        default=0.95,
        help="confidence of the prediction band shown, in [0, 1) (default 0.95; 0 = the point estimate)",
    )
    p.add_argument(
        "--sensor-noise",
        type=float,
        default=None,
        metavar="K",
        help="σ (K) of the sensor that read --data (taken out of the band's residual term; default: the "
        "file's metadata, else 0 = the whole residual counts); simulated runs know theirs",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _dataset(args: argparse.Namespace) -> ThermalDataset:
    if args.data is not None:
        if args.runs is not None:
            raise UsageError("--runs: not used with --data (the file's runs are identified)")
        return ThermalDataset.read(args.data)
    from ..thermal.experiments import ExperimentSettings, run_experiments

    runs = 100 if args.runs is None else args.runs
    if runs < 1:
        raise UsageError(f"--runs: must be >= 1, got {runs}")
    try:
        settings = ExperimentSettings(n_runs=runs, seed=args.seed, t_max_c=args.t_max)
    except ValueError as exc:
        raise UsageError(f"--t-max: {exc}") from None
    return run_experiments(settings).dataset


def run(args: argparse.Namespace) -> int:
    if not (np.isfinite(args.confidence) and 0 <= args.confidence < 1):
        raise UsageError(f"--confidence: must lie in [0, 1), got {args.confidence:g}")
    if args.sensor_noise is not None and not (np.isfinite(args.sensor_noise) and args.sensor_noise >= 0):
        raise UsageError(f"--sensor-noise: must be a σ >= 0 K, got {args.sensor_noise:g}")
    dataset = _dataset(args)
    report = identify(
        dataset, seed=args.seed, t_max_c=args.t_max, t_amb_c=T_AMB_C, sensor_noise_k=args.sensor_noise
    )
    if args.save_data:
        dataset.write(args.save_data)
    if args.save_model:
        Path(args.save_model).write_text(report.model.to_json() + "\n")
    if args.json:
        print_json(report.to_dict() | {"prediction_band_near_limit": report.band_near_limit(args.confidence)})
        return 0
    _print_human(report)
    _print_band(report, args.confidence)
    return 0


def _fmt(value: float, half: float) -> str:
    return f"{value:.4g} ± {half:.2g}" if np.isfinite(half) else f"{value:.4g}"


def _print_human(report: IdentificationReport) -> None:
    ds = report.dataset
    src = ds.metadata.get("source", "measured")
    print(f"{ds.n_runs} runs ({src}); fit of T − T_amb = A·I + B·V + γ per point, 95 % intervals (Student t)")
    print(f"{'point':<10}{'term':<7}{'estimate ± half-width of the 95 % interval':<44}{'R²':>8}")
    for i, name in enumerate(ds.point_names):
        first = True
        for label, est, unit in (("A", report.A, "K/(N·m)²"), ("B", report.B, "K/(rad/s)²")):
            for j in np.flatnonzero(est.estimated[i]):
                half = est.ci95_high[i, j] - est.value[i, j]
                flag = " (at bound 0)" if est.at_bound[i, j] else ""
                text = f"{_fmt(est.value[i, j], half)} {unit}{flag}"
                r2 = f"{report.r2[i]:.4f}" if first else ""
                print(f"{name if first else '':<10}{f'{label}_{i + 1}{j + 1}':<7}{text:<44}{r2:>8}")
                first = False
        g = report.gamma
        print(f"{'':<10}{f'γ_{i + 1}':<7}{_fmt(g.value[i], g.ci95_high[i] - g.value[i]) + ' K':<44}")
    if report.mean_rel_error is None:
        print("held-out error: not computed (too few runs)")
    else:
        print(
            f"held-out relative error of the rise: mean {100 * report.mean_rel_error:.2f} %, "
            f"max {100 * report.max_rel_error:.2f} % ({report.heldout_method})"
        )


def _print_band(report: IdentificationReport, confidence: float) -> None:
    """Per point: the band at its typical near-limit load (the run predicted nearest T_max)."""
    band = report.band_near_limit(confidence)
    if band is None:
        print("prediction band: none (no residual degrees of freedom)")
        return
    print(
        f"prediction band of the true stabilised temperature (docs/thermal.md §4), at each point's typical "
        f"near-limit load (the run predicted nearest T_max); one-sided {100 * confidence:g} % upper bound, "
        f"sensor σ {band['sensor_sigma_k']:g} K taken out:"
    )
    print(f"{'point':<10}{'run':>5}{'predicted':>11}{'σ':>8}{'upper':>9}{'model err':>11}{'resid σ':>9}")
    for i, name in enumerate(report.dataset.point_names):
        b = {key: band[key][i] for key in ("predicted_c", "sigma_k", "upper_c", "model_error_k")}
        print(
            f"{name:<10}{band['run'][i]:>5}{b['predicted_c']:>9.1f} °C{b['sigma_k']:>6.2f} K"
            f"{b['upper_c']:>7.1f} °C{b['model_error_k']:>9.2f} K{band['residual_sigma_k'][i]:>7.2f} K"
        )
