#!/bin/sh
# Command-line behaviour of kdbuild: exit codes and messages for every documented error, --info,
# --verify, --json, quiet output off a terminal, determinism across thread counts, atomic output
# on a full disk (an LD_PRELOAD shim makes write() fail with ENOSPC).
# usage: test_kdbuild.sh KDBUILD ENOSPC_SHIM.so GOLDEN_DIR
set -u
kdbuild=$1 shim=$2 golden=$3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
failures=0 checks=0

# expect CODE DESCRIPTION -- command...   (stdout/stderr kept in $tmp/out, $tmp/err)
expect() {
    code=$1 what=$2
    shift 3
    checks=$((checks + 1))
    "$@" >"$tmp/out" 2>"$tmp/err"
    got=$?
    if [ "$got" -ne "$code" ]; then
        echo "FAIL: $what: exit $got, expected $code"; sed 's/^/  stderr: /' "$tmp/err"
        failures=$((failures + 1))
        return 1
    fi
    echo "ok: $what (exit $got)"
}
# grep_in FILE PATTERN DESCRIPTION
grep_in() {
    checks=$((checks + 1))
    if ! grep -q -- "$2" "$1"; then
        echo "FAIL: $3: '$2' not in $(basename "$1"):"; sed 's/^/  /' "$1"
        failures=$((failures + 1))
    fi
}
no_leftovers() {
    checks=$((checks + 1))
    if [ -n "$(ls -A "$1")" ]; then
        echo "FAIL: $2: files left in $1:"; ls -la "$1"; failures=$((failures + 1))
    fi
}

cat >"$tmp/cube.obj" <<'EOF'
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0 0 1
v 1 0 1
v 1 1 1
v 0 1 1
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 2 3 7
f 2 7 6
f 3 4 8
f 3 8 7
f 4 1 5
f 4 5 8
EOF
printf 'v 0 0 0\nv 1 0 0\nf 1 2 9\n' >"$tmp/bad.obj"

# usage and information
expect 0 "--help" -- "$kdbuild" --help
grep_in "$tmp/out" "exit status" "--help documents exit codes"
expect 0 "--version" -- "$kdbuild" --version
grep_in "$tmp/out" "format 1.0" "--version names the format version"
expect 1 "no arguments" -- "$kdbuild"
expect 1 "unknown option" -- "$kdbuild" --frobnicate "$tmp/cube.obj" -o "$tmp/x.kdtree"
grep_in "$tmp/err" "unknown option '--frobnicate'" "unknown option message"
expect 1 "bad --threads value" -- "$kdbuild" "$tmp/cube.obj" -o "$tmp/x.kdtree" --threads many
grep_in "$tmp/err" "bad value 'many' for --threads" "bad value message"
expect 1 "--max-depth above 64" -- "$kdbuild" "$tmp/cube.obj" -o "$tmp/x.kdtree" --max-depth 65
expect 1 "--empty-bonus 1" -- "$kdbuild" "$tmp/cube.obj" -o "$tmp/x.kdtree" --empty-bonus 1
expect 1 "missing -o" -- "$kdbuild" "$tmp/cube.obj"
expect 1 "-o without a value" -- "$kdbuild" "$tmp/cube.obj" -o
expect 1 "two inputs" -- "$kdbuild" "$tmp/cube.obj" "$tmp/cube.obj" -o "$tmp/x.kdtree"

# input errors
expect 2 "missing input" -- "$kdbuild" "$tmp/nosuch.obj" -o "$tmp/x.kdtree"
grep_in "$tmp/err" "nosuch.obj" "missing input names the file"
expect 2 "parse error" -- "$kdbuild" "$tmp/bad.obj" -o "$tmp/x.kdtree"
grep_in "$tmp/err" "bad.obj:3" "parse error gives file:line"
checks=$((checks + 1)); [ -e "$tmp/x.kdtree" ] && { echo "FAIL: output written after an input error"; failures=$((failures + 1)); }

# a build, quiet off a terminal (no progress bar on stderr), with a summary on stdout
expect 0 "build the cube" -- "$kdbuild" "$tmp/cube.obj" -o "$tmp/cube.kdtree" --threads 1
grep_in "$tmp/out" "12 triangles" "summary"
checks=$((checks + 1)); [ -s "$tmp/err" ] && { echo "FAIL: stderr not empty off a terminal:"; cat "$tmp/err"; failures=$((failures + 1)); }
expect 0 "build with -q" -- "$kdbuild" -q "$tmp/cube.obj" -o "$tmp/cube-q.kdtree" --cost-traversal 1 --cost-intersect 0.25 --empty-bonus 0.1 --min-leaf 0 --max-depth 0
checks=$((checks + 1)); [ -s "$tmp/out" ] || [ -s "$tmp/err" ] && { echo "FAIL: -q printed something"; failures=$((failures + 1)); }
expect 0 "build with --json" -- "$kdbuild" --json "$tmp/cube.obj" --output="$tmp/cube-json.kdtree" --threads=2
grep_in "$tmp/out" '"node_count"' "--json has the statistics"
if command -v python3 >/dev/null 2>&1; then
    cp "$tmp/out" "$tmp/stats.json"
    expect 0 "--json output parses" -- python3 -m json.tool "$tmp/stats.json"
fi
checks=$((checks + 1))
if ! cmp -s "$tmp/cube.kdtree" "$tmp/cube-json.kdtree" || ! cmp -s "$tmp/cube.kdtree" "$tmp/cube-q.kdtree"; then
    echo "FAIL: files differ between --threads 1 and 2 / explicit default options"; failures=$((failures + 1))
fi

# --verify and --info
expect 0 "--verify a good file" -- "$kdbuild" --verify "$tmp/cube.kdtree"
grep_in "$tmp/out" "OK" "--verify says OK"
expect 0 "--info" -- "$kdbuild" --info "$tmp/cube.kdtree"
for word in "format" "scene hash" "nodes" "leaf_refs" "tri_data" "SAH cost"; do
    grep_in "$tmp/out" "$word" "--info shows $word"
done
expect 0 "--info --json" -- "$kdbuild" --info "$tmp/cube.kdtree" --json
grep_in "$tmp/out" '"sections"' "--info --json lists the sections"
expect 2 "--verify a missing file" -- "$kdbuild" --verify "$tmp/nosuch.kdtree"
cp "$tmp/cube.kdtree" "$tmp/flipped.kdtree"
printf '\377' | dd of="$tmp/flipped.kdtree" bs=1 seek=900 conv=notrunc 2>/dev/null
expect 4 "--verify a damaged file" -- "$kdbuild" --verify "$tmp/flipped.kdtree"
grep_in "$tmp/err" "KDRT_ERR_" "--verify names the status"
head -c 1000 "$tmp/cube.kdtree" >"$tmp/short.kdtree"
expect 4 "--verify a truncated file" -- "$kdbuild" --verify "$tmp/short.kdtree"
expect 4 "--info a damaged file" -- "$kdbuild" --info "$tmp/flipped.kdtree"
expect 4 "--verify a newer major version" -- "$kdbuild" --verify "$golden/version-major-newer.kdtree"
grep_in "$tmp/err" "KDRT_ERR_VERSION" "newer major is a version error"
expect 0 "--verify a newer minor version" -- "$kdbuild" --verify "$golden/minor-newer-extra-section.kdtree"
expect 0 "--info a newer minor version" -- "$kdbuild" --info "$golden/minor-newer-extra-section.kdtree"
grep_in "$tmp/out" "newer minor" "--info reports skipped sections"

# output errors: no partial file is ever left behind
expect 3 "output in a missing directory" -- "$kdbuild" "$tmp/cube.obj" -o "$tmp/nosuch/x.kdtree"
grep_in "$tmp/err" "nosuch/x.kdtree" "output error names the file"
expect 3 "output below a regular file" -- "$kdbuild" "$tmp/cube.obj" -o "$tmp/cube.obj/x.kdtree"
mkdir "$tmp/full"
expect 3 "disk full" -- env LD_PRELOAD="$shim" KDRT_TEST_ENOSPC_AFTER=1000 "$kdbuild" "$tmp/cube.obj" -o "$tmp/full/x.kdtree"
grep_in "$tmp/err" "disk full" "disk full message"
no_leftovers "$tmp/full" "disk full"
expect 3 "disk full at the first byte" -- env LD_PRELOAD="$shim" KDRT_TEST_ENOSPC_AFTER=0 "$kdbuild" "$tmp/cube.obj" -o "$tmp/full/x.kdtree"
no_leftovers "$tmp/full" "disk full at the first byte"
# a failed save keeps the previous file intact
cp "$tmp/cube.kdtree" "$tmp/full/keep.kdtree"
expect 3 "disk full over an existing file" -- env LD_PRELOAD="$shim" KDRT_TEST_ENOSPC_AFTER=700 "$kdbuild" "$tmp/cube.obj" -o "$tmp/full/keep.kdtree"
checks=$((checks + 1))
cmp -s "$tmp/cube.kdtree" "$tmp/full/keep.kdtree" || { echo "FAIL: failed save damaged the old file"; failures=$((failures + 1)); }
checks=$((checks + 1))
[ "$(ls -A "$tmp/full")" = "keep.kdtree" ] || { echo "FAIL: leftovers after a failed overwrite"; ls -la "$tmp/full"; failures=$((failures + 1)); }

# a shared scene with materials, if present
if [ -n "${KDRT_SCENES:-}" ] && [ -f "$KDRT_SCENES/cornell-box/CornellBox-Original.obj" ]; then
    expect 0 "build the Cornell box" -- "$kdbuild" "$KDRT_SCENES/cornell-box/CornellBox-Original.obj" -o "$tmp/cb.kdtree"
    expect 0 "--info the Cornell box" -- "$kdbuild" --info "$tmp/cb.kdtree"
    grep_in "$tmp/out" "8 materials" "Cornell box materials"
fi

echo "$checks checks, $failures failures"
[ "$failures" -eq 0 ]
