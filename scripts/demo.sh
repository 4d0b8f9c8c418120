#!/bin/sh
# make demo: build, convert the bundled default scene to a .kdtree (when kdbuild exists), render
# it with kdrender and print where the PNG is.   usage: scripts/demo.sh BUILD_DIR
set -eu
build=${1:-build}
root=$(cd "$(dirname "$0")/.." && pwd)
case $build in /*) ;; *) build=$root/$build ;; esac
ninja -C "$build" >/dev/null
mkdir -p "$root/out"
scene=$root/scenes/demo.obj
input=$scene
if [ -x "$build/tools/kdbuild" ]; then
    "$build/tools/kdbuild" "$scene" -o "$root/out/demo.kdtree" -q
    input=$root/out/demo.kdtree
fi
"$build/tools/kdrender" "$input" -o "$root/out/demo.png" --size 512x512 \
    --eye 0,1,3.4 --look-at 0,1,0 --fov 40 --aa adaptive --area-samples 36 --stats
echo "demo image: $root/out/demo.png"
