"""The shipped transient model of the default Rx90 plant: the default campaign's runs (seed 2006, 100 runs of
6 h) read every 60 s by the campaign's sensor (σ 0.3 K), two modes per point (docs/thermal-transient.md).
Regenerate ``data/rx90_default_transient.json`` with

    .venv/bin/python -m thermopt_core.thermal.transient_defaults --write
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path

import numpy as np

from ..robot import simulated_hardware_rx90
from .defaults import DEFAULT_SEED, default_plant, default_thermal_model
from .experiments import ExperimentSettings, run_experiments
from .model import now_iso
from .transient import TransientModel
from .transient_identification import identify_transient, run_sources, simulate_traces

__all__ = ["DEFAULT_TRANSIENT_PATH", "N_MODES", "default_transient_model", "identify_default_transient"]

DEFAULT_TRANSIENT_PATH = Path(__file__).with_name("data") / "rx90_default_transient.json"
N_MODES = 2


def identify_default_transient(n_runs: int = 100, seed: int = DEFAULT_SEED, n_modes: int = N_MODES):
    """The default campaign's traces and the transient model fitted on them: (model, fits, traces, result)."""
    robot = simulated_hardware_rx90()
    plant = default_plant(robot)
    result = run_experiments(ExperimentSettings(n_runs=n_runs, seed=seed), plant=plant, robot=robot)
    traces = simulate_traces(result, plant, sample_s=60.0, seed=seed)
    provenance = {
        "dataset": f"simulated, seed {seed}: {n_runs} runs × 6 h, read every 60 s, σ = {traces.noise_k:g} K",
        "plant": "thermopt_core.thermal.defaults.default_plant (all non-linearities on)",
        "date": now_iso(),
        "n_modes": n_modes,
    }
    # The mode shares depend on the cycle's heat sources as the shipped steady-state model splits them.
    sources = run_sources(default_thermal_model(), result)
    model, fits = identify_transient(traces, n_modes, provenance, sources)
    return model, fits, traces, result


@functools.lru_cache(maxsize=1)
def _shipped() -> str:
    return DEFAULT_TRANSIENT_PATH.read_text()


def default_transient_model() -> TransientModel:
    """The shipped transient model (``data/rx90_default_transient.json``)."""
    return TransientModel.from_dict(json.loads(_shipped()))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m thermopt_core.thermal.transient_defaults")
    parser.add_argument("--write", action="store_true", help=f"regenerate {DEFAULT_TRANSIENT_PATH.name}")
    args = parser.parse_args(argv)
    model, fits, *_ = identify_default_transient()
    if args.write:
        DEFAULT_TRANSIENT_PATH.write_text(model.to_json() + "\n")
        print(f"wrote {DEFAULT_TRANSIENT_PATH}")
    print("tau (h):", np.round(model.tau_s / 3600, 3).tolist())
    print("weights:", np.round(model.weights, 3).tolist())
    print("rms (K):", np.round(model.rms_k, 3).tolist())
    return 0


if __name__ == "__main__":
    sys.exit(main())
