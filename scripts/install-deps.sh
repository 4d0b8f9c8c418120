#!/bin/sh
# Install the Debian packages libkdrt needs, when missing. Needs root (or sudo) the first time.
set -e
PKGS="meson ninja-build pkg-config gcc g++ libcglm-dev libstb-dev libcmocka-dev libxxhash-dev zlib1g-dev libembree-dev python3 python3-numpy python3-pytest python3-pip libopenmpi-dev openmpi-bin python3-mpi4py libglfw3-dev libgl-dev xvfb xauth xdotool clang libclang-rt-14-dev libomp-14-dev"
missing=""
for p in $PKGS; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO=sudo
if [ -n "$missing" ]; then
    echo "installing:$missing"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
fi
# The python3 first on PATH (meson's choice) may not be Debian's (e.g. a pyenv install): give it
# numpy and pytest from PyPI when it lacks them.
if ! python3 -c 'import numpy, pytest' 2>/dev/null; then
    echo "installing numpy and pytest for $(command -v python3)"
    python3 -m pip install --quiet numpy pytest || echo "warning: could not install numpy/pytest; Python tests will be skipped"
fi
