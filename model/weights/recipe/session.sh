#!/usr/bin/env bash
# One session of the long training run behind the shipped weights. The run lives in the
# repository (model/weights/run/: its config, its tables and its latest checkpoint, weights
# plus Adam state), so a run is not limited to one sitting: each session regenerates the data
# (deterministic), resumes the run for its share of time, writes the new state back, scores it
# on the test towns and redraws the curves. Commit model/weights/run/ afterwards; the next
# session goes on from there.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/../../.." && pwd)"
RECIPE="$ROOT/model/weights/recipe"
RUN_KEPT="$ROOT/model/weights/run"

usage() {
    cat <<USAGE
Usage: model/weights/recipe/session.sh [--minutes M] [--data DIR] [--work DIR]
                                       [--new-stage CONFIG.json] [--no-eval]
                                       [--lr LR] [--internal-flow-fraction F]
                                       [--class-weights "[w0, w1, ...]"] [--size HxW]

  --minutes M          train for at most M minutes this session (default 60); the run
                       stops after the step that passes it, with a checkpoint
  --data DIR           where the generated data sets go (default: \$SCENEFILTER_DATA, else
                       ~/.cache/scenefilter/data); regenerated only when the recipe changed
  --work DIR           scratch run directory (default: DIR/run-work)
  --new-stage CONFIG   start a new run from CONFIG, initialised from the kept run's latest
                       weights (or from the shipped weights when no run is kept yet)
  --no-eval            skip the test-town scores after training
  --lr LR              from this session on, train the kept run at learning rate LR (written
                       into model/weights/run/config.json, so the change is committed with
                       the run; Adam's moments carry over)
  --internal-flow-fraction F
                       likewise for the share of clips trained on the node's estimated flow
  --class-weights W    likewise for the cross-entropy class weights (a JSON list, one per
                       class, as recipe/class_weights.py prints them for the current data)
  --size HxW           likewise for the training input size (e.g. 256x512: the run goes on at
                       the seed's size with its weights and Adam's moments, which do not
                       depend on the image size)

Steps: build (release) -> data (recipe/data.sh) -> train --resume (or start) ->
write model/weights/run/ back -> evaluate on the test towns -> train --plot.
USAGE
}

MINUTES=60
DATA="${SCENEFILTER_DATA:-$HOME/.cache/scenefilter/data}"
WORK=""
NEW_STAGE=""
EVAL=1
SET_LR=""
SET_FLOW=""
SET_WEIGHTS=""
SET_SIZE=""
while [ $# -gt 0 ]; do
    case "$1" in
        -h|--help) usage; exit 0 ;;
        --minutes) MINUTES="$2"; shift ;;
        --data) DATA="$2"; shift ;;
        --work) WORK="$2"; shift ;;
        --new-stage) NEW_STAGE="$(cd "$(dirname "$2")" && pwd)/$(basename "$2")"; shift ;;
        --no-eval) EVAL=0 ;;
        --lr) SET_LR="$2"; shift ;;
        --internal-flow-fraction) SET_FLOW="$2"; shift ;;
        --class-weights) SET_WEIGHTS="$2"; shift ;;
        --size) SET_SIZE="$2"; shift ;;
        *) echo "session.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
    shift
done
WORK="${WORK:-$DATA/run-work}"
if [ -n "$NEW_STAGE" ] && [ -n "$SET_LR$SET_FLOW$SET_WEIGHTS$SET_SIZE" ]; then
    echo "session.sh: --lr, --internal-flow-fraction, --class-weights and --size change a kept run; a new stage takes them from its CONFIG" >&2
    exit 2
fi
BIN="$ROOT/target/release"
step() { printf '\n== %s (%s)\n' "$1" "$(date -u +%H:%M:%S)"; }

step "build"
(cd "$ROOT" && cargo build --release --locked -p scenefilter-train --bin synth --bin train --bin evaluate)

step "data"
bash "$RECIPE/data.sh" "$DATA"

