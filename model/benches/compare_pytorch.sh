#!/usr/bin/env bash
# Side-by-side timing of a streaming step (256x512, batch 1) of scenefilter and its PyTorch
# twin on this machine: bench_step (burn step, fast path with and without Winograd) and
# pytorch_step.py, alternated ROUNDS times at 1 and 2 threads, so load hits both alike. Run by
# hand (needs `pip install torch`), not by CI. Prints one line per run and the ratios.
#
#   bash model/benches/compare_pytorch.sh [ROUNDS] [ITERS]
#   BENCH_STEP=path/to/bench_step bash model/benches/compare_pytorch.sh   # no build
set -euo pipefail
cd "$(dirname "$0")/../.."
rounds=${1:-2}
iters=${2:-20}
bench=${BENCH_STEP:-}
if [ -z "$bench" ]; then
    # The same feature set as the tests and the node (shares their release artifacts).
    cargo build --release --locked --workspace --features scenefilter-node/rerun --bin bench_step >&2
    bench=target/release/bench_step
fi
json_field() { python3 -c "import json,sys; print(round(json.loads(sys.stdin.read().strip().splitlines()[-1])['$1'] or 0, 1))"; }

printf '%-8s %-6s %12s %12s %12s %12s %10s\n' round threads burn_ms im2col_ms fast_ms pytorch_ms fast/torch
for round in $(seq "$rounds"); do
    for threads in 1 2; do
        ours=$(RAYON_NUM_THREADS=$threads "$bench" --iters "$iters" --warmup 2 2>/dev/null | tail -1)
        theirs=$(python3 model/benches/pytorch_step.py --threads "$threads" --iters "$iters" 2>/dev/null | tail -1)
        burn=$(json_field burn_ms_per_frame <<<"$ours")
        im2col=$(json_field im2col_ms_per_frame <<<"$ours")
        fast=$(json_field ms_per_frame <<<"$ours")
        torch=$(json_field ms_per_frame <<<"$theirs")
        ratio=$(python3 -c "print(f'{$fast / $torch:.2f}')")
        printf '%-8s %-6s %12s %12s %12s %12s %10s\n' "$round" "$threads" "$burn" "$im2col" "$fast" "$torch" "$ratio"
    done
done
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
