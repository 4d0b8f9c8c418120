#!/bin/sh
# Install libkdrt into a temporary prefix with `meson install`, then build and run a small C and
# a small C++ program against it with `pkg-config --cflags --libs kdrt`.
# usage: install_test.sh BUILD_DIR SOURCE_DIR
set -eu
build=$1 src=$2
prefix=$(mktemp -d)
trap 'rm -rf "$prefix"' EXIT
meson install -C "$build" --destdir "$prefix" --quiet >/dev/null
root="$prefix$(meson introspect "$build" --buildoptions | python3 -c 'import json,sys; print([o["value"] for o in json.load(sys.stdin) if o["name"]=="prefix"][0])')"
pcdir=$(dirname "$(find "$root" -name kdrt.pc | head -n 1)")
[ -f "$pcdir/kdrt.pc" ] || { echo "FAIL: kdrt.pc not installed"; exit 1; }
# The .pc file names the configured prefix; point it at the staged copy.
export PKG_CONFIG_PATH="$pcdir"
flags=$(pkg-config --define-variable=prefix="$root" --cflags --libs kdrt)
libdir=$(pkg-config --define-variable=prefix="$root" --variable=libdir kdrt)
ls "$libdir"/libkdrt.so.* >/dev/null || { echo "FAIL: no versioned libkdrt.so.N"; exit 1; }
cc -std=c99 -Wall -Wextra -Werror -o "$prefix/use_c" "$src/tests/install/use_kdrt.c" $flags
c++ -std=c++11 -Wall -Wextra -Werror -x c++ -o "$prefix/use_cpp" "$src/tests/install/use_kdrt.c" $flags
LD_LIBRARY_PATH="$libdir" "$prefix/use_c"
LD_LIBRARY_PATH="$libdir" "$prefix/use_cpp"
echo "ok: installed library, header and pkg-config file work from C and C++"
