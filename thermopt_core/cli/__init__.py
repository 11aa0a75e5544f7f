"""The ``thermopt`` command line: one module per subcommand, each with ``register(subparsers)``.

Bad input exits with status 2 and a one-line message naming the field and the reason.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from importlib.metadata import entry_points

from .._blas import single_threaded_blas
from ..errors import ThermoptError

__all__ = ["main", "UsageError"]

# Subcommand modules, in the order ``thermopt --help`` lists them.
COMMAND_MODULES = ("robot", "identify", "profile", "simulate", "optimize", "monitor")


class UsageError(ThermoptError):
    """Bad input from the user: printed as ``thermopt: error: ...`` with exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="thermopt",
        description="Shortest robot-cell cycles under stabilised-temperature constraints.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"{__name__}.{name}").register(sub)
    # Packages built on the core add commands (the service's ``serve``) through entry points, so
    # the core never imports them.
    for ep in sorted(entry_points(group="thermopt.commands"), key=lambda e: e.name):
        ep.load()(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        # thermopt's linear algebra is on small matrices: a multi-threaded BLAS only adds
        # contention (measured ~10x slower spline solves when the other core is busy).
        with single_threaded_blas():
            return int(args.func(args) or 0)
    except ThermoptError as exc:
        # What the core raises on purpose for invalid input (limits, constants, data, task files);
        # anything else is a bug and keeps its traceback.
        print(f"thermopt {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
