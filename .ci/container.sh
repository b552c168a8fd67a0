#!/usr/bin/env bash
# The container image, built and run for real with podman (called by .ci/run; also by hand).
#
# usage: .ci/container.sh LINESPLAT_BIN [POSTGRES_URL]
#
# - Base images: this machine reaches no registry, so stand-ins under the Dockerfile's own names
#   (docker.io/library/debian:bookworm-slim, and rust:1-bookworm when building from source) are
#   made with mmdebstrap from the Debian mirror, carrying this machine's CA certificates. Images
#   of those names already present are used as they are; the Dockerfile is not changed.
# - The binary: LINESPLAT_BIN (built by the caller, e.g. the test profile's, which the tests
#   already built) enters the Dockerfile's `prebuilt` target, so CI does no second release build.
#   The `sources` stage is exported and compiled with `cargo check`, so a file the build stage
#   would miss fails here too. LINESPLAT_CONTAINER_FROM_SOURCE=1 builds the user-facing target
#   from source instead (a full release build in the container: many minutes).
# - Checks: /readyz turns healthy through the image's own health check; a job on
#   examples/drawing.png succeeds and its SVG is fetched; the server runs as the image's
#   unprivileged user; SIGTERM ends it within the grace, handing a running job back; a new
#   container on the same volume still has the finished job and its result. With POSTGRES_URL:
#   two containers on that database and one shared blob volume, a job submitted to each, each
#   result read through the other node. With podman-compose (PODMAN_COMPOSE=PATH, or on PATH):
#   compose.yaml's profile postgres (a stand-in postgres:15 made from Debian's postgresql-15)
#   and the same two-node check through its published ports.
#
# Where podman cannot run containers it prints why and exits 0 (the rest of CI goes on);
# LINESPLAT_CONTAINER=required makes that a failure.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
started=$SECONDS
bin=$1
pg_url=${2:-}
tag=localhost/linesplat:ci
work="$(mktemp -d)"

skip() {
  if [ "${LINESPLAT_CONTAINER:-}" = required ]; then
    echo "FAILED: $1"
    exit 1
  fi
  echo "SKIPPED: $1"
  exit 0
}
command -v podman >/dev/null 2>&1 || skip "podman is not installed"
# crun, podman's default runtime, refuses hybrid cgroups on some kernels; runc runs there.
# podman's default rlimits can exceed a machine's hard limits, so they are set.
podman_() { podman --runtime "${PODMAN_RUNTIME:-runc}" --cgroup-manager=cgroupfs "$@"; }
limits=(--ulimit nofile=1024:1024 --ulimit nproc=1000:1000)
podman_ info >/dev/null 2>&1 || skip "podman cannot run here: $(podman_ info 2>&1 | tail -n 1)"

containers=()
volumes=()
cleanup() {
  for c in "${containers[@]}"; do podman_ rm -f -t 0 "$c" >/dev/null 2>&1 || true; done
  for v in "${volumes[@]}"; do podman_ volume rm -f "$v" >/dev/null 2>&1 || true; done
  rm -rf "$work"
}
trap cleanup EXIT
fail() {
  echo "FAILED: $1"
  [ -s "$work/podman.log" ] && tail -n 20 "$work/podman.log"
  for c in "${containers[@]}"; do
    echo "--- logs of $c"
    podman_ logs "$c" 2>&1 | tail -n 40 || true
  done
  exit 1
}

