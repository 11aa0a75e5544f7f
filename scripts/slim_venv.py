"""Slim an installed venv for the runtime image: drop what only a build or a test suite reads.

Run by the Dockerfile's builder stage on /opt/thermopt (``python scripts/slim_venv.py VENV``); prints what
it removed. Goes: the C++ headers, CMake and pkg-config files and static libraries of the cmeel wheels
(Pinocchio, Boost, Eigen: ~200 MB of the 380 MB they install), the packages' own test suites
(``tests/`` directories, with their bytecode). Identical large files (wheels cannot hold symlinks, so
``libfoo.so``, ``libfoo.so.1`` and ``libfoo.so.1.2`` arrive as three copies) become relative symlinks to
one of them. Nothing that ``import`` or the dynamic loader reads is removed.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from collections import defaultdict
from pathlib import Path

# Relative to site-packages: build-time files of the cmeel prefix.
BUILD_ONLY = (
    "cmeel.prefix/include",
    "cmeel.prefix/lib/cmake",
    "cmeel.prefix/lib/pkgconfig",
    "cmeel.prefix/share/doc",
    "cmeel.prefix/share/man",
)
# Directory names that hold a package's test suite, never imported by the package itself.
TEST_DIRS = {"tests"}
DEDUPE_MIN_BYTES = 64 * 1024


def _size(path: Path) -> int:
    if path.is_symlink() or not path.exists():
        return 0
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and not p.is_symlink())


def site_packages(venv: Path) -> Path:
    """The venv's site-packages (``lib/pythonX.Y/site-packages``)."""
    (found,) = venv.glob("lib/python3.*/site-packages")
    return found


def remove_build_and_tests(site: Path) -> int:
    """Delete the build-only paths, static libraries and test directories; bytes freed."""
    freed = 0
    for rel in BUILD_ONLY:
        path = site / rel
        freed += _size(path)
        shutil.rmtree(path, ignore_errors=True)
    for path in list(site.rglob("*.a")):
        freed += _size(path)
        path.unlink()
    for path in sorted(site.rglob("*"), key=lambda p: len(p.parts)):
        if path.name in TEST_DIRS and path.is_dir() and not path.is_symlink() and path.exists():
            freed += _size(path)
            shutil.rmtree(path)
    return freed


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def dedupe(root: Path, min_bytes: int = DEDUPE_MIN_BYTES) -> int:
    """Replace identical regular files of ``min_bytes`` or more by relative symlinks to the one with the
    longest name (``libfoo.so.1.2``, as a packager would); bytes freed."""
    by_size: dict[int, list[Path]] = defaultdict(list)
    for path in root.rglob("*"):
        if path.is_file() and not path.is_symlink() and path.stat().st_size >= min_bytes:
            by_size[path.stat().st_size].append(path)
    freed = 0
    for size, paths in by_size.items():
        if len(paths) < 2:
            continue
        by_digest: dict[str, list[Path]] = defaultdict(list)
        for path in paths:
            by_digest[_digest(path)].append(path)
        for same in by_digest.values():
            if len(same) < 2:
                continue
            keep = max(same, key=lambda p: (len(p.name), str(p)))
            for path in same:
                if path == keep:
                    continue
                path.unlink()
                path.symlink_to(os.path.relpath(keep, path.parent))
                freed += size
    return freed


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: slim_venv.py VENV", file=sys.stderr)
        return 2
    venv = Path(argv[0])
    site = site_packages(venv)
    before = _size(venv)
    removed = remove_build_and_tests(site)
    linked = dedupe(venv)
    after = _size(venv)
    print(
        f"slim_venv: {before / 1e6:.0f} MB -> {after / 1e6:.0f} MB "
        f"(removed {removed / 1e6:.0f} MB of build and test files, {linked / 1e6:.0f} MB of duplicates)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
