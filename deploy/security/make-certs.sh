#!/usr/bin/env bash
# Makes the DDS Security material of a locus deployment (Fast DDS 2.9 builtin plugins: PKI-DH
# authentication, Access-Permissions access control, AES-GCM-GMAC cryptography):
#   identity_ca.{key,cert}.pem     the identity CA; it signs one certificate per role
#   permissions_ca.{key,cert}.pem  the permissions CA; it signs the two documents below
#   ROLE.{key,cert}.pem            for ROLE in learner actor agent controller weight_server monitor
#   governance.xml, governance.p7s   what is protected on the locus topics (signed)
#   permissions.xml, permissions.p7s who may publish and subscribe what (signed), one grant per
#                                  role, matched to a participant by its certificate's subject
# Permissions (everything else is denied):
#   learner, weight_server  publish locus/weights and locus/learner_status;
#   learner                 subscribes locus/trajectories and locus/actor_status;
#   actor                   publishes locus/trajectories and locus/actor_status, subscribes
#                           locus/weights;
#   agent                   publishes locus/agent/action, subscribes locus/weights,
#                           locus/agent/observation and locus/agent/team_observation;
#   controller              publishes locus/agent/observation and locus/agent/team_observation,
#                           subscribes locus/agent/action;
#   monitor                 subscribes locus/learner_status and locus/actor_status.
# Re-runnable: keys and certificates already in DIR are kept (new roles get theirs from the same
# CAs); the documents are written and signed again. --force replaces every key and certificate.
# Private keys are mode 0600 and never leave DIR; nothing here is committed.
# Usage: deploy/security/make-certs.sh DIR [--force] [--days N (3650)] [--org NAME (locus)]
#          [--protection ENCRYPT|SIGN|NONE (ENCRYPT): the data and metadata protection of the
#          locus topics in the governance]
set -euo pipefail

usage="usage: make-certs.sh DIR [--force] [--days N] [--org NAME] [--protection ENCRYPT|SIGN|NONE]"
dir="${1:?$usage}"
shift
force=0
days=3650
org=locus
protection=ENCRYPT
while [[ $# -gt 0 ]]; do
  case "$1" in
    --force) force=1 ;;
    --days) days="${2:?$usage}"; shift ;;
    --org) org="${2:?$usage}"; shift ;;
    --protection) protection="${2:?$usage}"; shift ;;
    *) echo "make-certs.sh: unknown argument '$1' ($usage)" >&2; exit 2 ;;
  esac
  shift
done
[[ "$days" =~ ^[0-9]+$ && "$days" -gt 0 ]] || { echo "make-certs.sh: --days must be a positive integer, got '$days'" >&2; exit 2; }
[[ "$org" =~ ^[A-Za-z0-9._-]+$ ]] || { echo "make-certs.sh: --org may hold letters, digits, . _ - only, got '$org'" >&2; exit 2; }
[[ "$protection" =~ ^(ENCRYPT|SIGN|NONE)$ ]] || { echo "make-certs.sh: --protection is ENCRYPT, SIGN or NONE, got '$protection'" >&2; exit 2; }
command -v openssl >/dev/null || { echo "make-certs.sh: openssl is not installed (Debian: openssl)" >&2; exit 2; }

roles=(learner actor agent controller weight_server monitor)
mkdir -p "$dir"
umask 077
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

subject() { echo "/C=ES/O=$org/CN=$1"; }
# The subject as Fast DDS compares it with the permissions' <subject_name>.
subject_dn() { echo "CN=$1,O=$org,C=ES"; }

# A self-signed CA (ECDSA P-256), unless it exists.
make_ca() {
  local name="$1"
  if [[ $force == 0 && -f "$dir/$name.key.pem" && -f "$dir/$name.cert.pem" ]]; then return; fi
  openssl req -x509 -nodes -days "$days" -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 \
    -subj "$(subject "$name")" -keyout "$dir/$name.key.pem" -out "$dir/$name.cert.pem" \
    -addext basicConstraints=critical,CA:TRUE -addext keyUsage=critical,keyCertSign,cRLSign,digitalSignature \
    2>"$tmp/err" || { cat "$tmp/err" >&2; exit 1; }
  chmod 600 "$dir/$name.key.pem"
  chmod 644 "$dir/$name.cert.pem"
  echo "make-certs.sh: made $dir/$name.cert.pem"
}

make_ca identity_ca
make_ca permissions_ca

for role in "${roles[@]}"; do
  if [[ $force == 0 && -f "$dir/$role.key.pem" && -f "$dir/$role.cert.pem" ]]; then continue; fi
  openssl req -nodes -new -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 \
    -subj "$(subject "$role")" -keyout "$dir/$role.key.pem" -out "$tmp/$role.req.pem" \
    2>"$tmp/err" || { cat "$tmp/err" >&2; exit 1; }
  openssl x509 -req -days "$days" -in "$tmp/$role.req.pem" -CA "$dir/identity_ca.cert.pem" \
    -CAkey "$dir/identity_ca.key.pem" -set_serial "0x$(openssl rand -hex 8)" \
    -out "$dir/$role.cert.pem" 2>"$tmp/err" || { cat "$tmp/err" >&2; exit 1; }
  chmod 600 "$dir/$role.key.pem"
  chmod 644 "$dir/$role.cert.pem"
  echo "make-certs.sh: made $dir/$role.cert.pem"
done

# Governance: join access control on, discovery and liveliness encrypted, and every locus topic's
# data and metadata protected by --protection (docs/DISTRIBUTED.md, "Security", for the cost).
cat >"$dir/governance.xml" <<XML
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains><id_range><min>0</min><max>232</max></id_range></domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>NONE</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>locus/*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>$protection</metadata_protection_kind>
          <data_protection_kind>$protection</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
XML

not_before="$(date -u +%Y-%m-%dT%H:%M:%S)"
not_after="$(date -u -d "+$days days" +%Y-%m-%dT%H:%M:%S)"
topics() { for t in "$@"; do echo "              <topic>$t</topic>"; done; }
# An allow rule: KIND (publish or subscribe) on the topics that follow (none: no rule), in any
# partition (a run's topics travel in the partition of its name; the agents' in the default one).
rule() {
  local kind="$1"
  shift
  [[ $# -gt 0 ]] || return 0
  cat <<XML
      <allow_rule>
        <domains><id_range><min>0</min><max>232</max></id_range></domains>
        <$kind><topics>
$(topics "$@")
        </topics><partitions><partition>*</partition></partitions></$kind>
      </allow_rule>
XML
}
grant() {
  local role="$1" publish="$2" subscribe="$3"
  cat <<XML
    <grant name="locus_$role">
      <subject_name>$(subject_dn "$role")</subject_name>
      <validity><not_before>$not_before</not_before><not_after>$not_after</not_after></validity>
XML
  rule publish $publish
  rule subscribe $subscribe
  cat <<XML
      <default>DENY</default>
    </grant>
XML
}
{
  cat <<XML
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="omg_shared_ca_permissions.xsd">
  <permissions>
XML
  grant learner "locus/weights locus/learner_status" "locus/trajectories locus/actor_status"
  grant weight_server "locus/weights locus/learner_status" ""
  grant actor "locus/trajectories locus/actor_status" "locus/weights"
  grant agent "locus/agent/action" "locus/weights locus/agent/observation locus/agent/team_observation"
  grant controller "locus/agent/observation locus/agent/team_observation" "locus/agent/action"
  grant monitor "" "locus/learner_status locus/actor_status"
  cat <<XML
  </permissions>
</dds>
XML
} >"$dir/permissions.xml"

for doc in governance permissions; do
  openssl smime -sign -in "$dir/$doc.xml" -text -out "$dir/$doc.p7s" \
    -signer "$dir/permissions_ca.cert.pem" -inkey "$dir/permissions_ca.key.pem" \
    2>"$tmp/err" || { cat "$tmp/err" >&2; exit 1; }
  chmod 644 "$dir/$doc.xml" "$dir/$doc.p7s"
done
echo "make-certs.sh: signed $dir/governance.p7s and $dir/permissions.p7s (${#roles[@]} roles, valid $days days)"