# stand_in NAME [mmdebstrap args...] [-- podman import args...]: a root file system from the
# Debian mirror, with this machine's certificates (the registries are reached through them),
# imported under NAME, unless an image of that name is present.
stand_in() {
  local name=$1
  shift
  if podman_ image exists "$name"; then
    echo "base image $name: present"
    return
  fi
  command -v mmdebstrap >/dev/null 2>&1 || skip "no image $name and no mmdebstrap to make one"
  echo "base image $name: made with mmdebstrap"
  local debstrap=() import=()
  while [ $# -gt 0 ] && [ "$1" != -- ]; do debstrap+=("$1"); shift; done
  [ $# -gt 0 ] && shift
  import=("$@")
  mmdebstrap --quiet --variant=minbase "${debstrap[@]}" \
    --customize-hook='cp -a /etc/ssl/certs/. "$1"/etc/ssl/certs/' \
    bookworm "$work/rootfs.tar" http://deb.debian.org/debian
  podman_ import -q "${import[@]}" "$work/rootfs.tar" "$name" >/dev/null
  rm -f "$work/rootfs.tar"
}
stand_in docker.io/library/debian:bookworm-slim --include=ca-certificates

echo "== the build stage's sources compile (exported from the Dockerfile's sources stage)"
podman_ build -q --pull=never --target sources -o "type=local,dest=$work/sources" . >/dev/null
# The same target directory as the caller's: only linesplat itself is checked again.
(cd "$work/sources/src" && CARGO_TARGET_DIR="$OLDPWD/target" cargo check -q --locked --bin linesplat)

echo "== podman build"
build_started=$SECONDS
if [ "${LINESPLAT_CONTAINER_FROM_SOURCE:-}" = 1 ]; then
  toolchain="$(rustc --print sysroot)"
  # The stand-in for rust:1-bookworm: a C toolchain and this machine's Rust.
  if ! podman_ image exists docker.io/library/rust:1-bookworm; then
    mmdebstrap --quiet --variant=minbase --include=build-essential,pkg-config,ca-certificates \
      --customize-hook='cp -a /etc/ssl/certs/. "$1"/etc/ssl/certs/' \
      --customize-hook="mkdir -p \"\$1\"/usr/local/rust && cp -a $toolchain/bin $toolchain/lib $toolchain/libexec \"\$1\"/usr/local/rust/" \
      bookworm "$work/rootfs.tar" http://deb.debian.org/debian
    podman_ import -q \
      --change 'ENV PATH=/usr/local/cargo/bin:/usr/local/rust/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
      --change 'ENV CARGO_HOME=/usr/local/cargo' \
      "$work/rootfs.tar" docker.io/library/rust:1-bookworm >/dev/null
    rm -f "$work/rootfs.tar"
  fi
  podman_ build --pull=never --format docker --network=host "${limits[@]}" -t "$tag" .
else
  mkdir -p "$work/bin"
  cp "$bin" "$work/bin/linesplat"
  strip --strip-debug "$work/bin/linesplat" 2>/dev/null || true
  podman_ build -q --pull=never --format docker --network=host "${limits[@]}" \
    --target prebuilt --build-context "prebuilt-bin=$work/bin" -t "$tag" . >/dev/null
fi
echo "built $tag in $((SECONDS - build_started)) s; size: $(podman_ image inspect --format '{{.Size}}' "$tag" | awk '{printf "%.1f MB", $1 / 1e6}')" \
  "(base $(podman_ image inspect --format '{{.Size}}' docker.io/library/debian:bookworm-slim | awk '{printf "%.1f MB", $1 / 1e6}'))"

free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }

# run NAME PORT [podman run flags...]: a detached container of the image on the host network.
run() {
  local name=$1 port=$2
  shift 2
  containers+=("$name")
  podman_ run -d --name "$name" --network=host "${limits[@]}" \
    -e "LINESPLAT_ADDR=127.0.0.1:$port" "$@" "$tag" >/dev/null 2>>"$work/podman.log"
}

# healthy NAME: the image's HEALTHCHECK passes within 60 s (podman runs it on request here: its
# timer needs systemd, and without it podman's complaints go to $work/podman.log).
healthy() {
  for _ in $(seq 120); do
    if podman_ healthcheck run "$1" >/dev/null 2>&1; then
      return 0
    fi
    [ "$(podman_ inspect --format '{{.State.Running}}' "$1")" = true ] || fail "$1 exited"
    sleep 0.5
  done
  fail "$1 did not turn healthy in 60 s"
}

# submit PORT OPTIONS [FILE]: the job id of a submission of FILE (examples/drawing.png).
submit() {
  curl -fsS -F "file=@${3:-examples/drawing.png}" -F "options=$2" "http://127.0.0.1:$1/v1/jobs" \
    | python3 -c 'import json, sys; print(json.load(sys.stdin)["id"])'
}

# status PORT ID
status() {
  curl -fsS "http://127.0.0.1:$1/v1/jobs/$2" | python3 -c 'import json, sys; print(json.load(sys.stdin)["status"])'
}

# finished PORT ID: waits (up to 120 s) for the job to end and prints its status.
finished() {
  local s
  for _ in $(seq 240); do
    s="$(status "$1" "$2")"
    case "$s" in succeeded | failed | canceled) echo "$s"; return 0 ;; esac
    sleep 0.5
  done
  echo "$s"
}

