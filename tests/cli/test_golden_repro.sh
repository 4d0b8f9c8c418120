#!/bin/sh
# test_golden_repro.sh MAKE_GOLDEN GOLDEN_DIR CORNELL_OBJ
# make_golden (tests/golden/make_golden.c) writes every committed golden .kdtree file and the
# MANIFEST byte for byte, so the files can be regenerated after a format change and the diff
# shows only what the change did. Skipped (exit 77) without the shared Cornell box.
make_golden=$1 golden=$2 cornell=$3
if [ ! -f "$cornell" ]; then
    echo "SKIP: $cornell not found (the shared scenes folder ../shared/scenes is absent)"
    exit 77
fi
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$make_golden" "$tmp" "$cornell" || { echo "FAIL: make_golden exited with $?"; exit 1; }
fail=0
for f in "$golden"/*.kdtree "$golden"/MANIFEST; do
    b=$(basename "$f")
    if ! cmp -s "$f" "$tmp/$b"; then
        echo "FAIL: $b differs from what make_golden writes"
        fail=1
    fi
done
n=$(ls "$tmp" | grep -c '\.kdtree$')
m=$(ls "$golden" | grep -c '\.kdtree$')
if [ "$n" != "$m" ]; then
    echo "FAIL: make_golden wrote $n .kdtree files, tests/golden holds $m"
    fail=1
fi
[ "$fail" = 0 ] && echo "ok: $m golden files and the MANIFEST reproduced byte for byte"
exit $fail
