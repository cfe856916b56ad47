#!/usr/bin/env bash
# Frames received of FRAMES per output by a default rclpy/Fast DDS subscriber (rclpy_peer.py
# `count`: sensor-data QoS for the images, every output at once) from perception_node on
# random tiny weights at 256x128, for each camera size (output_size:=input above 256x128),
# image_spacing and depth_encoding given. Counts, not timings. One JSON line per run.
#
# Usage: bash node/tests/interop/delivery_counts.sh [FRAMES] [SIZES] [SPACINGS] [ENCODINGS]
#   e.g. delivery_counts.sh 20 "256x128 512x256 1024x512" "0 0.004" "32FC1 16UC1"
# Needs root (unshare -n), target/debug/perception_node and tests/.venv-jazzy.
set -euo pipefail
cd "$(dirname "$0")/../../.."
frames="${1:-20}"
sizes="${2:-256x128 512x256 1024x512}"
spacings="${3:-0 0.004}"
encodings="${4:-32FC1 16UC1}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_LOCALHOST_ONLY=1 ROS_DOMAIN_ID=97
node_bin="${NODE_BIN:-target/debug/perception_node}"
python="${JAZZY_PYTHON:-tests/.venv-jazzy/bin/python}"
for size in $sizes; do
    w="${size%x*}" h="${size#*x}"
    out=model
    [ "$size" = 256x128 ] || out=input
    for spacing in $spacings; do
        for enc in $encodings; do
            unshare -n bash -c '
                ip link set lo up
                "$1" --random-weights --input-width 256 --input-height 128 --ros-args \
                    -p output_size:="$2" -p image_spacing:="$3" -p depth_encoding:="$4" \
                    >/dev/null 2>/tmp/delivery_node.log &
                node=$!
                "$5" node/tests/interop/rclpy_peer.py count "$6" "$7" "$8" "$4" \
                    | sed "s/^{/{\"image_spacing\": $3, \"output_size\": \"$2\", /"
                kill -INT $node; wait $node || true
            ' _ "$node_bin" "$out" "$spacing" "$enc" "$python" "$frames" "$w" "$h"
        done
    done
done
