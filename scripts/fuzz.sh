#!/bin/sh
# fuzz.sh - build and run the libFuzzer targets of tests/fuzz (OBJ, MTL and .kdtree readers).
#
#   scripts/fuzz.sh                 build, make the seed corpora, run each target FUZZ_TIME s
#   scripts/fuzz.sh build           build only (build-fuzz/fuzz_{obj,mtl,kdtree})
#   scripts/fuzz.sh run obj [ARGS]  run one target with extra libFuzzer arguments
#                                   (e.g. -runs=10000000 -jobs=1), corpus build-fuzz/corpus/obj
#   scripts/fuzz.sh long [TARGET..] the issue-9 acceptance run: FUZZ_RUNS (default 10000000)
#                                   executions per target, one after the other, under nice -n 5;
#                                   corpus build-fuzz/long/TARGET (seeded from the seed corpus,
#                                   kept between runs), log build-fuzz/long-TARGET.log
#
# Rates (2 shared cores, load average 5-6, ASan+UBSan, -max_len=16384), before -> after the
# 4 KiB read chunk and the coverage-free builder/renderer: obj ~1900 -> 2200-4400 exec/s, mtl
# ~1800 -> 4500-7400, kdtree ~16000 -> 9400-10200 (unchanged target; the lower figure is the
# loaded machine). See docs/bad-input.md for the long-run figures.
#
# Environment: FUZZ_TIME (seconds per target, default 60), FUZZ_TARGETS (default
# "obj mtl kdtree"), FUZZ_BUILD (default build-fuzz), KDRT_SCENES (default ../shared/scenes),
# CC (default clang-14, then clang). Needs clang with the compiler-rt fuzzer runtime and
# libomp (Debian: clang-14 libclang-rt-14-dev libomp-14-dev). Exit status 1 when a target
# reports a crash, a leak or a sanitizer error; the reproducer is left in FUZZ_BUILD/artifacts.
set -eu

ROOT=$(cd "$(dirname "$0")/.." && pwd)
B=${FUZZ_BUILD:-$ROOT/build-fuzz}
SCENES=${KDRT_SCENES:-$ROOT/../shared/scenes}
TIME=${FUZZ_TIME:-60}
TARGETS=${FUZZ_TARGETS:-obj mtl kdtree}

find_cc() {
    if [ -n "${CC:-}" ]; then echo "$CC"; return; fi
    for c in clang-14 clang; do
        if command -v $c >/dev/null 2>&1; then echo $c; return; fi
    done
    echo "fuzz.sh: clang not found (apt-get install -y clang libclang-rt-14-dev libomp-14-dev)" >&2
    exit 1
}

