#!/usr/bin/env bash
# The main job on a fresh machine: build scenefilter, generate a short CARLA-like sequence
# set, convert it to a rosbag2 (MCAP) bag, start the perception node on the shipped
# weights, replay the bag into it over DDS (loopback only), record its outputs, and finish
# with a summary table (frames, latency, mIoU, AbsRel, ATE against ground truth) and a
# .rrd file for the Rerun viewer.
set -euo pipefail
source "$(dirname "$0")/lib/common.sh"

usage() {
    cat <<USAGE
Usage: launch-free-scripts/demo.sh [--short] [--out DIR] [--sequences N] [--frames N]
                                   [--height H --width W] [--rate R] [--no-rerun]
                                   [--flow-source topic|internal|auto]

  --short        a quick variant (1 sequence of 8 frames at 128x256), what CI runs
  --out DIR      where everything goes (default: out/demo)
  --sequences N  sequences of the generated test town (default 2)
  --frames N     frames per sequence (default 20)
  --height H --width W   generated camera resolution (default 256x512)
  --rate R       replay speed (default 1)
  --no-rerun     skip the .rrd (no rerun build needed)
  -v, --verbose  the processes' own logs too (info and up; RUST_LOG=... chooses yourself)
  --dataset ROOT convert sequences of an existing CARLA-layout dataset (town 10 by
                 default, --towns to choose) instead of generating them
  --towns LIST   with --dataset: the towns to convert, e.g. 2,10
  --flow-source S  the node's flow_source (default auto); internal converts a camera-only
                 bag (no /camera/optical_flow) and the node computes the flow itself

Environment: SF_PROFILE=release for an optimised build (default: dev, whose dependencies
are optimised already), SCENEFILTER_ALLOW_NETWORK=1 to let DDS leave this host,
ROS_DOMAIN_ID (default 0). As root with unshare available the whole graph runs in a
private network namespace.
USAGE
}

OUT="$SF_ROOT/out/demo"
SEQUENCES=2
FRAMES=20
HEIGHT=256
WIDTH=512
RATE=1
RERUN=1
VERBOSE=0
DATASET=""
TOWNS=10
FLOW_SOURCE=auto
while [ $# -gt 0 ]; do
    case "$1" in
        -h|--help) usage; exit 0 ;;
        --short) SEQUENCES=1; FRAMES=8; HEIGHT=128; WIDTH=256 ;;
        --out) OUT="$2"; shift ;;
        --sequences) SEQUENCES="$2"; shift ;;
        --frames) FRAMES="$2"; shift ;;
        --height) HEIGHT="$2"; shift ;;
        --width) WIDTH="$2"; shift ;;
        --rate) RATE="$2"; shift ;;
        --no-rerun) RERUN=0 ;;
        -v|--verbose) VERBOSE=1 ;;
        --dataset) DATASET="$(cd "$2" && pwd)"; shift ;;
        --towns) TOWNS="$2"; shift ;;
        --flow-source)
            case "$2" in topic|internal|auto) FLOW_SOURCE="$2" ;;
                *) echo "demo.sh: --flow-source $2: one of topic, internal, auto" >&2; exit 2 ;;
            esac
            shift ;;
        *) echo "demo.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
    shift
done

# Quiet by default: the stages, a progress line and the summary; warnings and errors of
# scenefilter's processes only (RustDDS's routine start/stop noise left out). -v shows the
# processes' info lines; a RUST_LOG of your own wins over both.
if [ -z "${RUST_LOG:-}" ]; then
    if [ "$VERBOSE" = 1 ]; then
        export RUST_LOG="info,rustdds=warn"
    else
        export RUST_LOG="warn,rustdds=off,ros2_client::distributions=error,re_chunk=error"
    fi
fi

if [ "$RERUN" = 1 ]; then export SF_FEATURES="${SF_FEATURES:+$SF_FEATURES,}scenefilter-node/rerun"; fi

# Printed once: the run re-executed in a private namespace below builds (checks) again.
[ -n "${SF_DEMO_BUILT:-}" ] || echo "== building"
sf_build synth carla_to_bag perception_node bag_replay bag_record run_summary
export SF_DEMO_BUILT=1

