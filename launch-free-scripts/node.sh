#!/usr/bin/env bash
# Starts the scenefilter perception node alone, with the environment a ROS 2 graph on this
# host needs; arguments pass through to perception_node.
set -euo pipefail
source "$(dirname "$0")/lib/common.sh"

if [ "${1:-}" = --help ] || [ "${1:-}" = -h ]; then
    cat <<USAGE
Usage: launch-free-scripts/node.sh [perception_node arguments...]

Runs perception_node (building it first) with ROS_DOMAIN_ID=${ROS_DOMAIN_ID} and DDS
discovery restricted to this host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST). Set
SCENEFILTER_ALLOW_NETWORK=1 to talk to other hosts, SF_PROFILE=release for an optimised build,
SF_FEATURES=rerun for Rerun logging. Example:
  launch-free-scripts/node.sh --ros-args -p output_size:=input -r /camera/image_raw:=/cam/image

perception_node's own options:
USAGE
    sf_build perception_node >/dev/null 2>&1 && "$SF_BIN/perception_node" --help || true
    exit 0
fi

sf_build perception_node
trap sf_cleanup EXIT
trap 'exit 130' INT TERM
sf_spawn "$SF_BIN/perception_node" "$@"
wait "${SF_PIDS[0]}"