# The scratch run: the kept run copied out, or a new one.
rm -rf "$WORK"
if [ -n "$NEW_STAGE" ]; then
    if [ -f "$RUN_KEPT/checkpoints/latest.json" ]; then
        # The finished stage's tables stay in the repository (small), its checkpoint does not.
        mkdir -p "$ROOT/model/weights/run-history"
        n=$(find "$ROOT/model/weights/run-history" -mindepth 1 -maxdepth 1 | wc -l)
        archive="$ROOT/model/weights/run-history/$(printf '%02d' $((n + 1)))"
        mkdir -p "$archive"
        cp "$RUN_KEPT"/*.csv "$RUN_KEPT/config.json" "$archive/"
        latest=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["name"])' \
            "$RUN_KEPT/checkpoints/latest.json")
        init="$RUN_KEPT/checkpoints/$latest/model.bpk"
    else
        init="$ROOT/model/weights/scenefilter_default.bpk"
    fi
    step "train: new stage $(basename "$NEW_STAGE") from $init"
    "$BIN/train" --config "$NEW_STAGE" --data "$DATA/train" --init "$init" --out "$WORK" \
        --max-minutes "$MINUTES" --quiet
elif [ -f "$RUN_KEPT/checkpoints/latest.json" ]; then
    step "train: resume the kept run for $MINUTES min"
    mkdir -p "$(dirname "$WORK")"
    cp -r "$RUN_KEPT" "$WORK"
    if [ -n "$SET_LR$SET_FLOW$SET_WEIGHTS$SET_SIZE" ]; then
        python3 - "$WORK/config.json" "$SET_LR" "$SET_FLOW" "$SET_WEIGHTS" "$SET_SIZE" <<'PY'
import json, re, sys
path, lr, flow, weights, size = sys.argv[1:]
config = json.load(open(path))
for key, value in (("lr", lr), ("internal_flow_fraction", flow)):
    if value:
        print(f"session.sh: {key} {config[key]} -> {float(value)}")
        config[key] = float(value)
if weights:
    new = [float(w) for w in json.loads(weights)]
    old = config["loss"]["class_weights"]
    if len(new) != len(old):
        sys.exit(f"session.sh: --class-weights has {len(new)} weights, the run has {len(old)} classes")
    print(f"session.sh: class_weights {old} -> {new}")
    config["loss"]["class_weights"] = new
if size:
    match = re.fullmatch(r"(\d+)x(\d+)", size)
    if not match or min(map(int, match.groups())) < 16:
        sys.exit(f"session.sh: --size {size!r} is not HEIGHTxWIDTH (e.g. 256x512)")
    height, width = map(int, match.groups())
    print(f"session.sh: size {config['height']}x{config['width']} -> {height}x{width}")
    config["height"], config["width"] = height, width
json.dump(config, open(path, "w"), indent=2)
PY
    fi
    "$BIN/train" --resume "$WORK" --data "$DATA/train" --max-minutes "$MINUTES" --quiet
else
    echo "session.sh: no run kept in $RUN_KEPT; start one with --new-stage $RECIPE/<stage>.json" >&2
    exit 2
fi

step "keep: the run's state back into model/weights/run/"
latest=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["name"])' \
    "$WORK/checkpoints/latest.json")
rm -rf "$RUN_KEPT.new"
mkdir -p "$RUN_KEPT.new/checkpoints"
cp "$WORK/config.json" "$RUN_KEPT.new/"
for table in steps.csv metrics.csv evaluations.csv; do
    [ -f "$WORK/$table" ] && cp "$WORK/$table" "$RUN_KEPT.new/"
done
cp -r "$WORK/checkpoints/$latest" "$RUN_KEPT.new/checkpoints/"
cp "$WORK/checkpoints/latest.json" "$RUN_KEPT.new/checkpoints/"
# The run's data root is this machine's; the next session passes its own.
python3 - "$RUN_KEPT.new/config.json" <<'PY'
import json, sys
path = sys.argv[1]
config = json.load(open(path))
config["data"] = "DATA"
json.dump(config, open(path, "w"), indent=2)
PY
rm -rf "$RUN_KEPT.old"
[ -d "$RUN_KEPT" ] && mv "$RUN_KEPT" "$RUN_KEPT.old"
mv "$RUN_KEPT.new" "$RUN_KEPT"
rm -rf "$RUN_KEPT.old"

if [ "$EVAL" = 1 ]; then
    weights="$RUN_KEPT/checkpoints/$latest/model.bpk"
    read -r height width < <(python3 -c 'import json,sys; c=json.load(open(sys.argv[1])); print(c["height"], c["width"])' \
        "$RUN_KEPT/config.json")
    for set in test_in_style test_heldout; do
        step "evaluate $latest on $set at ${height}x${width}"
        "$BIN/evaluate" --data "$DATA/$set" --split test --weights "$weights" \
            --height "$height" --width "$width" \
            --clip-frames 20 --clip-stride 20 --stats-clips 16 \
            --out "$DATA/eval/$set" --log "$RUN_KEPT/evaluations.csv" --label "$set"
        cp "$DATA/eval/$set/grid.png" "$ROOT/model/weights/pictures/grid_$set.png"
        cp "$DATA/eval/$set/report.json" "$RUN_KEPT/report_$set.json"
    done
fi

step "plot"
"$BIN/train" --plot "$RUN_KEPT"
cp "$RUN_KEPT/plots/"*.png "$ROOT/model/weights/pictures/" 2>/dev/null || true
rm -rf "$RUN_KEPT/plots"
echo "session.sh: done; commit model/weights/run/ and model/weights/pictures/"
