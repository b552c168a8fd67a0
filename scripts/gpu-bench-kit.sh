#!/usr/bin/env bash
# Packs the GPU checks for a machine that can run them but not build them (a GPU host with no
# Rust toolchain and no network, such as the lent device machines of this project):
#   gpu-bench   benches/gpu.rs: ms per iteration GPU vs CPU, batched throughput (1, 4, 16 jobs)
#   gpu-tests   tests/gpu/: naga, layouts, GPU vs CPU images, gradients, batches, fits, limits
#   linesplat   the CLI, for `vectorize --backend gpu` on the shipped example
# (release builds, stripped), the Vulkan loader's Debian package where apt-get can fetch it,
# and run.sh, which unpacks the loader only where none is installed, points Vulkan at the
# NVIDIA driver where its manifest sits in /usr/local/nvidia, and runs all three.
#   bash scripts/gpu-bench-kit.sh [DIR]      (default DIR: .gpu-kit, git-ignored)
# then on the GPU machine, from the repository root: bash DIR/run.sh [bench|tests|fit|all]
# The kit is built for this machine's processor and C library (x86-64 glibc here).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
dir="${1:-.gpu-kit}"
mkdir -p "$dir"
# One build of the three targets, default features (as CI builds them); their paths from
# cargo's artifact messages (the test binary's name has a hash).
cargo build --release --bin linesplat --bench gpu --test gpu --message-format=json 2>/dev/null |
  python3 -c 'import json, sys
names = {("bin", "linesplat"): "linesplat", ("bench", "gpu"): "gpu-bench", ("test", "gpu"): "gpu-tests"}
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") != "compiler-artifact" or not m.get("executable"):
        continue
    key = (m["target"]["kind"][0], m["target"]["name"])
    if key in names:
        print(names[key], m["executable"])' > "$dir/artifacts.txt"
for want in linesplat gpu-bench gpu-tests; do
  src=$(awk -v w="$want" '$1 == w {print $2}' "$dir/artifacts.txt")
  if [[ -z "$src" ]]; then
    echo "gpu-bench-kit.sh: cargo built no $want (see cargo build --release --bench gpu --test gpu)" >&2
    exit 1
  fi
  cp "$src" "$dir/$want"
  strip "$dir/$want" 2>/dev/null || true
done
rm -f "$dir/artifacts.txt" "$dir"/*.deb
# What the binaries need of the C library, for run.sh to compare with the machine's.
{
  echo "built $(date -u +%FT%TZ) from $(git rev-parse --short HEAD 2>/dev/null || echo '?') on $(uname -m)"
  echo "needs $(cat "$dir"/linesplat "$dir"/gpu-bench "$dir"/gpu-tests | grep -ao 'GLIBC_[0-9.]*' | sort -uV | tail -1)"
} > "$dir/kit-info.txt"
if command -v apt-get >/dev/null; then
  (cd "$dir" && apt-get -o APT::Sandbox::User=root download libvulkan1 >/dev/null) ||
    echo "gpu-bench-kit.sh: apt-get could not fetch libvulkan1; the GPU machine must have a Vulkan loader" >&2
fi
cat > "$dir/run.sh" <<'RUN'
#!/usr/bin/env bash
# Runs the packed GPU checks (made by scripts/gpu-bench-kit.sh), from the repository root:
#   bash .gpu-kit/run.sh [bench|tests|fit|all]     (default all)
# bench: the bench's table (knobs of scripts/gpu-bench.sh); tests: tests/gpu/ but the one
# that runs the CLI by its build-time path; fit: vectorize examples/drawing.png on gpu and cpu
# (SVGs into $OUT, or /tmp). Each part is time-boxed.
set -uo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
what="${1:-all}"
if ! ldconfig -p | grep -q 'libvulkan\.so\.1'; then
  for f in "$here"/*.deb; do
    [[ -e "$f" ]] && dpkg -x "$f" /
  done
  ldconfig
fi
nv=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
if [[ -z "${VK_DRIVER_FILES:-}" && -e "$nv" ]]; then
  export VK_DRIVER_FILES="$nv"
fi
cat "$here/kit-info.txt"
echo "this machine: $(ldd --version 2>/dev/null | head -1)"
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
export LINESPLAT_BENCH_ITERS="${LINESPLAT_BENCH_ITERS:-30}"
rc=0
if [[ "$what" == bench || "$what" == all ]]; then
  echo "== bench"
  timeout 295 "$here/gpu-bench" || rc=1
fi
if [[ "$what" == tests || "$what" == all ]]; then
  echo "== tests/gpu/"
  timeout 295 "$here/gpu-tests" --skip cli_backend_flag || rc=1
fi
if [[ "$what" == fit || "$what" == all ]]; then
  out="${OUT:-/tmp}"
  mkdir -p "$out"
  for backend in gpu cpu; do
    echo "== vectorize examples/drawing.png --backend $backend"
    start=$(date +%s%N)
    timeout 120 "$here/linesplat" vectorize examples/drawing.png --backend "$backend" \
      -o "$out/drawing-$backend.svg" --json "$out/drawing-$backend.json" || rc=1
    echo "wall $((($(date +%s%N) - start) / 1000000)) ms"
  done
fi
exit $rc
RUN
chmod +x "$dir/run.sh" "$dir"/gpu-bench "$dir"/gpu-tests "$dir"/linesplat
du -sh "$dir"
ls -l "$dir"
