#!/usr/bin/env bash
# Test certificate authority and certificates for the TLS (mutual authentication) deployment.
#
#   deploy/gen-certs.sh [OUT_DIR] [ROUTER_HOST_OR_IP ...]
#
# OUT_DIR (default deploy/certs) receives ca.pem/ca.key and, signed by that CA,
# router.pem/router.key (CN saguri-router; subjectAltName localhost, 127.0.0.1 and every
# ROUTER_HOST_OR_IP given, which the planner host must use in its tls/ endpoint) and
# planner.pem/planner.key (CN saguri-planner: the name the router's ACL grants planner rights).
# For tests and labs only: keep real keys out of the repository.
set -euo pipefail

out="${1:-deploy/certs}"
shift || true
days=825
mkdir -p "$out"
cd "$out"

san="DNS:localhost,IP:127.0.0.1"
for host in "$@"; do
    if [[ "$host" =~ ^[0-9.]+$ || "$host" == *:* ]]; then san+=",IP:$host"; else san+=",DNS:$host"; fi
done

openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout ca.key -out ca.pem -days 3650 -subj "/CN=saguri-test-ca" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    2>/dev/null

issue() {  # issue NAME SUBJECT_ALT_NAMES
    local name="$1" alt="$2"
    openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
        -keyout "$name.key" -out "$name.csr" -subj "/CN=saguri-$name" 2>/dev/null
    printf '%s\n' "basicConstraints=critical,CA:FALSE" \
        "keyUsage=critical,digitalSignature" "extendedKeyUsage=serverAuth,clientAuth" \
        "subjectAltName=$alt" > "$name.ext"
    openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca.key -CAcreateserial \
        -out "$name.pem" -days "$days" -extfile "$name.ext" 2>/dev/null
    rm -f "$name.csr" "$name.ext"
}

issue router "$san"
issue planner "DNS:saguri-planner"
chmod 600 ./*.key
echo "certificates in $(pwd): ca.pem router.pem/.key planner.pem/.key (router SAN: $san)"
