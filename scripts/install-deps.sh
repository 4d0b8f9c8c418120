#!/bin/sh
# Install the Debian packages libkdrt needs, when missing. Needs root (or sudo) the first time.
set -e
PKGS="meson ninja-build pkg-config gcc g++ libcglm-dev libstb-dev libcmocka-dev libxxhash-dev zlib1g-dev libembree-dev python3 python3-numpy"
missing=""
for p in $PKGS; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
[ -z "$missing" ] && exit 0
echo "installing:$missing"
SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO=sudo
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing
