#!/usr/bin/env bash
# The cell's certificates for lbr-bridge over TLS (deploy/bridge-certificates.md), EC P-256:
#
#   deploy/make-certificates.sh ca DIR NAME [CN]
#       a CA: DIR/NAME.pem and DIR/NAME.key (CN defaults to NAME)
#   deploy/make-certificates.sh host DIR CA FILE CN SAN
#       a host certificate signed by DIR/CA.pem + DIR/CA.key: DIR/FILE.pem and DIR/FILE.key,
#       common name CN (the identity the bridge's access control checks), subjectAltName SAN
#       as openssl writes it, e.g. "DNS:rt-host,IP:192.168.10.1"
#
# DAYS (environment, default 365) is the validity. Keep the CA's key off the robot hosts.
set -euo pipefail

usage() {
    sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
}

command -v openssl >/dev/null || { echo "make-certificates.sh: openssl is not installed" >&2; exit 2; }
days="${DAYS:-365}"
[[ "$days" =~ ^[1-9][0-9]*$ ]] || { echo "make-certificates.sh: DAYS must be a positive integer, not '$days'" >&2; exit 2; }
key=(-newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes)

case "${1:-}" in
ca)
    [[ $# -ge 3 && $# -le 4 ]] || usage
    dir="$2" name="$3" cn="${4:-$3}"
    mkdir -p "$dir"
    openssl req -x509 "${key[@]}" -keyout "$dir/$name.key" -out "$dir/$name.pem" \
        -days "$days" -subj "/CN=$cn" \
        -addext basicConstraints=critical,CA:TRUE -addext keyUsage=critical,keyCertSign,cRLSign \
        2>"$dir/$name.log" || { cat "$dir/$name.log" >&2; exit 1; }
    ;;
host)
    [[ $# -eq 6 ]] || usage
    dir="$2" ca="$3" file="$4" cn="$5" san="$6"
    for f in "$dir/$ca.pem" "$dir/$ca.key"; do
        [[ -f "$f" ]] || { echo "make-certificates.sh: no CA file $f" >&2; exit 2; }
    done
    printf 'subjectAltName=%s\nbasicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n' \
        "$san" >"$dir/$file.ext"
    {
        openssl req "${key[@]}" -keyout "$dir/$file.key" -out "$dir/$file.csr" -subj "/CN=$cn" &&
            openssl x509 -req -in "$dir/$file.csr" -CA "$dir/$ca.pem" -CAkey "$dir/$ca.key" \
                -CAcreateserial -out "$dir/$file.pem" -days "$days" -extfile "$dir/$file.ext"
    } 2>"$dir/$file.log" || { cat "$dir/$file.log" >&2; exit 1; }
    rm -f "$dir/$file.csr"
    ;;
*)
    usage
    ;;
esac