# each_serves_the_other PORT_A PORT_B: a job submitted to each of two nodes succeeds, and each
# result is served by the other node (one database, one blob store).
each_serves_the_other() {
  local job_a job_b s
  job_a="$(submit "$1" '{"iterations": 40}')"
  job_b="$(submit "$2" '{"iterations": 40}')"
  for pair in "$2 $job_a" "$1 $job_b"; do
    # shellcheck disable=SC2086
    set -- $pair
    s="$(finished "$1" "$2")"
    [ "$s" = succeeded ] || fail "job $2 ended $s"
    curl -fsS "http://127.0.0.1:$1/v1/jobs/$2/result?format=svg" | grep -q '<path' \
      || fail "the other node serves no SVG for job $2"
  done
}

echo "== one node on SQLite"
volumes+=(linesplat-ci-data)
podman_ volume rm -f linesplat-ci-data >/dev/null 2>&1 || true
podman_ volume create linesplat-ci-data >/dev/null
port="$(free_port)"
run linesplat-ci-1 "$port" -v linesplat-ci-data:/var/lib/linesplat/data
healthy linesplat-ci-1
echo "ok: /readyz healthy through the image's health check"

uid="$(podman_ exec linesplat-ci-1 sh -c "awk '/^Uid:/ {print \$2}' /proc/1/status")"
[ "$uid" = 10001 ] || fail "the server runs as uid $uid, not the image's user 10001"
echo "ok: the server runs as uid 10001 (linesplat)"

job="$(submit "$port" '{"iterations": 40}')"
s="$(finished "$port" "$job")"
[ "$s" = succeeded ] || fail "job $job ended $s"
curl -fsS "http://127.0.0.1:$port/v1/jobs/$job/result?format=svg" -o "$work/before.svg"
grep -q '<path' "$work/before.svg" || fail "the SVG of job $job has no path"
echo "ok: job $job succeeded, its SVG fetched ($(wc -c <"$work/before.svg") bytes)"

# A long job, running when SIGTERM comes: the grace (8 s) ends before podman's 10 s SIGKILL.
# Its drawing: 80 lines on a 1200 px canvas, which take minutes to fit.
python3 - "$work/long.png" <<'PY'
import random, struct, sys, zlib
w = h = 1200
random.seed(7)
img = bytearray(b"\xff" * (w * h))
for _ in range(80):
    x0, y0, x1, y1 = (random.uniform(50, w - 50) for _ in range(4))
    n = int(max(abs(x1 - x0), abs(y1 - y0)))
    for i in range(n + 1):
        cx, cy = x0 + i / n * (x1 - x0), y0 + i / n * (y1 - y0)
        for dy in range(-2, 3):
            img[int(cy + dy) * w + int(cx) - 2:int(cy + dy) * w + int(cx) + 3] = bytes(5)
raw = b"".join(b"\x00" + bytes(img[y * w:(y + 1) * w]) for y in range(h))
def chunk(kind, data):
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
head = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
png = chunk(b"IHDR", head) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
open(sys.argv[1], "wb").write(b"\x89PNG\r\n\x1a\n" + png)
PY
long="$(submit "$port" '{"iterations": 2000, "time_limit": 120}' "$work/long.png")"
for _ in $(seq 60); do [ "$(status "$port" "$long")" = running ] && break; sleep 0.5; done
[ "$(status "$port" "$long")" = running ] || fail "job $long never ran"
stop_started=$(date +%s.%N)
podman_ stop -t 10 linesplat-ci-1 >/dev/null 2>>"$work/podman.log"
stop_seconds="$(python3 -c "import time; print(f'{time.time() - $stop_started:.1f}')")"
code="$(podman_ inspect --format '{{.State.ExitCode}}' linesplat-ci-1)"
[ "$code" = 0 ] || fail "SIGTERM ended the server with exit code $code (137: killed after the grace)"
echo "ok: SIGTERM ended the server in $stop_seconds s with exit code 0"

