# syntax=docker/dockerfile:1
# The thermopt service: `thermopt serve` on 0.0.0.0:8000 (REST API + dashboard), the 3D viewer on 8080,
# its store in the volume /data. Build and run: docs/deploy.md.
#
#   docker build -t thermopt .
#   docker build --build-arg EXTRAS=cluster -t thermopt:cluster .   # + the Dask and Ray clients
#
# Needs BuildKit (the default builder since Docker 23) for the bind mount of the wheels below.

ARG PYTHON_IMAGE=python:3.11-slim

# ----- builder: the thermopt wheel and the wheels of everything it needs -------------------------------
FROM ${PYTHON_IMAGE} AS builder
# Optional extras of pyproject.toml, comma-separated (e.g. "cluster"); empty: none.
ARG EXTRAS=""
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY . .
# Every dependency ships binary wheels for CPython 3.11 on manylinux: no compiler needed.
RUN pip wheel --wheel-dir /wheels "/src${EXTRAS:+[$EXTRAS]}"

# ----- runtime -----------------------------------------------------------------------------------------
FROM ${PYTHON_IMAGE}
ARG EXTRAS=""
LABEL org.opencontainers.image.title="thermopt" \
      org.opencontainers.image.description="Shortest robot-cell cycles under thermal constraints: web service" \
      org.opencontainers.image.licenses="BSD-3-Clause"

# Not in the slim image, loaded by the Pinocchio wheels: libgomp1 (OpenMP) and, on x86, libquadmath0
# (their Boost).
RUN apt-get update \
 && apt-get install -y --no-install-recommends libgomp1 \
      $(apt-cache show libquadmath0 >/dev/null 2>&1 && echo libquadmath0) \
 && rm -rf /var/lib/apt/lists/*

# Offline install from the builder's wheels; the wheels themselves do not stay in the image.
RUN --mount=type=bind,from=builder,source=/wheels,target=/wheels \
    pip install --no-cache-dir --disable-pip-version-check --no-index --find-links /wheels \
      "thermopt${EXTRAS:+[$EXTRAS]}"

RUN groupadd --system --gid 10001 thermopt \
 && useradd --system --uid 10001 --gid thermopt --home-dir /home/thermopt --create-home \
      --shell /usr/sbin/nologin thermopt \
 && mkdir -p /data \
 && chown thermopt:thermopt /data

ENV PYTHONUNBUFFERED=1 \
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

CMD ["thermopt", "serve"]
