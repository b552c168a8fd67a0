#!/usr/bin/env bash
# Builds and runs the GPU vs CPU bench (benches/gpu.rs) and prints its table: ms per iteration
# at 512 px / 100 strokes, and batched throughput with 1, 4 and 16 concurrent jobs.
# On a machine with a real GPU (Vulkan driver installed), from the repository root:
#   bash scripts/gpu-bench.sh
# On a machine that cannot build it (no Rust, no crates.io), run a bench binary built
# elsewhere instead: LINESPLAT_BENCH_BIN=path/to/gpu-bench bash scripts/gpu-bench.sh
# (scripts/gpu-bench-kit.sh builds one, with the Vulkan loader and a run.sh beside it).
# Knobs: LINESPLAT_BENCH_ITERS (default here 30), LINESPLAT_BENCH_SIZE, LINESPLAT_BENCH_STROKES,
# LINESPLAT_BENCH_JOBS, LINESPLAT_BENCH_CPU=0 (skip the CPU rows). Time-boxed to 5 minutes
# (build and run); the CLI and service features are left out of the build.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export LINESPLAT_BENCH_ITERS="${LINESPLAT_BENCH_ITERS:-30}"
if [[ -n "${LINESPLAT_BENCH_BIN:-}" ]]; then
  if [[ ! -x "$LINESPLAT_BENCH_BIN" ]]; then
    echo "gpu-bench.sh: LINESPLAT_BENCH_BIN=$LINESPLAT_BENCH_BIN is not an executable file" >&2
    exit 2
  fi
  exec timeout 295 "$LINESPLAT_BENCH_BIN"
fi
timeout 295 cargo bench --no-default-features --features gpu --bench gpu
