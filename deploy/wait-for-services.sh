#!/bin/sh
# The experiment container's entrypoint: wait until every service named in GRASPLING_WAIT_FOR has its
# liveliness token on the bus, then run `graspling "$@"`. Compose starts containers together, and a
# service needs some seconds to load its simulator before it declares its token; the experiment then
# runs with --use-running, so it never starts services of its own beside the compose ones.
#
# Environment: GRASPLING_WAIT_FOR (comma-separated service names; empty: wait for nothing),
# GRASPLING_CONNECT (the router endpoint), GRASPLING_WAIT_TIMEOUT (s, default 300),
# GRASPLING_RUN_ID (the run folder's name: adds `--out /runs/NAME`; unset or empty adds nothing, and the
# experiment makes a fresh runs/<config>-<date>-<time>, so that every `compose run` is a new run).
set -eu
if [ -n "${GRASPLING_RUN_ID:-}" ]; then
    set -- "$@" --out "/runs/$GRASPLING_RUN_ID"
fi
wanted="${GRASPLING_WAIT_FOR:-}"
timeout="${GRASPLING_WAIT_TIMEOUT:-300}"
start=$(date +%s)
while [ -n "$wanted" ]; do
    missing="$(graspling bus ls --json 2>/dev/null | python3 -c '
import json, sys
try:
    alive = {entry["service"] for entry in json.load(sys.stdin)["services"]}
except ValueError:
    alive = set()
print(",".join(name for name in sys.argv[1].split(",") if name and name not in alive))
' "$wanted" || echo "$wanted")"
    [ -z "$missing" ] && break
    if [ $(( $(date +%s) - start )) -ge "$timeout" ]; then
        echo "graspling-wait: not alive after $timeout s: $missing" >&2
        exit 1
    fi
    echo "graspling-wait: waiting for $missing" >&2
    sleep 2
done
[ -n "$wanted" ] && echo "graspling-wait: alive: $wanted after $(( $(date +%s) - start )) s" >&2
exec graspling "$@"
