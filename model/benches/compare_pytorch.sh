#!/usr/bin/env bash
# Side-by-side timing of scenefilter's CPU engine and its PyTorch twin on this machine (256x512,
# batch 1, seed network): the streaming step (bench_step: CPU engine with and without
# Winograd, burn's step; pytorch_step.py) and the training step on a 6-frame clip
# (bench_step --train --cpu-only; pytorch_step.py --train, batched over the clip, and
# --train --per-frame, stepping frame by frame), alternated ROUNDS times so load hits every
# side alike, with the load average (`uptime`) beside each round. Compare against the faster
# PyTorch form. Run by hand on an idle machine (needs torch: `pip install torch`), not by CI.
#
#   bash model/benches/compare_pytorch.sh [ROUNDS] [ITERS] [TRAIN_ITERS]
#   BENCH_STEP=path/to/bench_step PYTHON=venv/bin/python bash model/benches/compare_pytorch.sh
#   HEIGHT=32 WIDTH=64 bash model/benches/compare_pytorch.sh 1 1 1     # a quick check it runs
#
# Environment: THREADS (default "2"; e.g. "1 2"), HEIGHT, WIDTH, CLIP (frames, default 6).
set -euo pipefail
cd "$(dirname "$0")/../.."
rounds=${1:-2}
iters=${2:-20}
train_iters=${3:-3}
threads_list=${THREADS:-2}
python=${PYTHON:-python3}
size=(--height "${HEIGHT:-256}" --width "${WIDTH:-512}")
clip=${CLIP:-6}
bench=${BENCH_STEP:-}
if [ -z "$bench" ]; then
    # The same feature set as the tests and the node (shares their release artifacts).
    cargo build --release --locked --workspace --features scenefilter-node/rerun --bin bench_step >&2
    bench=target/release/bench_step
fi
# The last line of a run is its JSON object; FIELD of it, in ms rounded to 0.1 (0 when null).
json_field() { python3 -c "import json,sys; print(round(json.loads(sys.stdin.read().strip().splitlines()[-1])['$1'] or 0, 1))"; }
ratio() { python3 -c "print(f'{$1 / min($2, ${3:-$2}):.2f}')"; }
load() { uptime | sed 's/.*load average: /load /'; }

for round in $(seq "$rounds"); do
    echo "== round $round, $(load)"
    printf '%-7s %-8s %10s %10s %10s %11s %10s\n' threads what burn_ms im2col_ms cpu_ms pytorch_ms cpu/torch
    for threads in $threads_list; do
        ours=$(RAYON_NUM_THREADS=$threads "$bench" "${size[@]}" --iters "$iters" --warmup 2 2>/dev/null | tail -1)
        theirs=$("$python" model/benches/pytorch_step.py "${size[@]}" --threads "$threads" --iters "$iters" 2>/dev/null | tail -1)
        cpu=$(json_field ms_per_frame <<<"$ours")
        torch=$(json_field ms_per_frame <<<"$theirs")
        printf '%-7s %-8s %10s %10s %10s %11s %10s\n' "$threads" step "$(json_field burn_ms_per_frame <<<"$ours")" \
            "$(json_field im2col_ms_per_frame <<<"$ours")" "$cpu" "$torch" "$(ratio "$cpu" "$torch")"
    done
    echo "   $(load)"
    printf '%-7s %-8s %10s %16s %16s %10s\n' threads what cpu_ms torch_batched_ms torch_frames_ms cpu/best
    for threads in $threads_list; do
        common=("${size[@]}" --clip "$clip" --iters "$train_iters" --warmup 1)
        ours=$(RAYON_NUM_THREADS=$threads "$bench" --train --cpu-only "${common[@]}" 2>/dev/null | tail -1)
        batched=$("$python" model/benches/pytorch_step.py --train "${common[@]}" --threads "$threads" 2>/dev/null | tail -1)
        frames=$("$python" model/benches/pytorch_step.py --train --per-frame "${common[@]}" --threads "$threads" 2>/dev/null | tail -1)
        cpu=$(json_field ms_per_train_step <<<"$ours")
        tb=$(json_field ms_per_train_step <<<"$batched")
        tf=$(json_field ms_per_train_step <<<"$frames")
        printf '%-7s %-8s %10s %16s %16s %10s\n' "$threads" train "$cpu" "$tb" "$tf" "$(ratio "$cpu" "$tb" "$tf")"
        echo "   peak RSS MB: cpu engine $(json_field peak_rss_mb <<<"$ours"), torch batched $(json_field peak_rss_mb <<<"$batched"), torch per frame $(json_field peak_rss_mb <<<"$frames")"
    done
    echo "   $(load)"
done
