# syntax=docker/dockerfile:1
# The thermopt service: `thermopt serve` on 0.0.0.0:8000 (REST API + dashboard), the 3D viewer on 8080,
# its store in the volume /data. Build and run: docs/deploy.md.
#
#   docker build -t thermopt .                                      # online: wheels from PyPI
#   docker build --build-arg EXTRAS=dask -t thermopt:dask .          # + the Dask scheduler and worker
#   docker build --build-arg WHEELHOUSE=wheelhouse -t thermopt .     # air-gapped: ./wheelhouse, no index
#   docker build --build-arg PYTHON_IMAGE=registry.local/python:3.11-slim -t thermopt .
#
# The same file is built with podman and tested by `make image-test` (tests/image/image-test.sh).

# Any CPython 3.11 image whose `python` and `pip` are on PATH (the official slim one, or the Debian-made
# base of tests/image/python-base.Containerfile). Both stages use it: the venv's python links to it.
ARG PYTHON_IMAGE=python:3.11-slim

# ----- builder: thermopt and its runtime dependencies in the venv /opt/thermopt, slimmed ---------------
FROM ${PYTHON_IMAGE} AS builder
# Optional extras of pyproject.toml, comma-separated (e.g. "dask", "cluster"); empty: none.
ARG EXTRAS=""
# A directory of the build context holding every wheel needed (`pip wheel -w wheelhouse ".[EXTRAS]"
# "setuptools>=77" wheel`, docs/deploy.md): installed with --no-index, nothing is downloaded.
# Empty: the package index (the normal online build).
ARG WHEELHOUSE=""
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_ROOT_USER_ACTION=ignore
WORKDIR /src
COPY . .
# No pip in the runtime venv: the builder's pip installs into it (--python). Every dependency ships
# binary wheels for CPython 3.11 on manylinux: no compiler needed.
RUN python -m venv --without-pip /opt/thermopt \
 && if [ -n "$WHEELHOUSE" ]; then set -- --no-index --find-links "/src/$WHEELHOUSE"; else set --; fi \
 && pip --python /opt/thermopt/bin/python install "$@" "/src${EXTRAS:+[$EXTRAS]}" \
 && cd / && /opt/thermopt/bin/python -c "import thermopt_core, server, pinocchio, scipy"
# Build-time-only files out (C++ headers, CMake files, static libraries, test suites), identical shared
# libraries kept once; debug symbols stripped when `strip` is there (binutils from the mirror; skipped
# offline). scripts/slim_venv.py lists what goes and why.
RUN if ! command -v strip >/dev/null; then \
      (apt-get update && apt-get install -y --no-install-recommends binutils) >/dev/null 2>&1 \
        || echo "no binutils: debug symbols kept"; \
    fi \
 && /opt/thermopt/bin/python /src/scripts/slim_venv.py /opt/thermopt \
 && cd / && /opt/thermopt/bin/python -c "import thermopt_core.robot, server, pinocchio, scipy.optimize; \
thermopt_core.robot.default_rx90()"

# ----- runtime -----------------------------------------------------------------------------------------
FROM ${PYTHON_IMAGE}
LABEL org.opencontainers.image.title="thermopt" \
      org.opencontainers.image.description="Shortest robot-cell cycles under thermal constraints: web service" \
      org.opencontainers.image.licenses="BSD-3-Clause"

# Loaded by the Pinocchio wheels: libgomp1 (OpenMP) and, on x86, libquadmath0 (their Boost). Not in the
# official slim image; a base that has them (tests/image/python-base.Containerfile) needs no mirror.
RUN if ! ldconfig -p | grep -q 'libgomp.so.1 ' \
      || { [ "$(uname -m)" = x86_64 ] && ! ldconfig -p | grep -q 'libquadmath.so.0 '; }; then \
      apt-get update \
      && apt-get install -y --no-install-recommends libgomp1 \
           $(apt-cache show libquadmath0 >/dev/null 2>&1 && echo libquadmath0) \
      && apt-get clean && rm -rf /var/lib/apt/lists/* /var/cache/apt/*.bin; \
    fi \
 && groupadd --system --gid 10001 thermopt \
 && useradd --system --uid 10001 --gid thermopt --home-dir /home/thermopt --create-home \
      --shell /usr/sbin/nologin thermopt \
 && mkdir -p /data \
 && chown thermopt:thermopt /data

COPY --from=builder /opt/thermopt /opt/thermopt

ENV PATH=/opt/thermopt/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    THERMOPT_HOST=0.0.0.0 \
    THERMOPT_PORT=8000 \
    THERMOPT_VIEWER_HOST=0.0.0.0 \
    THERMOPT_VIEWER_PORT=8080 \
    THERMOPT_DATA_DIR=/data

USER thermopt
WORKDIR /home/thermopt
VOLUME /data
EXPOSE 8000 8080

# No curl in the slim image: python's urllib; a non-2xx answer or no answer raises, so the check fails.
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
  CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/api/v1/health' % os.environ.get('THERMOPT_PORT', '8000'), timeout=4)"]

# `docker stop` sends SIGTERM: uvicorn finishes its requests, the job runner leaves running jobs in the
# store (they resume at the next start) and the process exits.
STOPSIGNAL SIGTERM
CMD ["thermopt", "serve"]
