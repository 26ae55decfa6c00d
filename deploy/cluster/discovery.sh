#!/usr/bin/env bash
# Runs the Fast DDS discovery server of a multi-host locus run (docs/DISTRIBUTED.md).
# Usage: deploy/cluster/discovery.sh LISTEN_IP [PORT]     (server id 0; PORT default 11811)
# A secured run (LOCUS_SECURITY set) needs none: it goes over TCP (learner.sh, actors.sh).
set -euo pipefail
if [ -n "${LOCUS_SECURITY:-}" ]; then
  echo "discovery.sh: a secured run needs no discovery server (Fast DDS 2.9 cannot run one secured): it goes over TCP, see learner.sh and actors.sh" >&2
  exit 2
fi
ip="${1:?usage: discovery.sh LISTEN_IP [PORT]}"
port="${2:-11811}"
exec fastdds discovery -i 0 -l "$ip" -p "$port"
