"""``thermopt robot``: the robot model in use, its limits and actuator data."""

from __future__ import annotations

import argparse

import numpy as np

from ..robot import DEFAULT_URDF, Payload, RobotModel
from ._output import print_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("robot", help="show the robot model (joints, limits, friction, payload)")
    p.add_argument("--urdf", default=str(DEFAULT_URDF), help="URDF file (default: the shipped Rx90B)")
    p.add_argument("--payload-kg", type=float, default=0.0, help="point payload 0.05 m beyond the flange")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..cell.task import MAX_PART_KG
    from . import UsageError

    if not 0.0 <= args.payload_kg <= MAX_PART_KG:  # (NaN fails both)
        raise UsageError(
            f"--payload-kg: between 0 and {MAX_PART_KG:g} kg (a task's heaviest part), got {args.payload_kg}"
        )
    robot = RobotModel.load(args.urdf, Payload.point_mass(args.payload_kg))
    info = {
        "urdf": str(robot.urdf_path),
        "joints": list(robot.joint_names),
        "lower_rad": robot.lower,
        "upper_rad": robot.upper,
        "velocity_limit_rad_s": robot.velocity_limit,
        "peak_torque_nm": robot.peak_torque,
        "gear_ratio": robot.gear_ratio,
        "armature_kgm2": robot.armature,
        "viscous_nms_rad": robot.viscous,
        "coulomb_nm": robot.coulomb,
        "payload_kg": robot.payload.mass,
    }
    if args.json:
        print_json(info)
        return 0
    print(f"{robot.urdf_path.name}: {robot.n_joints} joints, payload {robot.payload.mass:g} kg")
    print(
        f"{'joint':<9}{'range (deg)':>18}{'vmax deg/s':>12}{'peak N·m':>10}{'N':>6}{'Ia kg·m²':>10}"
        f"{'Fv':>7}{'Fs':>7}"
    )
    for j, name in enumerate(robot.joint_names):
        rng = f"{np.degrees(robot.lower[j]):.1f} … {np.degrees(robot.upper[j]):.1f}"
        print(
            f"{name:<9}{rng:>18}{np.degrees(robot.velocity_limit[j]):>12.0f}"
            f"{robot.peak_torque[j]:>10.0f}{robot.gear_ratio[j]:>6.0f}{robot.armature[j]:>10.3f}"
            f"{robot.viscous[j]:>7.2f}{robot.coulomb[j]:>7.2f}"
        )
    return 0
