#!/bin/sh
# The shared library exports exactly the functions that include/kdrt.h declares with KDRT_API,
# and those are exactly the symbols listed in lib/kdrt.map.
# usage: check_exports.sh LIBKDRT.so kdrt.h kdrt.map
set -eu
lib=$1 header=$2 map=$3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
nm -D --defined-only "$lib" | awk '$2 == "T" { sub(/@.*/, "", $3); print $3 }' | sort -u > "$tmp/exported"
# Function names in KDRT_API declarations (the name directly before the first '(').
# Preprocess (drops comments) with KDRT_API turned into a marker, then take the identifier before
# the '(' that follows each marker.
${CC:-cc} -E -P -DKDRT_API=KDRT_API_MARK "$header" | tr '\n' ' ' | grep -o 'KDRT_API_MARK[^;(]*(' |
    sed 's/[[:space:]]*($//' | awk '{ n = $NF; sub(/^\*+/, "", n); print n }' | sort -u > "$tmp/declared"
sed -n '/global:/,/local:/p' "$map" | grep -o 'kdrt_[a-z0-9_]*' | sort -u > "$tmp/mapped"
status=0
if ! diff -u "$tmp/declared" "$tmp/exported" > "$tmp/d1"; then
    echo "FAIL: header declarations (-) differ from exported symbols (+):"; cat "$tmp/d1"; status=1
fi
if ! diff -u "$tmp/mapped" "$tmp/exported" > "$tmp/d2"; then
    echo "FAIL: version-script symbols (-) differ from exported symbols (+):"; cat "$tmp/d2"; status=1
fi
if nm -D --defined-only "$lib" | awk '{print $3}' | grep -q '^kdrt__'; then
    echo "FAIL: internal kdrt__ symbols are exported"; status=1
fi
n=$(wc -l < "$tmp/exported")
[ "$status" -eq 0 ] && echo "ok: $n exported symbols match kdrt.h and kdrt.map"
exit $status
