#!/usr/bin/env bash
# The demo graph on a dataset in the lab's CARLA layout (ROOT/TownXX/seq_NNNN/...): convert
# sequences to a bag, run the node on the shipped weights, replay, record, summarise.
set -euo pipefail
if [ $# = 0 ] || [ "$1" = --help ] || [ "$1" = -h ]; then
    cat <<USAGE
Usage: launch-free-scripts/replay_carla.sh DATASET_ROOT [--towns 10] [--sequences N] [--frames N]
                                           [--out DIR] [--rate R] [--no-rerun]

Converts the first N sequences (default 2) of the given towns (default 10, the test town)
of DATASET_ROOT to an MCAP bag, then runs the same graph as demo.sh (see demo.sh --help).
USAGE
    exit 0
fi
root="$1"
shift
exec bash "$(dirname "$0")/demo.sh" --dataset "$root" --out "${SF_OUT:-out/replay_carla}" "$@"
