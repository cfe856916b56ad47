#!/usr/bin/env bash
# The test command of scenefilter (README.md): installs what the tests need, builds them
# while the network is still reachable, then runs the whole suite inside a private network
# namespace whose only interface is loopback, so no DDS participant can reach the LAN.
#
# Usage: bash tests/run.sh [extra cargo test arguments, e.g. -p scenefilter-msgs]
set -euo pipefail
cd "$(dirname "$0")/.."

export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_LOCALHOST_ONLY=1
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"

# Independent implementations the tests compare against (PyPI).
python3 -m pip install --quiet --disable-pip-version-check -r tests/requirements.txt
# ROS 2 Jazzy itself (rclpy, rcl, Fast DDS wheels) in a venv of its own, for the rclpy graph
# beside the node (node/tests/node_rclpy.rs): 255 MB, about 40 s from an empty pip cache.
JAZZY_VENV=tests/.venv-jazzy
[ -x "$JAZZY_VENV/bin/python" ] || python3 -m venv "$JAZZY_VENV"
"$JAZZY_VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
    -r tests/requirements-jazzy.txt

cargo fetch --locked
# Rerun logging is opt-in for users (heavy to build) but always tested.
FEATURES="${SCENEFILTER_TEST_FEATURES:-scenefilter-node/rerun}"
cargo test --workspace --locked --features "$FEATURES" --no-run "$@"

if [ "$(id -u)" = 0 ] && command -v unshare >/dev/null; then
    exec unshare -n bash -c 'ip link set lo up && exec "$@"' _ \
        env SCENEFILTER_PRIVATE_NETNS=1 cargo test --workspace --locked --offline --features "$FEATURES" "$@"
else
    # Tests that speak DDS re-run themselves under `unshare -n` and fail clearly without it.
    exec cargo test --workspace --locked --offline --features "$FEATURES" "$@"
fi
