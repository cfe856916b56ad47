# Shared by the launch-free scripts: the ROS 2 environment of a graph on this host, the
# binaries, and cleaning up every process a script started.
#
# Sourced, not run. Sets: SF_ROOT, SF_BIN (the folder of the built binaries), and
# functions sf_build, sf_spawn, sf_run, sf_cleanup.
#
# SF_BIN=DIR uses the binaries in DIR; SF_NO_BUILD=1 skips building (the binaries must be
# there already: what the Rust test of the scripts does, under a running `cargo test`).

SF_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
SF_PROFILE="${SF_PROFILE:-dev}"
if [ -z "${SF_BIN:-}" ]; then
    if [ "$SF_PROFILE" = dev ]; then SF_BIN="$SF_ROOT/target/debug"; else SF_BIN="$SF_ROOT/target/$SF_PROFILE"; fi
fi

# Keep DDS on loopback unless the user asks otherwise (SCENEFILTER_ALLOW_NETWORK=1).
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-0}"
if [ "${SCENEFILTER_ALLOW_NETWORK:-0}" != 1 ]; then
    export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
    export ROS_LOCALHOST_ONLY=1
fi
# Logging: each binary's default filter leaves out RustDDS's routine start/stop noise and
# keeps dependencies to warnings (scenefilter_node::logging); RUST_LOG replaces it.

SF_PIDS=()

# sf_build BIN... : builds the named binaries of the workspace (features from SF_FEATURES).
sf_build() {
    if [ "${SF_NO_BUILD:-0}" = 1 ]; then
        local b
        for b in "$@"; do
            [ -x "$SF_BIN/$b" ] || { echo "SF_NO_BUILD=1 but $SF_BIN/$b is not built" >&2; return 1; }
        done
        return 0
    fi
    local args=()
    for b in "$@"; do args+=(--bin "$b"); done
    # Inside a private namespace only loopback is reachable: build from what is fetched.
    (cd "$SF_ROOT" && cargo build ${SCENEFILTER_PRIVATE_NETNS:+--offline} --profile "$SF_PROFILE" \
        ${SF_FEATURES:+--features "$SF_FEATURES"} "${args[@]}")
}

# sf_spawn CMD... : starts CMD in the background and remembers it for sf_cleanup.
sf_spawn() {
    "$@" &
    SF_PIDS+=("$!")
}

# sf_run CMD... : runs CMD to its end like a foreground command, but as a background job
# the shell waits for, so a SIGINT or SIGTERM to the script is handled at once (the trap
# runs, sf_cleanup stops CMD) instead of after CMD ends. Returns CMD's exit status.
sf_run() {
    "$@" &
    local pid=$!
    SF_PIDS+=("$pid")
    local rc=0
    wait "$pid" || rc=$?
    local kept=() p
    for p in "${SF_PIDS[@]}"; do [ "$p" = "$pid" ] || kept+=("$p"); done
    SF_PIDS=("${kept[@]}")
    return "$rc"
}

# sf_cleanup: stops every process started with sf_spawn (SIGINT, then SIGTERM, then SIGKILL).
sf_cleanup() {
    local pid
    [ "${#SF_PIDS[@]}" -gt 0 ] || return 0
    for pid in "${SF_PIDS[@]}"; do kill -INT "$pid" 2>/dev/null || true; done
    for _ in 1 2 3 4 5 6 7 8 9 10; do
        local alive=0
        for pid in "${SF_PIDS[@]}"; do kill -0 "$pid" 2>/dev/null && alive=1; done
        [ "$alive" = 0 ] && break
        sleep 0.5
    done
    for pid in "${SF_PIDS[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
    sleep 0.2
    for pid in "${SF_PIDS[@]}"; do kill -KILL "$pid" 2>/dev/null || true; wait "$pid" 2>/dev/null || true; done
    SF_PIDS=()
}

# sf_in_private_netns "$0" "$@" : re-executes the calling script inside a private network
# namespace (loopback only) when running as root with unshare, unless SCENEFILTER_ALLOW_NETWORK=1.
sf_in_private_netns() {
    if [ "${SCENEFILTER_ALLOW_NETWORK:-0}" = 1 ] || [ -n "${SCENEFILTER_PRIVATE_NETNS:-}" ]; then return 0; fi
    if [ "$(id -u)" = 0 ] && command -v unshare >/dev/null && command -v ip >/dev/null; then
        export SCENEFILTER_PRIVATE_NETNS=1
        exec unshare -n bash -c 'ip link set lo up && exec bash "$@"' _ "$@"
    fi
}
