#!/usr/bin/env bash
# A private CA and one certificate per swarm part, for Zenoh's TLS with mutual authentication.
#
#   deploy/make_certs.sh OUT_DIR AGENTS [ROUTER_NAMES]
#
#   OUT_DIR       where to write (created, mode 0700)
#   AGENTS        agents 0 .. AGENTS-1 each get a certificate (agent-<i>.pem / .key)
#   ROUTER_NAMES  the names and addresses the clients (and other routers) reach the routers
#                 by, as X.509 subjectAltName entries; every router of the deployment shares
#                 one certificate, so list every router host (default DNS:localhost,IP:127.0.0.1)
#
# Example, three hosts:
#   deploy/make_certs.sh /etc/swarm/certs 30 IP:10.0.0.1,IP:10.0.0.2,IP:10.0.0.3,DNS:localhost,IP:127.0.0.1
#
# Writes ca.pem and ca.key (the CA: keep ca.key off the hosts), then router, world,
# observer and agent-<i>, each a .pem (certificate, 0644) and a .key (private key, 0600).
# EC P-256 keys; certificates valid for 825 days (the CA for 3650), usable both as TLS
# server and client (a router listens and connects to other routers). Needs openssl >= 3.0.
# Rerunning keeps an existing CA and replaces the other certificates.

set -euo pipefail

if [[ $# -lt 2 || $# -gt 3 || ! "$2" =~ ^[0-9]+$ ]]; then
    sed -n '4,10p' "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
fi
out=$1
agents=$2
router_names=${3:-DNS:localhost,IP:127.0.0.1}
command -v openssl >/dev/null || { echo "make_certs.sh: openssl is not installed" >&2; exit 1; }

umask 077
mkdir -p "$out"
chmod 700 "$out"
conf=$(mktemp)
trap 'rm -f "$conf"' EXIT
cat >"$conf" <<'EOF'
[req]
distinguished_name = dn
prompt = no
[dn]
[ca]
basicConstraints = critical, CA:TRUE
keyUsage = critical, keyCertSign, cRLSign
subjectKeyIdentifier = hash
[part]
basicConstraints = critical, CA:FALSE
keyUsage = critical, digitalSignature
extendedKeyUsage = serverAuth, clientAuth
subjectKeyIdentifier = hash
authorityKeyIdentifier = keyid
subjectAltName = ${ENV::SAN}
EOF

newkey=(-newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes)
if [[ ! -f "$out/ca.pem" || ! -f "$out/ca.key" ]]; then
    SAN=none openssl req -config "$conf" -x509 -new "${newkey[@]}" -keyout "$out/ca.key" \
        -out "$out/ca.pem" -subj "/O=swarm/CN=swarm CA" -days 3650 -extensions ca 2>/dev/null
fi

part() {  # part NAME SUBJECT_ALT_NAMES
    SAN=$2 openssl req -config "$conf" -x509 -new "${newkey[@]}" -keyout "$out/$1.key" \
        -out "$out/$1.pem" -subj "/O=swarm/CN=$1" -days 825 -extensions part \
        -CA "$out/ca.pem" -CAkey "$out/ca.key" 2>/dev/null
    chmod 644 "$out/$1.pem"
}

part router "$router_names"
part world DNS:world
part observer DNS:observer
for ((i = 0; i < agents; i++)); do
    part "agent-$i" "DNS:agent-$i"
done
chmod 644 "$out/ca.pem"
echo "make_certs.sh: wrote ca.pem, router, world, observer and $agents agent certificates in $out"
