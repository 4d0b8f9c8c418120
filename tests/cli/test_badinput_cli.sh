#!/bin/sh
# The bad-input table (docs/bad-input.md) through the tools: for each bad input or absurd option,
# kdrender and kdbuild exit with the documented status (1 usage, 2 input, 3 output), print a
# message on stderr, never crash, and leave no output file, partial or temporary.
# (test_kdbuild.sh and test_kdrender.sh cover the ordinary usage errors; this adds the table.)
# usage: test_badinput_cli.sh KDRENDER KDBUILD ENOSPC_SHIM.so|none
set -u
kdrender=$1 kdbuild=$2 shim=$3
tmp=$(mktemp -d)
trap 'chmod -R u+rwx "$tmp" 2>/dev/null; rm -rf "$tmp"' EXIT
failures=0 checks=0
out="$tmp/out"
mkdir "$out"

# expect CODE WHAT -- command... : exit status CODE, a message on stderr, nothing left in $out
expect() {
    code=$1 what=$2
    shift 3
    checks=$((checks + 1))
    "$@" > "$tmp/stdout" 2> "$tmp/stderr"
    got=$?
    if [ "$got" -ne "$code" ]; then
        echo "FAIL: $what: exit $got, expected $code"; sed 's/^/  stderr: /' "$tmp/stderr"
        failures=$((failures + 1))
    elif [ "$code" -ne 0 ] && [ ! -s "$tmp/stderr" ]; then
        echo "FAIL: $what: exit $got without a message"; failures=$((failures + 1))
    elif [ "$code" -ne 0 ] && [ -n "$(ls -A "$out")" ]; then
        echo "FAIL: $what: files left behind:"; ls -la "$out"; failures=$((failures + 1))
    else
        echo "ok: $what (exit $got: $(head -n 1 "$tmp/stderr"))"
    fi
    rm -rf "$out"/*
}

scene="$tmp/tri.obj"
printf 'v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n' > "$scene"
small="--size 8x6 --quiet"
: > "$tmp/empty.obj"
: > "$tmp/empty.kdtree"
head -c 65536 /dev/urandom > "$tmp/garbage.obj"
cp "$tmp/garbage.obj" "$tmp/garbage.kdtree"
printf 'v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n' > "$tmp/nan.obj"
printf 'v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n' > "$tmp/range.obj"
printf 'v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n' > "$tmp/two.obj"

# inputs
expect 2 "kdrender: empty OBJ (no triangles)" -- "$kdrender" "$tmp/empty.obj" -o "$out/a.png" $small
# kdbuild writes the (valid) empty tree of an empty scene
expect 0 "kdbuild: empty OBJ gives an empty tree" -- "$kdbuild" "$tmp/empty.obj" -o "$tmp/empty-tree.kdtree" -q
expect 0 "kdbuild --verify: the empty tree" -- "$kdbuild" --verify "$tmp/empty-tree.kdtree"
expect 2 "kdrender: empty .kdtree" -- "$kdrender" "$tmp/empty.kdtree" -o "$out/a.png" $small
expect 2 "kdrender: binary garbage OBJ" -- "$kdrender" "$tmp/garbage.obj" -o "$out/a.png" $small
expect 2 "kdrender: binary garbage .kdtree" -- "$kdrender" "$tmp/garbage.kdtree" -o "$out/a.png" $small
expect 4 "kdbuild --verify: binary garbage" -- "$kdbuild" --verify "$tmp/garbage.kdtree"
expect 2 "kdrender: directory as input" -- "$kdrender" "$tmp" -o "$out/a.png" $small
expect 2 "kdbuild: directory as input" -- "$kdbuild" "$tmp" -o "$out/a.kdtree" -q
expect 2 "kdbuild --verify: directory" -- "$kdbuild" --verify "$tmp"
expect 2 "kdrender: missing file" -- "$kdrender" "$tmp/nosuch.obj" -o "$out/a.png" $small
expect 2 "kdrender: unreadable file (/proc/self/mem)" -- "$kdrender" /proc/self/mem -o "$out/a.png" $small
expect 2 "kdbuild: unreadable file (/proc/self/mem)" -- "$kdbuild" /proc/self/mem -o "$out/a.kdtree" -q
expect 2 "kdrender: NaN coordinate" -- "$kdrender" "$tmp/nan.obj" -o "$out/a.png" $small
expect 2 "kdrender: index out of range" -- "$kdrender" "$tmp/range.obj" -o "$out/a.png" $small
expect 2 "kdbuild: face with 2 vertices" -- "$kdbuild" "$tmp/two.obj" -o "$out/a.kdtree" -q
if [ "$(id -u)" -ne 0 ]; then
    cp "$scene" "$tmp/locked.obj"; chmod 000 "$tmp/locked.obj"
    expect 2 "kdrender: chmod 000 input" -- "$kdrender" "$tmp/locked.obj" -o "$out/a.png" $small
else
    echo "skip: chmod 000 input (running as root)"
fi

# outputs
expect 3 "kdrender: unwritable place (/proc/self)" -- "$kdrender" "$scene" -o /proc/self/a.png $small
expect 3 "kdbuild: unwritable place (/proc/self)" -- "$kdbuild" "$scene" -o /proc/self/a.kdtree -q
mkdir "$out/dir.png" && touch "$out/dir.png/keep"
"$kdrender" "$scene" -o "$out/dir.png" $small > /dev/null 2> "$tmp/stderr"
got=$?
checks=$((checks + 1))
if [ $got -ne 3 ] || [ "$(ls -A "$out")" != "dir.png" ] || [ "$(ls -A "$out/dir.png")" != "keep" ]; then
    echo "FAIL: kdrender: output is a directory: exit $got, left: $(ls -A "$out")"; failures=$((failures + 1))
else
    echo "ok: kdrender: output is a directory (exit 3: $(head -n 1 "$tmp/stderr"))"
fi
rm -rf "$out"/*
# Disk full: kdbuild's write() calls are failed with ENOSPC by the LD_PRELOAD shim (see
# test_kdbuild.sh); the image writer goes through stdio, whose internal writes a preload cannot
# see, so for kdrender the file size limit stands in (ulimit -f, SIGXFSZ ignored: EFBIG).
if [ "$shim" != none ]; then
    # (an AddressSanitizer build insists on its runtime coming first unless told otherwise)
    expect 3 "kdbuild: disk full (ENOSPC shim)" -- env ASAN_OPTIONS="${ASAN_OPTIONS:-}:verify_asan_link_order=0" \
        LD_PRELOAD="$shim" KDRT_TEST_ENOSPC_AFTER=500 \
        "$kdbuild" "$scene" -o "$out/a.kdtree" -q
fi
limited() { sh -c 'ulimit -f 2; trap "" XFSZ; exec "$@"' limited "$@"; }
for fmt in png ppm pfm; do
    expect 3 "kdrender: disk full writing .$fmt (file size limit)" -- limited \
        "$kdrender" "$scene" -o "$out/a.$fmt" --size 256x256 --quiet
done
echo old > "$out/keep.pfm"
checks=$((checks + 1))
limited "$kdrender" "$scene" -o "$out/keep.pfm" --size 256x256 --quiet 2> /dev/null
if [ $? -ne 3 ] || [ "$(cat "$out/keep.pfm")" != old ] || [ "$(ls -A "$out")" != keep.pfm ]; then
    echo "FAIL: kdrender: disk full over an existing image"; ls -la "$out"; failures=$((failures + 1))
else
    echo "ok: kdrender: disk full over an existing image keeps it"
fi
rm -rf "$out"/*

# absurd options
expect 1 "kdrender --size 1000000x1000000" -- "$kdrender" "$scene" -o "$out/a.png" --size 1000000x1000000 --quiet
expect 1 "kdrender --size 1000000x1" -- "$kdrender" "$scene" -o "$out/a.png" --size 1000000x1 --quiet
expect 1 "kdrender --size 0x10" -- "$kdrender" "$scene" -o "$out/a.png" --size 0x10 --quiet
expect 1 "kdrender --size -5x5" -- "$kdrender" "$scene" -o "$out/a.png" --size -5x5 --quiet
expect 1 "kdrender --threads -1" -- "$kdrender" "$scene" -o "$out/a.png" $small --threads -1
expect 1 "kdrender --fov nan" -- "$kdrender" "$scene" -o "$out/a.png" $small --fov nan
expect 1 "kdrender --fov 180" -- "$kdrender" "$scene" -o "$out/a.png" $small --fov 180
expect 1 "kdrender --eye nan,0,0" -- "$kdrender" "$scene" -o "$out/a.png" $small --eye nan,0,0 --look-at 0,0,0
expect 1 "kdrender --eye inf,0,1" -- "$kdrender" "$scene" -o "$out/a.png" $small --eye inf,0,1 --look-at 0,0,0
expect 1 "kdrender --area-samples 0" -- "$kdrender" "$scene" -o "$out/a.png" $small --area-samples 0
expect 1 "kdrender --max-depth 99999999999" -- "$kdrender" "$scene" -o "$out/a.png" $small --max-depth 99999999999
expect 1 "kdrender --tile 0" -- "$kdrender" "$scene" -o "$out/a.png" $small --tile 0
expect 1 "kdrender --frames -1" -- "$kdrender" "$scene" -o "$out/a.png" $small --frames -1
expect 1 "kdbuild --threads -1" -- "$kdbuild" "$scene" -o "$out/a.kdtree" -q --threads -1
expect 1 "kdbuild --cost-traversal nan" -- "$kdbuild" "$scene" -o "$out/a.kdtree" -q --cost-traversal nan
expect 1 "kdbuild --max-depth -3" -- "$kdbuild" "$scene" -o "$out/a.kdtree" -q --max-depth -3
# zero threads means all cores
expect 0 "kdrender --threads 0 (all cores)" -- "$kdrender" "$scene" -o "$out/a.png" $small --threads 0
expect 0 "kdbuild --threads 0 (all cores)" -- "$kdbuild" "$scene" -o "$out/a.kdtree" -q --threads 0

echo "$checks checks, $failures failures"
[ "$failures" -eq 0 ]
