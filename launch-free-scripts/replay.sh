#!/usr/bin/env bash
# Replays a rosbag2 bag (MCAP or sqlite3) with bag_replay, with the environment a ROS 2
# graph on this host needs; arguments pass through to bag_replay.
set -euo pipefail
source "$(dirname "$0")/lib/common.sh"

if [ "${1:-}" = --help ] || [ "${1:-}" = -h ] || [ $# = 0 ]; then
    cat <<USAGE
Usage: launch-free-scripts/replay.sh BAG [bag_replay arguments...]

Runs bag_replay (building it first) with ROS_DOMAIN_ID=${ROS_DOMAIN_ID} and DDS discovery
restricted to this host. Set SCENEFILTER_ALLOW_NETWORK=1 to talk to other hosts. Examples:
  launch-free-scripts/replay.sh out/demo/bag --rate 2 --loop --clock
  launch-free-scripts/replay.sh out/demo/bag --info

bag_replay's own options:
USAGE
    sf_build bag_replay >/dev/null 2>&1 && "$SF_BIN/bag_replay" --help || true
    exit 0
fi

sf_build bag_replay
trap sf_cleanup EXIT
trap 'exit 130' INT TERM
sf_spawn "$SF_BIN/bag_replay" "$@"
wait "${SF_PIDS[0]}"
