# thermopt with Docker Compose (docs/deploy.md).
#
#   docker compose up --build -d            # the service: http://127.0.0.1:8000, viewer :8080
#
# Optimisation jobs on a Dask fleet (the "dask" profile): a scheduler and workers that compute the cycles
# and send them to the service, the only process writing the store (server/jobs/fleet.py). The workers
# mount nothing: more of them, here or on other machines (`dask worker tcp://HOST:8786`), need only the
# same image and the scheduler's address.
#
#   THERMOPT_EXECUTOR=dask THERMOPT_EXECUTOR_ADDRESS=tcp://scheduler:8786 \
#     docker compose --profile dask up --build -d
#
# (or put those variables, and COMPOSE_PROFILES=dask, in a .env file next to this one).
name: thermopt

# One image for every service: the workers must run the same thermopt as the service.
x-thermopt-image: &thermopt-image
  image: thermopt:${THERMOPT_IMAGE_TAG:-latest}
  build:
    context: .
    args:
      # "dask": the scheduler and workers of the dask profile (~30 MB); "" for the service alone.
      EXTRAS: ${THERMOPT_EXTRAS:-dask}

services:
  thermopt:
    <<: *thermopt-image
    restart: unless-stopped
    ports:
      # Published on the host's loopback only; see "Security" in docs/deploy.md before widening.
      - "127.0.0.1:${THERMOPT_PORT:-8000}:8000"
      - "127.0.0.1:${THERMOPT_VIEWER_PORT:-8080}:8080"
    volumes:
      - thermopt-data:/data
    environment:
      THERMOPT_MAX_WORKERS: ${THERMOPT_MAX_WORKERS:-2}
      # local (jobs in processes of this container) | dask | ray; with dask:
      #   THERMOPT_EXECUTOR=dask THERMOPT_EXECUTOR_ADDRESS=tcp://scheduler:8786
      THERMOPT_EXECUTOR: ${THERMOPT_EXECUTOR:-local}
      # No value: taken from the shell (or .env) if set there, otherwise left unset in the container.
      THERMOPT_EXECUTOR_ADDRESS:
      THERMOPT_API_TOKEN:
      # Where a browser reaches the 3D viewer (the container's own address is not reachable).
      THERMOPT_VIEWER_PUBLIC_URL: ${THERMOPT_VIEWER_PUBLIC_URL:-http://localhost:8080}

  scheduler:
    <<: *thermopt-image
    profiles: ["dask"]
    restart: unless-stopped
    command: ["dask", "scheduler", "--port", "8786", "--no-dashboard"]
    healthcheck:
      disable: true # the image's check probes the service's port 8000

  worker:
    <<: *thermopt-image
    profiles: ["dask"]
    restart: unless-stopped
    depends_on: [scheduler]
    # Optimisation jobs run here as fleet tasks: no volume, the cycles go back to the service. A worker
    # lost mid-job (restart, crash) hands its job to another, which resumes at the last recorded cycle.
    # One thread per worker process: thermopt's work is numpy/Pinocchio with single-threaded BLAS.
    command:
      - dask
      - worker
      - tcp://scheduler:8786
      - --nworkers
      - "${THERMOPT_DASK_WORKERS:-2}"
      - --nthreads
      - "1"
      - --no-dashboard
    healthcheck:
      disable: true

volumes:
  thermopt-data:
