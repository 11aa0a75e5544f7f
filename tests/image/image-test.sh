#!/usr/bin/env bash
# `make image-test`: build the repository's Dockerfile with podman and check the image end to end
# (docs/deploy.md, "Testing the image"). Needs root, podman, runc and debootstrap (.ci/run installs them).
#
# Without a registry the base comes from debootstrap and the wheels from the host (pip cannot reach the
# index from inside a build here): the air-gapped path of the Dockerfile (WHEELHOUSE build arg).
# Both are cached under THERMOPT_IMAGE_CACHE (default /var/cache/thermopt-image, outside the repo);
# on a clean machine everything is built from nothing (~5-10 min on 2 cores).
#
# Settings (environment): PYTHON (the host python that builds the wheels; CPython 3.11 like the base),
# THERMOPT_IMAGE_CACHE, THERMOPT_IMAGE_TAG (default localhost/thermopt:image-test),
# THERMOPT_IMAGE_KEEP=1 (keep the test container and volume), THERMOPT_IMAGE_MAX_MB (default 900).
set -euo pipefail
cd "$(dirname "$0")/../.."

PYTHON=${PYTHON:-python3}
CACHE=${THERMOPT_IMAGE_CACHE:-/var/cache/thermopt-image}
TAG=${THERMOPT_IMAGE_TAG:-localhost/thermopt:image-test}
MAX_MB=${THERMOPT_IMAGE_MAX_MB:-900}
SUITE=bookworm
DEBIAN_BASE=localhost/thermopt-debian-base:$SUITE
PYTHON_BASE=localhost/thermopt-python-base:$SUITE
NAME=thermopt-image-test-$$
VOLUME=$NAME-data

mkdir -p "$CACHE"
# This sandbox refuses podman's default ulimits; crun fails on its cgroups (runc works).
export CONTAINERS_CONF="$CACHE/containers.conf"
printf '[containers]\ndefault_ulimits = []\n' >"$CONTAINERS_CONF"
# (podman's complaints about systemd, which has no timers here for HEALTHCHECK, are filtered out.)
pod() { podman --runtime runc "$@" 2> >(grep -v 'unable to get systemd connection' >&2); }
say() { printf '\n== %s\n' "$*"; }
fail() {
  printf '\nFAIL: %s\n' "$*" >&2
  pod logs --tail 60 "$NAME" >&2 2>/dev/null || true
  exit 1
}
now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }

cleanup() {
  [ "${THERMOPT_IMAGE_KEEP:-0}" = 1 ] && return
  pod rm -f -t 0 "$NAME" "$NAME-scheduler" "$NAME-worker" "$NAME-fleet" >/dev/null 2>&1 || true
  pod volume rm -f "$VOLUME" >/dev/null 2>&1 || true
  rm -rf wheelhouse
}
trap cleanup EXIT

for tool in podman runc debootstrap; do
  command -v "$tool" >/dev/null || fail "$tool is not installed (apt-get install podman runc debootstrap)"
done
[ "$(id -u)" = 0 ] || fail "run as root (podman here builds and runs images as root)"
"$PYTHON" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' \
  || fail "PYTHON=$PYTHON is not CPython 3.11, the base image's: its wheels would not install there"

# ----- 1. the base: Debian 12 minbase by debootstrap, then Python 3.11 in a venv on it ----------------
t_base=$(now)
if ! pod image exists "$PYTHON_BASE"; then
  if ! pod image exists "$DEBIAN_BASE"; then
    tarball="$CACHE/debian-$SUITE-minbase.tar"
    if [ ! -s "$tarball" ]; then
      say "debootstrap $SUITE (minbase)"
      rootfs=$(mktemp -d "$CACHE/rootfs.XXXXXX")
      debootstrap --variant=minbase "$SUITE" "$rootfs" >"$CACHE/debootstrap.log" 2>&1 \
        || { tail -20 "$CACHE/debootstrap.log" >&2; fail "debootstrap"; }
      # What only an installer or a reader needs: the downloaded .debs, package lists, docs, locales.
      rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/cache/apt/*.bin "$rootfs"/var/lib/apt/lists/* \
        "$rootfs"/usr/share/doc/* "$rootfs"/usr/share/man/* "$rootfs"/usr/share/info/* \
        "$rootfs"/usr/share/locale/*
      tar -C "$rootfs" -cf "$tarball.tmp" . && mv "$tarball.tmp" "$tarball"
      rm -rf "$rootfs"
    fi
    pod import "$tarball" "$DEBIAN_BASE" >/dev/null
  fi
  say "python base image"
  pod build --network=host -q -t "$PYTHON_BASE" -f tests/image/python-base.Containerfile tests/image \
    >/dev/null
fi
echo "base ready in $(since "$t_base") s"

# ----- 2. the wheelhouse: every runtime wheel, built on the host (cached by pyproject.toml) -----------
t_wheels=$(now)
key=$(sha256sum pyproject.toml | cut -c1-16)
wheels="$CACHE/wheelhouse-$key"
if [ ! -f "$wheels/.complete" ]; then
  say "wheelhouse ($wheels)"
  rm -rf "$wheels"
  # setuptools and wheel: the thermopt wheel is built inside the image from the sources, offline.
  "$PYTHON" -m pip wheel -q --wheel-dir "$wheels" ".[dask]" "setuptools>=77" wheel
  rm -f "$wheels"/thermopt-*.whl # built from the sources in the image, never a stale copy
  touch "$wheels/.complete"
fi
rm -rf wheelhouse && cp -al "$wheels" wheelhouse 2>/dev/null || cp -a "$wheels" wheelhouse
echo "wheelhouse ready in $(since "$t_wheels") s ($(du -sm wheelhouse | cut -f1) MB)"

# ----- 3. the image, from the repository's Dockerfile -----------------------------------------------
t_build=$(now)
if [ "${THERMOPT_IMAGE_SKIP_BUILD:-0}" = 1 ] && pod image exists "$TAG"; then
  say "podman build skipped (THERMOPT_IMAGE_SKIP_BUILD=1): testing $TAG as it is"
else
  say "podman build ($TAG)"
  pod build --format docker --network=host -t "$TAG" -f Dockerfile \
    --build-arg PYTHON_IMAGE="$PYTHON_BASE" --build-arg WHEELHOUSE=wheelhouse --build-arg EXTRAS=dask . \
    >"$CACHE/build.log" 2>&1 || { tail -40 "$CACHE/build.log" >&2; fail "podman build"; }
fi
build_s=$(since "$t_build")
size=$(pod image inspect --format '{{.Size}}' "$TAG")
size_mb=$((size / 1000000))
echo "built in $build_s s; image size $size_mb MB ($size bytes)"

# ----- 4. run it -------------------------------------------------------------------------------------
port=$("$PYTHON" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
vport=$("$PYTHON" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
url="http://127.0.0.1:$port"
pod volume create "$VOLUME" >/dev/null

wait_healthy() { # seconds until /api/v1/health answers 200, or fail after $1 s
  local t0 limit=$1
  t0=$(now)
  while ! curl -fsS -o /dev/null "$url/api/v1/health" 2>/dev/null; do
    [ "$(pod inspect --format '{{.State.Running}}' "$NAME")" = true ] || fail "the container exited"
    awk -v t="$(since "$t0")" -v l="$limit" 'BEGIN { exit !(t > l) }' && fail "not healthy after $limit s"
    sleep 0.2
  done
  since "$t0"
}

say "podman run"
t_run=$(now)
pod run -d --name "$NAME" --network=host -v "$VOLUME:/data" \
  -e THERMOPT_PORT="$port" -e THERMOPT_VIEWER_PORT="$vport" -e THERMOPT_DEMO_JOB=false \
  -e THERMOPT_VIEWER_HOST=127.0.0.1 -e THERMOPT_HOST=127.0.0.1 "$TAG" >/dev/null
healthy_s=$(wait_healthy 30)
echo "/api/v1/health answered $(since "$t_run") s after podman run"

uid=$(pod exec "$NAME" sh -c 'awk "/^Uid:/ { print \$2 }" /proc/1/status')
[ "$uid" != 0 ] || fail "the service runs as root"
echo "the service (pid 1) runs as uid $uid"

# A short optimisation on the built-in task 1 (seeded store), polled to its end.
job=$(curl -fsS -H 'content-type: application/json' \
  -d '{"kind": "optimisation", "task_id": 1, "max_cycles": 8, "seed": 3}' "$url/api/v1/jobs" \
  | "$PYTHON" -c 'import json, sys; print(json.load(sys.stdin)["id"])') || fail "POST /api/v1/jobs"
job_status() { curl -fsS "$url/api/v1/jobs/$job" | "$PYTHON" -c 'import json, sys; print(json.load(sys.stdin)["status"])'; }
t_job=$(now)
while :; do
  st=$(job_status)
  case $st in succeeded) break ;; failed | cancelled | interrupted) fail "job $job: $st" ;; esac
  awk -v t="$(since "$t_job")" 'BEGIN { exit !(t > 300) }' && fail "job $job still $st after 300 s"
  sleep 0.5
done
events=$(curl -fsS "$url/api/v1/jobs/$job/history?limit=1000" \
  | "$PYTHON" -c 'import json, sys; print(len(json.load(sys.stdin)["items"]))')
echo "optimisation job $job succeeded in $(since "$t_job") s ($events events)"

say "podman healthcheck run"
pod healthcheck run "$NAME" 2>/dev/null || fail "podman healthcheck run: unhealthy"
echo "healthy"

say "restart: the store survives in its volume"
t_stop=$(now)
pod stop -t 30 "$NAME" >/dev/null
stop_s=$(since "$t_stop")
code=$(pod inspect --format '{{.State.ExitCode}}' "$NAME")
echo "podman stop (SIGTERM) took $stop_s s, exit code $code"
pod start "$NAME" >/dev/null
wait_healthy 30 >/dev/null
[ "$(job_status)" = succeeded ] || fail "job $job lost its status across the restart"
after=$(curl -fsS "$url/api/v1/jobs/$job/history?limit=1000" \
  | "$PYTHON" -c 'import json, sys; print(len(json.load(sys.stdin)["items"]))')
[ "$after" = "$events" ] || fail "job $job had $events events, $after after the restart"
echo "job $job still succeeded with its $after events after the restart"

say "SIGTERM stops it within 10 s"
t_term=$(now)
pod kill --signal TERM "$NAME" >/dev/null
while [ "$(pod inspect --format '{{.State.Running}}' "$NAME")" = true ]; do
  awk -v t="$(since "$t_term")" 'BEGIN { exit !(t > 10) }' && fail "still running 10 s after SIGTERM"
  sleep 0.1
done
term_s=$(since "$t_term")
code=$(pod inspect --format '{{.State.ExitCode}}' "$NAME")
[ "$code" != 137 ] || fail "killed, not stopped (exit code 137)"
echo "stopped $term_s s after SIGTERM, exit code $code"

first_job=$job
say "the Dask fleet in containers: a scheduler, a worker without the store, the service"
sport=$("$PYTHON" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
pod run -d --name "$NAME-scheduler" --network=host --no-healthcheck "$TAG" \
  dask scheduler --host 127.0.0.1 --port "$sport" --no-dashboard >/dev/null
pod run -d --name "$NAME-worker" --network=host --no-healthcheck "$TAG" \
  dask worker "tcp://127.0.0.1:$sport" --host 127.0.0.1 --nthreads 1 --no-dashboard >/dev/null
BASE_NAME=$NAME
NAME=$BASE_NAME-fleet # the service, on the same volume: what wait_healthy and the job functions look at
pod run -d --name "$NAME" --network=host -v "$VOLUME:/data" \
  -e THERMOPT_PORT="$port" -e THERMOPT_VIEWER_ENABLED=false -e THERMOPT_HOST=127.0.0.1 \
  -e THERMOPT_EXECUTOR=dask -e THERMOPT_EXECUTOR_ADDRESS="tcp://127.0.0.1:$sport" "$TAG" >/dev/null
wait_healthy 60 >/dev/null
job=$(curl -fsS -H 'content-type: application/json' \
  -d '{"kind": "optimisation", "task_id": 1, "max_cycles": 6, "seed": 5}' "$url/api/v1/jobs" \
  | "$PYTHON" -c 'import json, sys; print(json.load(sys.stdin)["id"])') || fail "POST /api/v1/jobs (fleet)"
t_job=$(now)
while :; do
  st=$(job_status)
  case $st in succeeded) break ;; failed | cancelled | interrupted) fail "fleet job $job: $st" ;; esac
  awk -v t="$(since "$t_job")" 'BEGIN { exit !(t > 300) }' && fail "fleet job $job still $st after 300 s"
  sleep 0.5
done
pid=$(curl -fsS "$url/api/v1/jobs/$job" | "$PYTHON" -c 'import json, sys; print(json.load(sys.stdin)["worker_pid"])')
[ "$pid" = None ] || fail "fleet job $job ran in a local process ($pid), not on the worker"
pod exec "$BASE_NAME-worker" sh -c '! ls /data/*.db 2>/dev/null' || fail "the worker sees a store"
echo "fleet job $job succeeded on the Dask worker (whose /data holds no store) in $(since "$t_job") s"
pod rm -f -t 0 "$NAME" "$BASE_NAME-worker" "$BASE_NAME-scheduler" >/dev/null
NAME=$BASE_NAME

say "what the image holds (MB)"
pod run --rm --network=host --entrypoint sh "$TAG" -c \
  'sp=$(python -c "import sysconfig; print(sysconfig.get_paths()[\"purelib\"])"); du -sm / --exclude=/proc --exclude=/sys 2>/dev/null | tail -1; du -sm /usr /opt/python /opt/thermopt 2>/dev/null; du -sm "$sp"/* | sort -rn | head -8' \
  || true

say "summary"
printf 'image %s: %s MB; build %s s; healthy %s s after start; job %s ok; stop %s s; SIGTERM %s s\n' \
  "$TAG" "$size_mb" "$build_s" "$healthy_s" "$first_job" "$stop_s" "$term_s"
[ "$size_mb" -le "$MAX_MB" ] || fail "image $size_mb MB > $MAX_MB MB"
echo "image-test: OK"
