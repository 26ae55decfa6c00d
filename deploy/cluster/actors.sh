#!/usr/bin/env bash
# Runs K actors on this host for a multi-host locus run (UDP, discovery server). They need only
# the server's address and the domain: the run's config comes with the learner's weights.
# Usage: deploy/cluster/actors.sh SERVER_IP:PORT [K (default: nproc)] [ENVS per actor (default 16)] [DOMAIN (0)]
# Actor ids are derived from the host name and pid; logs go to actor-<i>.log here. Ctrl-C stops all.
# They join the domain's only run; with several runs on the domain, set LOCUS_RUN=NAME (the
# learner's --run, by default its run directory's name).
# Secured (LOCUS_SECURITY=DIR, the same directory's actor identity): over TCP to the learner's
# listener, so SERVER_IP:PORT is the learner's (learner.sh with LOCUS_SECURITY), not a
# discovery server's.
set -euo pipefail
cd "$(dirname "$0")/../.."
server="${1:?usage: actors.sh SERVER_IP:PORT [K] [ENVS] [DOMAIN]}"
k="${2:-$(nproc)}"; envs="${3:-16}"; domain="${4:-0}"
transport=(--profile locus_udp --discovery-server "$server")
if [ -n "${LOCUS_SECURITY:-}" ]; then
  transport=(--profile locus_tcp --tcp-peer "$server" --security "$LOCUS_SECURITY")
fi
pids=()
trap 'kill "${pids[@]}" 2>/dev/null; wait' INT TERM EXIT
for i in $(seq 0 $((k - 1))); do
  build/release/actor/locus-actor "${transport[@]}" --domain "$domain" \
    --envs "$envs" ${LOCUS_RUN:+--run "$LOCUS_RUN"} 2> "actor-$i.log" &
  pids+=($!)
done
echo "actors.sh: ${#pids[@]} actors running (logs actor-*.log); Ctrl-C stops them"
wait