# Everything from here on speaks DDS: keep it in a private network namespace when we can.
sf_in_private_netns "$0" --out "$OUT" --sequences "$SEQUENCES" --frames "$FRAMES" \
    --height "$HEIGHT" --width "$WIDTH" --rate "$RATE" --towns "$TOWNS" --flow-source "$FLOW_SOURCE" \
    ${DATASET:+--dataset "$DATASET"} $([ "$RERUN" = 0 ] && echo --no-rerun) \
    $([ "$VERBOSE" = 1 ] && echo --verbose)

trap sf_cleanup EXIT
trap 'exit 130' INT TERM

rm -rf "$OUT"
mkdir -p "$OUT"
if [ -z "$DATASET" ]; then
    echo "== generating $SEQUENCES sequence(s) of $FRAMES frames at ${HEIGHT}x${WIDTH} (test town 10)"
    sf_run "$SF_BIN/synth" --out "$OUT/data" --towns 10 --sequences "$SEQUENCES" --frames "$FRAMES" \
        --height "$HEIGHT" --width "$WIDTH" --seed 2026
    DATASET="$OUT/data"
    TOWNS=10
fi
echo "== converting $DATASET (towns $TOWNS) to a bag"
# flow_source internal: a camera-only bag, as most recordings are.
FLOW_TOPICS=(/camera/optical_flow)
NO_FLOW=()
if [ "$FLOW_SOURCE" = internal ]; then FLOW_TOPICS=(); NO_FLOW=(--no-flow); fi
sf_run "$SF_BIN/carla_to_bag" "$DATASET" "$OUT/input_bag" --towns "$TOWNS" \
    --sequences "0-$((SEQUENCES - 1))" --frames "$FRAMES" --fps 10 "${NO_FLOW[@]}"

# The node pairs the replayed ground truth with its outputs: per-frame mIoU, AbsRel and
# position error in the Rerun log.
NODE_ARGS=()
if [ "$RERUN" = 1 ]; then NODE_ARGS+=(--rerun "save:$OUT/demo.rrd"); fi
NODE_ARGS+=(--ros-args
    -p flow_source:="$FLOW_SOURCE"
    -p ground_truth_segmentation_topic:=/ground_truth/segmentation
    -p ground_truth_depth_topic:=/ground_truth/depth
    -p ground_truth_odom_topic:=/ground_truth/odom)
echo "== starting perception_node and bag_record"
sf_spawn "$SF_BIN/perception_node" "${NODE_ARGS[@]}"
NODE_PID="${SF_PIDS[-1]}"
sf_spawn "$SF_BIN/bag_record" --output "$OUT/outputs" \
    /scenefilter/segmentation:sensor_msgs/msg/Image \
    /scenefilter/depth:sensor_msgs/msg/Image \
    /scenefilter/pose:geometry_msgs/msg/PoseStamped \
    /scenefilter/odom:nav_msgs/msg/Odometry \
    /diagnostics:diagnostic_msgs/msg/DiagnosticArray
RECORD_PID="${SF_PIDS[-1]}"

echo "== replaying the bag at rate $RATE"
sf_run "$SF_BIN/bag_replay" "$OUT/input_bag" --rate "$RATE" --wait-for-subscribers 120 --quiet \
    --topics /camera/image_raw "${FLOW_TOPICS[@]}" /camera/camera_info \
    /ground_truth/segmentation /ground_truth/depth /ground_truth/odom

# Let the last frames through the model, then stop the node (it finishes the frame in
# flight and flushes) and the recorder (it closes the bag).
sf_run sleep 3
kill -INT "$NODE_PID" 2>/dev/null || true
wait "$NODE_PID" 2>/dev/null || true
sf_run sleep 1
kill -INT "$RECORD_PID" 2>/dev/null || true
wait "$RECORD_PID" 2>/dev/null || true
SF_PIDS=()

echo "== summary"
"$SF_BIN/run_summary" --truth "$OUT/input_bag" --outputs "$OUT/outputs" --json "$OUT/summary.json" \
    | tee "$OUT/summary.md"
if [ "$RERUN" = 1 ]; then echo "Rerun recording: $OUT/demo.rrd (open with: rerun $OUT/demo.rrd)"; fi
echo "Outputs bag: $OUT/outputs; input bag: $OUT/input_bag"
