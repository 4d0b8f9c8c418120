#!/bin/sh
# replay.sh EXE PATTERN... - run a fuzz replay driver (replay.c) over the files the shell
# patterns match; fails when they match nothing, so a moved corpus cannot pass silently.
set -eu
exe=$1
shift
files=""
for pattern in "$@"; do
    for f in $pattern; do
        [ -f "$f" ] && files="$files $f"
    done
done
if [ -z "$files" ]; then
    echo "replay.sh: no inputs match $*" >&2
    exit 1
fi
# shellcheck disable=SC2086
exec "$exe" $files
