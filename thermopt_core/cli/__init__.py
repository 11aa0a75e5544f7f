"""The ``thermopt`` command line: one module per subcommand, each with ``register(subparsers)``.

Bad input exits with status 2 and a one-line message naming the field and the reason. A file the
system refuses (a full disk, no permission) exits 1 naming the file; anything else is a bug and exits
1 with its type and message (``THERMOPT_DEBUG=1`` re-raises it with the traceback); Ctrl-C exits 130;
a reader that closes the pipe (``| head``) ends it quietly with 141.
"""

from __future__ import annotations

import argparse
import importlib
import os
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
        # What the core raises on purpose for invalid input (limits, constants, data, task files).
        print(f"thermopt {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"thermopt {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader left (``thermopt ... | head``): nothing is wrong and nobody is listening. Point
        # stdout at /dev/null so the interpreter's last flush does not fail again, and exit as a
        # process killed by SIGPIPE would.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + 13
    except OSError as exc:
        if _debug():
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"thermopt {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # a bug: the operator gets one line, the developer the traceback on request
        if _debug():
            raise
        print(
            f"thermopt {args.command}: internal error ({type(exc).__name__}: {exc}); this is a bug in "
            "thermopt — re-run with THERMOPT_DEBUG=1 for the traceback and report it",
            file=sys.stderr,
        )
        return 1


def _debug() -> bool:
    return os.environ.get("THERMOPT_DEBUG", "").strip().lower() in ("1", "true", "yes", "on")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
