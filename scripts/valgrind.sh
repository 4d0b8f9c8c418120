#!/bin/sh
# valgrind.sh - run kdbuild and kdrender under valgrind's memcheck over shared scenes: any
# invalid read/write, use of uninitialised memory or leak (definite, indirect or possible) fails.
#
#   scripts/valgrind.sh [BUILD_DIR]     (default: build; the tools must be built there)
#
# KDRT_SCENES overrides ../shared/scenes. Exit status 0 when every run is clean, 1 otherwise,
# 77 when valgrind or the scenes are missing.
set -u
ROOT=$(cd "$(dirname "$0")/.." && pwd)
B=${1:-$ROOT/build}
SCENES=${KDRT_SCENES:-$ROOT/../shared/scenes}
command -v valgrind >/dev/null || { echo "valgrind.sh: valgrind not installed (apt-get install valgrind)"; exit 77; }
[ -d "$SCENES" ] || { echo "valgrind.sh: $SCENES not found"; exit 77; }
[ -x "$B/tools/kdbuild" ] && [ -x "$B/tools/kdrender" ] || { echo "valgrind.sh: build the tools in $B first"; exit 1; }
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
# libgomp keeps its worker threads parked until the process exits; the thread-local storage
# glibc gave them (allocate_dtv, from pthread_create in libgomp) then shows as "possibly lost".
# That one record is suppressed, nothing else.
cat > "$T/gomp.supp" <<'SUPP'
{
   libgomp-parked-worker-tls
   Memcheck:Leak
   match-leak-kinds: possible
   fun:calloc
   ...
   fun:_dl_allocate_tls
   ...
   obj:*/libgomp.so*
}
SUPP
VG="valgrind -q --leak-check=full --show-leak-kinds=definite,indirect,possible
    --errors-for-leak-kinds=definite,indirect,possible --error-exitcode=99 --track-origins=yes
    --suppressions=$T/gomp.supp"
status=0
run() {
    name=$1
    shift
    start=$(date +%s)
    if OMP_NUM_THREADS=2 $VG "$@" > "$T/$name.out" 2> "$T/$name.err"; then
        echo "ok   $name ($(( $(date +%s) - start )) s)"
    else
        echo "FAIL $name: $*"
        cat "$T/$name.err"
        status=1
    fi
}
run kdbuild-teapot "$B/tools/kdbuild" "$SCENES/teapot.obj" -o "$T/teapot.kdtree" --quiet
run kdbuild-verify "$B/tools/kdbuild" --verify "$T/teapot.kdtree"
run kdbuild-info "$B/tools/kdbuild" --info "$T/teapot.kdtree"
run kdrender-kdtree "$B/tools/kdrender" "$T/teapot.kdtree" -o "$T/teapot.png" --size 64x48 --quiet
run kdrender-cornell "$B/tools/kdrender" "$SCENES/cornell-box/CornellBox-Original.obj" -o "$T/cornell.ppm" \
    --size 48x48 --aa adaptive --area-samples 4 --quiet
# error paths: a missing file and a malformed one must exit with an error, without leaking
for bad in missing garbage; do
    [ $bad = garbage ] && head -c 4096 /dev/urandom > "$T/garbage.obj"
    if OMP_NUM_THREADS=2 $VG "$B/tools/kdrender" "$T/$bad.obj" -o "$T/x.png" --quiet > /dev/null 2> "$T/$bad.err"; then
        echo "FAIL kdrender-$bad: exit status 0"; status=1
    elif [ $? -eq 99 ]; then
        echo "FAIL kdrender-$bad: valgrind errors"; cat "$T/$bad.err"; status=1
    else
        echo "ok   kdrender-$bad (error exit, clean)"
    fi
    [ -e "$T/x.png" ] && { echo "FAIL kdrender-$bad: left an output file"; status=1; }
done
exit $status
