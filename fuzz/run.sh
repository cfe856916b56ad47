#!/usr/bin/env bash
# Runs one fuzz target for a while with the limits used for the figures in README.md.
#   fuzz/run.sh TARGET [SECONDS]        (default 600)
# The binary must be built first (see README.md); extra libFuzzer flags go in $FUZZ_FLAGS,
# a larger single-allocation limit in $MALLOC_LIMIT_MB (default 1024).
# Evolved corpus: fuzz/corpus/TARGET (ignored by git), seeds: fuzz/seeds/TARGET, crashes:
# fuzz/artifacts/TARGET/, log: fuzz/logs/TARGET.log (ignored by git).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
target=${1:?usage: fuzz/run.sh TARGET [SECONDS]}
secs=${2:-600}
triple=x86_64-unknown-linux-gnu
bin="$here/target/$triple/release/$target"
[[ -x "$bin" ]] || { echo "no built binary for $target (see fuzz/README.md)" >&2; exit 2; }
mkdir -p "$here/corpus/$target" "$here/artifacts/$target" "$here/logs"
# Decoders that read files by path write them here: a tmpfs keeps that fast.
export TMPDIR=${TMPDIR:-/dev/shm}
nice -n "${NICE:-15}" "$bin" "$here/corpus/$target" "$here/seeds/$target" \
    -max_total_time="$secs" -rss_limit_mb=2048 -malloc_limit_mb="${MALLOC_LIMIT_MB:-1024}" -timeout=10 \
    -print_final_stats=1 -artifact_prefix="$here/artifacts/$target/" ${FUZZ_FLAGS:-} \
    2>&1 | tee "$here/logs/$target.log"
