#!/usr/bin/env bash
# Runs the Fast DDS discovery server of a multi-host locus run (docs/DISTRIBUTED.md).
# Usage: deploy/cluster/discovery.sh LISTEN_IP [PORT]     (server id 0; PORT default 11811)
set -euo pipefail
ip="${1:?usage: discovery.sh LISTEN_IP [PORT]}"
port="${2:-11811}"
exec fastdds discovery -i 0 -l "$ip" -p "$port"