run linesplat-ci-2 "$port" -v linesplat-ci-data:/var/lib/linesplat/data
healthy linesplat-ci-2
[ "$(status "$port" "$job")" = succeeded ] || fail "job $job is gone or changed after the restart"
curl -fsS "http://127.0.0.1:$port/v1/jobs/$job/result?format=svg" -o "$work/after.svg"
cmp -s "$work/before.svg" "$work/after.svg" || fail "the SVG of job $job changed across the restart"
s="$(status "$port" "$long")"
case "$s" in queued | running) ;; *) fail "the job running at SIGTERM is $s after the restart, not queued or running" ;; esac
curl -fsS -X POST "http://127.0.0.1:$port/v1/jobs/$long/cancel" >/dev/null
echo "ok: a new container on the same volume has job $job and the same SVG; the interrupted job $long came back $s"
podman_ stop -t 10 linesplat-ci-2 >/dev/null 2>>"$work/podman.log"

if [ -n "$pg_url" ]; then
  echo "== two nodes on PostgreSQL, one blob volume"
  volumes+=(linesplat-ci-blobs)
  podman_ volume rm -f linesplat-ci-blobs >/dev/null 2>&1 || true
  podman_ volume create linesplat-ci-blobs >/dev/null
  port_a="$(free_port)"
  port_b="$(free_port)"
  for node in a b; do
    p=port_$node
    run "linesplat-ci-$node" "${!p}" -e "LINESPLAT_DATABASE_URL=$pg_url" \
      -e LINESPLAT_BLOB_URL=/var/lib/linesplat/blobs -v linesplat-ci-blobs:/var/lib/linesplat/blobs
  done
  healthy linesplat-ci-a
  healthy linesplat-ci-b
  each_serves_the_other "$port_a" "$port_b"
  echo "ok: a job submitted to each node succeeded and each result is served by the other node"
fi

echo "== compose.yaml, profile postgres: PostgreSQL 15 and two nodes"
compose=${PODMAN_COMPOSE:-$(command -v podman-compose || true)}
if [ -z "$compose" ]; then
  echo "SKIPPED: no podman-compose (PODMAN_COMPOSE=PATH names one)"
else
  stand_in docker.io/library/postgres:15 --include=postgresql-15 \
    --customize-hook='rm -rf "$1"/var/lib/postgresql/15 "$1"/etc/postgresql/15' \
    --customize-hook="cp $PWD/.ci/stand-ins/postgres-entrypoint.sh \"\$1\"/usr/local/bin/docker-entrypoint.sh" \
    -- --change 'ENV PATH=/usr/lib/postgresql/15/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'ENV PGDATA=/var/lib/postgresql/data' --change 'ENTRYPOINT ["docker-entrypoint.sh"]'
  export LINESPLAT_IMAGE=$tag LINESPLAT_PORT_A LINESPLAT_PORT_B
  LINESPLAT_PORT_A="$(free_port)"
  LINESPLAT_PORT_B="$(free_port)"
  compose_() {
    "$compose" -p linesplat-ci --podman-args="--runtime ${PODMAN_RUNTIME:-runc} --cgroup-manager=cgroupfs" \
      --podman-run-args="${limits[*]}" --profile postgres "$@"
  }
  compose_down() { compose_ down -v >/dev/null 2>&1 || true; }
  trap 'compose_down; cleanup' EXIT
  compose_ up -d postgres node-a node-b >>"$work/podman.log" 2>&1 || fail "compose up: $(tail -n 3 "$work/podman.log")"
  containers+=(linesplat-ci_postgres_1 linesplat-ci_node-a_1 linesplat-ci_node-b_1)
  # podman 4.3 cannot wait for service_healthy without systemd (podman-compose says it ignores
  # the condition); the nodes retry the database until it is up, and their checks are run here.
  healthy linesplat-ci_postgres_1
  healthy linesplat-ci_node-a_1
  healthy linesplat-ci_node-b_1
  each_serves_the_other "$LINESPLAT_PORT_A" "$LINESPLAT_PORT_B"
  echo "ok: compose's two nodes on its PostgreSQL each ran a job, each result served by the other node"
fi

echo "container stage: $((SECONDS - started)) s"
