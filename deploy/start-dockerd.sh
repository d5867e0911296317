#!/usr/bin/env bash
# Start a Docker engine by hand where none runs (a CI machine or a sandbox without systemd) and wait
# until it answers. Installs nothing: without a dockerd binary it says so and exits 3.
#
# Flags chosen for a sandbox: containers talk to each other on Docker's own bridges and the host reaches
# published ports on 127.0.0.1 (docker-proxy), but nothing is forwarded or masqueraded to the outside
# (--ip-forward=false --ip-masq=false); iptables stays on because the embedded DNS of a compose network
# (service names such as `router`) needs its rules. overlay2 is tried first, vfs (slow, always works) after.
#
# Environment: DOCKERD_LOG (default /tmp/graspling-dockerd.log), DOCKERD_PIDFILE
# (default /tmp/graspling-dockerd.pid), DOCKERD_WAIT (seconds, default 60),
# DOCKERD_STORAGE_DRIVER (skip the overlay2 → vfs choice).
# Exit: 0 the engine answers (it was already running, or this started it); 3 no dockerd; 4 not root;
# 5 it did not come up (the log says why).
# The engine outlives this script. `deploy/start-dockerd.sh --stop` stops the one it started (the process
# in DOCKERD_PIDFILE): SIGTERM, on which dockerd stops its containers and exits; it waits DOCKERD_WAIT
# seconds for that (exit 0 stopped or nothing to stop, 5 still running).
set -uo pipefail

log_file="${DOCKERD_LOG:-/tmp/graspling-dockerd.log}"
pid_file="${DOCKERD_PIDFILE:-/tmp/graspling-dockerd.pid}"
wait_seconds="${DOCKERD_WAIT:-60}"
say() { printf '[start-dockerd] %s\n' "$*" >&2; }

stop_engine() {
    [[ -f "$pid_file" ]] || { say "no $pid_file: no engine started by this script"; return 0; }
    local pid deadline
    pid="$(cat "$pid_file")"
    if ! kill -0 "$pid" 2>/dev/null; then
        say "dockerd $pid (from $pid_file) is not running"
        rm -f "$pid_file"
        return 0
    fi
    say "stopping dockerd $pid: it stops its containers, then exits"
    kill -TERM "$pid"
    deadline=$((SECONDS + wait_seconds))
    while kill -0 "$pid" 2>/dev/null; do
        ((SECONDS < deadline)) || { say "dockerd $pid still runs after $wait_seconds s (see $log_file)"; return 5; }
        sleep 0.2
    done
    rm -f "$pid_file"
    say "dockerd $pid stopped"
}

if [[ "${1:-}" == "--stop" ]]; then
    stop_engine
    exit $?
fi

if docker info >/dev/null 2>&1; then
    say "a Docker engine already answers"
    exit 0
fi
command -v dockerd >/dev/null 2>&1 || { say "no dockerd on PATH (Debian: apt-get install docker.io)"; exit 3; }
[[ "$(id -u)" == 0 ]] || { say "dockerd must be started as root"; exit 4; }

try_start() {  # $1 storage driver; returns 0 once `docker info` answers
    local driver="$1"
    say "starting dockerd (storage driver $driver), log in $log_file"
    setsid nohup dockerd \
        --host unix:///var/run/docker.sock \
        --storage-driver "$driver" \
        --iptables=true --ip-forward=false --ip-masq=false \
        --pidfile "$pid_file" \
        >>"$log_file" 2>&1 </dev/null &
    local pid=$! deadline=$((SECONDS + wait_seconds))
    while ((SECONDS < deadline)); do
        if docker info >/dev/null 2>&1; then
            say "dockerd $pid is up after $((wait_seconds - (deadline - SECONDS))) s"
            return 0
        fi
        kill -0 "$pid" 2>/dev/null || { say "dockerd exited: $(tail -n 3 "$log_file")"; return 1; }
        sleep 0.5
    done
    say "dockerd $pid did not answer within $wait_seconds s; stopping it"
    kill "$pid" 2>/dev/null
    return 1
}

if [[ -n "${DOCKERD_STORAGE_DRIVER:-}" ]]; then
    try_start "$DOCKERD_STORAGE_DRIVER" && exit 0
else
    try_start overlay2 && exit 0
    try_start vfs && exit 0
fi
say "no Docker engine could be started; see $log_file"
exit 5
