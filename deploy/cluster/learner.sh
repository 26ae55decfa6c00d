#!/usr/bin/env bash
# Runs the learner of a multi-host locus run over UDP with a discovery server.
# Usage: deploy/cluster/learner.sh SERVER_IP:PORT CONFIG RUN_DIR [more locus-learner flags]
#   e.g. deploy/cluster/learner.sh 10.0.0.1:11811 deploy/configs/default.textproto runs/cluster --min-actors 8
# Resume after a stop: deploy/cluster/learner.sh 10.0.0.1:11811 --resume runs/cluster
# Secured (LOCUS_SECURITY=DIR of deploy/security/make-certs.sh): Fast DDS 2.9 has no secured
# discovery server, so the run goes over TCP instead and SERVER_IP:PORT is this learner's own
# listener (the actors' actors.sh address); only its PORT is used here.
set -euo pipefail
cd "$(dirname "$0")/../.."
server="${1:?usage: learner.sh SERVER_IP:PORT CONFIG RUN_DIR [flags] | SERVER_IP:PORT --resume RUN_DIR [flags]}"
shift
bin=build/release/learner/locus-learner
transport=(--profile locus_udp --discovery-server "$server")
if [ -n "${LOCUS_SECURITY:-}" ]; then
  transport=(--profile locus_tcp --tcp-listen "${server##*:}" --security "$LOCUS_SECURITY")
fi
if [ "${1:-}" = "--resume" ]; then
  exec "$bin" "${transport[@]}" "$@"
fi
config="${1:?config file}"; run_dir="${2:?run directory}"; shift 2
exec "$bin" --config "$config" --out "$run_dir" "${transport[@]}" "$@"
