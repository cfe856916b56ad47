#!/usr/bin/env bash
# The GPU measurement of model/BACKENDS.md in one run: the seed configuration's streaming
# step and training step (256x512, 6-frame clip) on burn's GPU backends (`bench_step
# --backend wgpu`, and `cuda` where bench_step was built with it) and on the PyTorch twin
# (`pytorch_step.py --device cuda`), alternated ROUNDS times so that load hits all of them
# alike. Prints every run's JSON line, then one table; with $OUT set, also writes the JSON
# lines to $OUT/gpu_compare.jsonl. Run by hand on a machine with a GPU, not by CI.
#
#   bash model/benches/gpu_compare.sh [ROUNDS]
#   BENCH_STEP=path/to/bench_step bash model/benches/gpu_compare.sh     # no build
#
# Environment: BACKENDS (default "wgpu cuda"; one bench_step was not built with is skipped,
# saying so), HEIGHT, WIDTH, CLIP, ITERS, TRAIN_ITERS, TORCH_DEVICE (default cuda). Without a
# GPU, as a check of the script itself: HEIGHT=64 WIDTH=128 CLIP=2 TORCH_DEVICE=cpu on lavapipe.
set -euo pipefail
cd "$(dirname "$0")/../.."
rounds=${1:-2}
height=${HEIGHT:-256}
width=${WIDTH:-512}
clip=${CLIP:-6}
iters=${ITERS:-20}
train_iters=${TRAIN_ITERS:-3}
torch_device=${TORCH_DEVICE:-cuda}
backends=${BACKENDS:-wgpu cuda}
bench=${BENCH_STEP:-}
if [ -z "$bench" ]; then
    cargo build --release --locked -p scenefilter-net -p scenefilter-train \
        --features scenefilter-net/wgpu,scenefilter-train/wgpu --bin bench_step >&2
    bench=target/release/bench_step
fi
if [ -z "${XDG_RUNTIME_DIR:-}" ] || [ ! -d "$XDG_RUNTIME_DIR" ]; then
    XDG_RUNTIME_DIR="$(mktemp -d)"
    export XDG_RUNTIME_DIR
fi
lines="$(mktemp)"
trap 'rm -f "$lines"' EXIT

# `run NAME MODE COMMAND...`: runs it, keeps its JSON last line tagged with NAME and MODE.
run() {
    local name=$1 mode=$2
    shift 2
    local out
    if ! out="$("$@" 2>&1)"; then
        echo "$name $mode: failed: $(tail -n 3 <<<"$out")" >&2
        return 0
    fi
    local json
    json="$(tail -n 1 <<<"$out")"
    echo "$json"
    python3 -c 'import json,sys; d=json.loads(sys.argv[3]); d["run"]=sys.argv[1]; d["mode"]=sys.argv[2]; print(json.dumps(d))' \
        "$name" "$mode" "$json" >>"$lines"
}

ours=()
for backend in $backends; do
    probe="$("$bench" --backend "$backend" --height 64 --width 128 --iters 1 --warmup 0 2>&1 || true)"
    if grep -q "built without" <<<"$probe"; then
        echo "bench_step has no $backend (built without its feature): skipped" >&2
    else
        ours+=("$backend")
    fi
done
for round in $(seq "$rounds"); do
    echo "== round $round" >&2
    for backend in "${ours[@]}"; do
        run "burn-$backend" step "$bench" --backend "$backend" --height "$height" --width "$width" \
            --iters "$iters" --warmup 3
        run "burn-$backend" train "$bench" --backend "$backend" --train --no-cpu-check \
            --height "$height" --width "$width" --clip "$clip" --iters "$train_iters"
    done
    run "pytorch-$torch_device" step python3 model/benches/pytorch_step.py --device "$torch_device" \
        --height "$height" --width "$width" --iters "$iters"
    run "pytorch-$torch_device" train python3 model/benches/pytorch_step.py --device "$torch_device" \
        --train --height "$height" --width "$width" --clip "$clip" --iters "$train_iters"
done
if [ -n "${OUT:-}" ]; then
    cp "$lines" "$OUT/gpu_compare.jsonl"
fi

python3 - "$lines" "$height" "$width" "$clip" <<'EOF'
import json, statistics, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
h, w, clip = sys.argv[2:5]
runs = sorted({r["run"] for r in rows})
def median(run, mode, key):
    v = [r[key] for r in rows if r["run"] == run and r["mode"] == mode and r.get(key) is not None]
    return statistics.median(v) if v else None
torch = next((r for r in runs if r.startswith("pytorch")), None)
print(f"\n{h}x{w}, seed configuration; medians over rounds")
print(f"{'run':<16} {'step ms':>10} {'train ms':>10} {'clips/s':>9} {'step / torch':>13} {'train / torch':>14}")
for run in runs:
    step, train = median(run, "step", "ms_per_frame"), median(run, "train", "ms_per_train_step")
    ts, tt = (median(torch, "step", "ms_per_frame"), median(torch, "train", "ms_per_train_step")) if torch else (None, None)
    f = lambda v: f"{v:.1f}" if v is not None else "-"
    ratio = lambda a, b: f"{a / b:.2f}" if a is not None and b else "-"
    clips = 1000.0 / train if train else None
    print(f"{run:<16} {f(step):>10} {f(train):>10} {f(clips):>9} {ratio(step, ts):>13} {ratio(train, tt):>14}")
EOF