build() {
    CCX=$(find_cc)
    mkdir -p "$B/obj" "$B/artifacts"
    # libomp for clang's -fopenmp; GCC's libgomp does not serve clang's OpenMP calls.
    if ! echo 'int main(void){return 0;}' | $CCX -fopenmp -x c - -o "$B/omp-check" 2>/dev/null; then
        if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
            apt-get install -y libomp-14-dev >/dev/null
        else
            echo "fuzz.sh: clang -fopenmp does not link; install libomp-14-dev" >&2
            exit 1
        fi
    fi
    SAN="-fsanitize=address,undefined -fno-sanitize-recover=undefined"
    # A 4 KiB read chunk (lib/io/text.h) instead of 1 MiB: the inputs (<= 16 KiB) then cross chunk
    # boundaries and grow the buffer, and no 1 MiB mmap+poison per input dominates the run time.
    CFLAGS="-std=gnu99 -O1 -g -fno-omit-frame-pointer -fopenmp -D_GNU_SOURCE -DKDRT_BUILDING_LIBRARY -DKDRT__TEXT_CHUNK=4096"
    INC="-I$ROOT/include -I$ROOT/lib -I/usr/include/stb"
    objs=""
    # The sources lib/meson.build lists (and that exist), as the meson build takes them: every
    # quoted 'dir/file.c' token, however many the list puts on a line.
    srcs=$(grep -o "'[a-z_]*/[a-z_]*\.c'" "$ROOT/lib/meson.build" | tr -d "'")
    [ -n "$srcs" ] || { echo "fuzz.sh: no sources found in lib/meson.build" >&2; exit 1; }
    for src in $srcs; do
        [ -f "$ROOT/lib/$src" ] || continue
        o="$B/obj/$(echo "$src" | tr / _ | sed 's/\.c$/.o/')"
        if [ ! -f "$o" ] || [ "$ROOT/lib/$src" -nt "$o" ] || [ -n "$(find "$ROOT/lib" -name '*.h' -newer "$o" | head -1)" ]; then
            # The tree builder and the renderer run under ASan+UBSan but without coverage
            # feedback: they are there to check that what the readers accept is safe to build
            # and shade, and their instrumented loops (4096-bucket radix passes per small build)
            # took most of each OBJ/MTL execution while steering the corpus towards geometry
            # rather than reader paths.
            case "$src" in
            kdtree/build.c | render/*) cov="" ;;
            *) cov="-fsanitize=fuzzer-no-link" ;;
            esac
            $CCX $CFLAGS $INC $SAN $cov -c "$ROOT/lib/$src" -o "$o"
        fi
        objs="$objs $o"
    done
    for t in obj mtl kdtree; do
        $CCX $CFLAGS $INC $SAN -fsanitize=fuzzer "$ROOT/tests/fuzz/fuzz_$t.c" $objs \
            -o "$B/fuzz_$t" -lz -lxxhash -lm -lpthread
    done
}

# Seeds: the checked-in ones, the golden files, and small self-contained pieces of the shared
# scenes (the first vertices of each mesh with the faces that use only them, whole small files).
obj_piece() { # file -> at most 60 v/vt/vn and the faces that reference only those, <= 8 KB
    awk 'BEGIN { nv = nt = nn = 0 }
         { sub(/\r$/, "") }
         $1 == "v" { if (++nv <= 60) print; next }
         $1 == "vt" { if (++nt <= 60) print; next }
         $1 == "vn" { if (++nn <= 60) print; next }
         $1 == "f" { ok = 1
                     for (i = 2; i <= NF; i++) { split($i, c, "/")
                         for (k in c) if (c[k] != "" && (c[k] + 0 > 60 || c[k] + 0 < -60)) ok = 0 }
                     if (ok && faces++ < 100) print; next }
         $1 == "mtllib" || $1 == "usemtl" || $1 == "g" || $1 == "o" || $1 == "s" || $1 == "#" { print }' |
        head -c 8192
}

corpus() {
    C="$B/corpus"
    mkdir -p "$C/obj" "$C/mtl" "$C/kdtree"
    for t in obj mtl kdtree; do
        [ -d "$ROOT/tests/fuzz/corpus/$t" ] && cp "$ROOT/tests/fuzz/corpus/$t"/* "$C/$t/" 2>/dev/null || true
        [ -d "$ROOT/tests/fuzz/regressions" ] && for f in "$ROOT/tests/fuzz/regressions"/*."$t"; do
            [ -f "$f" ] && cp "$f" "$C/$t/"
        done
    done
    cp "$ROOT"/tests/golden/*.kdtree "$C/kdtree/"
    cp "$ROOT"/tests/data/obj/*.obj "$C/obj/" 2>/dev/null || true
    cp "$ROOT"/tests/data/obj/*.mtl "$C/mtl/" 2>/dev/null || true
    if [ -d "$SCENES" ]; then
        for f in $(cd "$SCENES" && find . -name '*.obj' -o -name '*.obj.gz' | sort); do
            n=$(echo "$f" | sed 's|^\./||; s|/|_|g; s|\.gz$||')
            [ -f "$C/obj/seed-$n" ] && continue
            case "$f" in
            *.gz) gzip -dc "$SCENES/$f" | head -n 200000 | obj_piece > "$C/obj/seed-$n" || true ;;
            *) obj_piece < "$SCENES/$f" > "$C/obj/seed-$n" ;;
            esac
        done
        for f in $(cd "$SCENES" && find . -name '*.mtl' | sort); do
            n=$(echo "$f" | sed 's|^\./||; s|/|_|g')
            head -c 8192 "$SCENES/$f" > "$C/mtl/seed-$n"
        done
        # one whole small scene, and one gzip stream
        cp "$SCENES/cornell-box/CornellBox-Original.obj" "$C/obj/seed-cornell-whole.obj"
        obj_piece < "$SCENES/suzanne.obj" | gzip -9 > "$C/obj/seed-suzanne.obj.gz"
    else
        echo "fuzz.sh: $SCENES not found; seeding from tests/ only" >&2
    fi
}

run() {
    t=$1
    shift
    dict=""
    [ -f "$ROOT/tests/fuzz/$t.dict" ] && dict="-dict=$ROOT/tests/fuzz/$t.dict"
    # stdin from /dev/null: an input naming /dev/stdin as its mtllib must not hang the run.
    "$B/fuzz_$t" $dict -max_len=16384 -timeout=10 -rss_limit_mb=2048 -use_value_profile=0 \
        -detect_leaks=1 -artifact_prefix="$B/artifacts/$t-" -print_final_stats=1 "$@" \
        "${CORPUS:-$B/corpus}/$t" < /dev/null
}

case "${1:-all}" in
build) build ;;
run) shift; t=$1; shift; build; corpus; run "$t" "$@" ;;
all)
    build
    corpus
    status=0
    for t in $TARGETS; do
        echo "== fuzz_$t: $TIME s"
        if ! run "$t" -max_total_time="$TIME" > "$B/fuzz_$t.log" 2>&1; then
            status=1
            echo "fuzz_$t FAILED; see $B/fuzz_$t.log and $B/artifacts/" >&2
            tail -40 "$B/fuzz_$t.log" >&2
        else
            grep -E '^stat::number_of_executed_units|^#[0-9]+.*DONE' "$B/fuzz_$t.log" | tail -2
        fi
    done
    exit $status
    ;;
long)
    shift
    build
    corpus
    status=0
    for t in ${*:-$TARGETS}; do
        mkdir -p "$B/long/$t"
        cp -n "$B/corpus/$t"/* "$B/long/$t/" 2>/dev/null || true
        echo "== fuzz_$t: ${FUZZ_RUNS:-10000000} runs, log $B/long-$t.log"
        if ! CORPUS="$B/long" nice -n 5 "$0" run-only "$t" -runs="${FUZZ_RUNS:-10000000}" \
            > "$B/long-$t.log" 2>&1; then
            status=1
            echo "fuzz_$t FAILED; see $B/long-$t.log and $B/artifacts/" >&2
        fi
        grep -E '^Done|^stat::(number_of_executed_units|average_exec_per_sec|peak_rss)' "$B/long-$t.log"
    done
    exit $status
    ;;
run-only) shift; t=$1; shift; run "$t" "$@" ;;
*) echo "usage: $0 [build | run TARGET [libFuzzer args] | long [TARGET..] | all]" >&2; exit 2 ;;
esac
