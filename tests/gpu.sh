#!/usr/bin/env bash
# The GPU backend checks without a GPU: Mesa's lavapipe (Debian
# `mesa-vulkan-drivers`, a Vulkan driver on the CPU) stands in for the GPU. Builds
# scenefilter-net and bench_step with the `wgpu` feature, runs the wgpu-vs-CPU agreement tests
# (model/net/tests/gpu_agreement.rs), data-parallel training on two wgpu devices
# (model/train/tests/data_parallel.rs) and `bench_step --backend wgpu` at 64x128, a streaming step
# and a training step, and fails unless `max_abs_diff_vs_cpu <= 1e-3` and
# `max_rel_loss_diff_vs_cpu <= 1e-3`. On a machine with a GPU the same script tests that GPU
# (wgpu's default adapter; CUBECL_WGPU_DEFAULT_DEVICE=Cpu picks lavapipe instead).
#
# Usage: bash tests/gpu.sh   (as root on Debian it installs mesa-vulkan-drivers itself)
set -euo pipefail
cd "$(dirname "$0")/.."
start=$(date +%s)
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"

# A Vulkan driver, installed while the network is reachable (before any `unshare -n`).
if ! ls /usr/share/vulkan/icd.d/*.json >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mesa-vulkan-drivers >/dev/null
    else
        echo "gpu.sh: no Vulkan driver (/usr/share/vulkan/icd.d is empty): install mesa-vulkan-drivers" >&2
        exit 1
    fi
fi
# Without it the Vulkan loader prints (harmless) "XDG_RUNTIME_DIR is invalid" lines.
if [ -z "${XDG_RUNTIME_DIR:-}" ] || [ ! -d "$XDG_RUNTIME_DIR" ]; then
    XDG_RUNTIME_DIR="$(mktemp -d)"
    export XDG_RUNTIME_DIR
fi

FEATURES=scenefilter-net/wgpu,scenefilter-train/wgpu
cargo build --locked -p scenefilter-net -p scenefilter-train --features "$FEATURES" \
    --test gpu_agreement --test data_parallel --bin bench_step
built=$(date +%s)
echo "gpu.sh: built in $(( built - start )) s"

# The same packages as the build above: another selection unifies dependency features
# differently and rebuilds most of them (measured: 14.5 min for `-p scenefilter-net` alone).
cargo test --locked --offline -p scenefilter-net -p scenefilter-train --features "$FEATURES" \
    --test gpu_agreement \
    -- --nocapture --test-threads 1
# Only the wgpu tests of data_parallel (its CPU tests run in tests/run.sh).
cargo test --locked --offline -p scenefilter-net -p scenefilter-train --features "$FEATURES" \
    --test data_parallel \
    -- --test-threads 1 wgpu

# bench_step's last line is its JSON; `check FILE KEY` fails unless KEY <= 1e-3 there.
check() {
    python3 - "$1" "$2" <<'EOF'
import json, sys
line = open(sys.argv[1]).read().strip().splitlines()[-1]
value = json.loads(line)[sys.argv[2]]
print(f"gpu.sh: {sys.argv[2]} = {value} (backend {json.loads(line)['backend']})")
sys.exit(0 if value is not None and value <= 1e-3 else 1)
EOF
}
out="$(mktemp -d)"
"${CARGO_TARGET_DIR:-target}/debug/bench_step" --backend wgpu --height 64 --width 128 --iters 5 --warmup 1 \
    | tee "$out/step.txt"
check "$out/step.txt" max_abs_diff_vs_cpu
"${CARGO_TARGET_DIR:-target}/debug/bench_step" --backend wgpu --train --height 64 --width 128 --clip 2 --iters 2 \
    | tee "$out/train.txt"
check "$out/train.txt" max_rel_loss_diff_vs_cpu
rm -rf "$out"
echo "gpu.sh: passed in $(( $(date +%s) - start )) s (build $(( built - start )) s)"
