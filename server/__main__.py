"""``python -m server``: the same as ``thermopt serve``."""

import sys

from thermopt_core.cli import main

sys.exit(main(["serve", *sys.argv[1:]]))
