#!/usr/bin/env bash
# Installs release binaries, configuration and systemd units on an RT host over ssh/rsync.
# Usage: deploy/install.sh user@rt-host [/opt/lbrgrasp]   (run from the repository root, after
# `cargo build --release -p lbrgrasp-controller -p lbrgrasp-planner`; `make deploy` does both).
# Needs on the host: rsync, sudo for the user, systemd. Creates the `lbrgrasp` user and group.
set -euo pipefail
host="${1:?usage: deploy/install.sh user@rt-host [prefix]}"
prefix="${2:-/opt/lbrgrasp}"
target="${CARGO_TARGET_DIR:-target}/release"
for b in lbr-controller lbr-planner; do
    [[ -x "$target/$b" ]] || { echo "missing $target/$b: build with --release first" >&2; exit 2; }
done
stage="$(mktemp -d)"
trap 'rm -rf "$stage"' EXIT
mkdir -p "$stage/bin" "$stage/config" "$stage/models" "$stage/deploy"
cp "$target/lbr-controller" "$target/lbr-planner" "$stage/bin/"
cp config/*.toml "$stage/config/"
[[ -d models ]] && cp -r models/. "$stage/models/"
cp deploy/*.service deploy/limits.conf deploy/lbr-controller-fifo.service.d.conf "$stage/deploy/"
rsync -az --delete "$stage/" "$host:/tmp/lbrgrasp-install/"
ssh "$host" sudo bash -s -- "$prefix" <<'REMOTE'
set -euo pipefail
prefix="$1"
src=/tmp/lbrgrasp-install
getent group lbrgrasp >/dev/null || groupadd --system lbrgrasp
id lbrgrasp >/dev/null 2>&1 || useradd --system --gid lbrgrasp --home-dir "$prefix" --shell /usr/sbin/nologin lbrgrasp
install -d -o root -g lbrgrasp -m 0755 "$prefix" "$prefix/bin" "$prefix/config" "$prefix/models"
install -m 0755 "$src"/bin/* "$prefix/bin/"
# Keep a locally edited configuration: install new defaults next to it.
for f in "$src"/config/*.toml; do
    dst="$prefix/config/$(basename "$f")"
    if [[ -e "$dst" ]] && ! cmp -s "$f" "$dst"; then install -m 0644 "$f" "$dst.new"; else install -m 0644 "$f" "$dst"; fi
done
cp -r "$src"/models/. "$prefix/models/" 2>/dev/null || true
sed "s#/opt/lbrgrasp#$prefix#g" "$src/deploy/lbr-controller.service" > /etc/systemd/system/lbr-controller.service
sed "s#/opt/lbrgrasp#$prefix#g" "$src/deploy/lbr-planner.service" > /etc/systemd/system/lbr-planner.service
install -m 0644 "$src/deploy/limits.conf" /etc/security/limits.d/lbrgrasp.conf
systemctl daemon-reload
rm -rf "$src"
echo "installed to $prefix; start with: sudo systemctl start lbr-controller lbr-planner"
REMOTE
