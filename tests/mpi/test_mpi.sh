#!/bin/sh
# Distributed rendering under `mpirun --oversubscribe -np 3` on one machine (suite 'mpi').
#   test_mpi.sh KDRENDER_MPI KDRENDER KDBUILD DEMO.obj PYTHON_EXAMPLE LIBKDRT
# Checks: a distributed image is bit-identical to kdrender's single-process render (two tilings,
# with and without the cost pre-pass, adaptive AA); a frame sequence writes every frame exactly
# once (journal) and each frame equals kdrender --frames; a rerun skips all; a run whose rank is
# killed lists its unfinished frames and a rerun completes them; ranks mapping different scenes
# stop with a clear message; the mpi4py example gives the same frames. Skips (77) without mpirun.
set -u
MPI_TOOL=$1 KDRENDER=$2 KDBUILD=$3 DEMO=$4 PYEXAMPLE=$5 LIBKDRT=$6

command -v mpirun >/dev/null 2>&1 || { echo "SKIP: mpirun not found (apt-get install openmpi-bin)"; exit 77; }
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1
MPIRUN="mpirun --oversubscribe -np 3"
# Under AddressSanitizer (make sanitize), Open MPI's own allocations still held at MPI_Finalize
# (hundreds of them, in libmpi and its dlopened components) would fail every rank's leak check;
# leak checking is off for this suite, ASan's memory-error checks stay on. The library's own
# allocations are leak-checked by the unit and cli suites.
case "${ASAN_OPTIONS:-}" in *detect_leaks=1*) export ASAN_OPTIONS="$ASAN_OPTIONS:detect_leaks=0" ;; esac

T=$(mktemp -d "${TMPDIR:-/tmp}/kdrt-mpi.XXXXXX") || exit 1
trap 'rm -rf "$T"' EXIT
fails=0
ok() { echo "ok   $1"; }
bad() { echo "FAIL $1"; fails=$((fails + 1)); }

"$KDBUILD" "$DEMO" -o "$T/demo.kdtree" -q || { echo "kdbuild failed"; exit 1; }

# --- one large image: bit-identical to one process -------------------------------------------
common="--size 301x187 --aa adaptive --threads 1"
"$KDRENDER" "$T/demo.kdtree" $common -o "$T/ref.pfm" -q || { echo "kdrender failed"; exit 1; }
$MPIRUN "$MPI_TOOL" "$T/demo.kdtree" $common --mpi-tile 32 --prepass 4 -o "$T/mpi.pfm" -q \
    --json >"$T/image.json" 2>"$T/image.err"
if [ $? -eq 0 ] && cmp -s "$T/ref.pfm" "$T/mpi.pfm"; then ok "image, 3 ranks, 32px tiles by pre-pass cost == kdrender"
else bad "image, 3 ranks, 32px tiles"; cat "$T/image.err"; fi
# every tile once: 10 x 6 tiles
grep -q '"items": 60, "items_done": 60' "$T/image.json" && ok "image: 60 tiles, 60 done" || { bad "tile count"; cat "$T/image.json"; }
$MPIRUN "$MPI_TOOL" "$T/demo.kdtree" $common --mpi-tile 17 --prepass 0 --prefetch 1 \
    -o "$T/mpi2.pfm" -q 2>"$T/image2.err"
if [ $? -eq 0 ] && cmp -s "$T/ref.pfm" "$T/mpi2.pfm"; then ok "image, 17px tiles, row-major, no prefetch == kdrender"
else bad "image, 17px tiles"; cat "$T/image2.err"; fi

# --- --light and --material: applied identically on every rank (image and frames) -------------
lm="--size 120x90 --threads 1 --light point:0,1.5,1:1,0.9,0.8:2 --light spot:0,1.9,0:0,-1,0:40
    --light area:-0.2,1.9,-0.2:0.4,0,0:0,0,0.4 --attenuation 1,0,0.1 --material mirror:reflect=0.5:kd=0.1,0.1,0.1
    --area-samples 4"
"$KDRENDER" "$T/demo.kdtree" $lm -o "$T/lref.pfm" -q || { echo "kdrender --light failed"; exit 1; }
$MPIRUN "$MPI_TOOL" "$T/demo.kdtree" $lm --mpi-tile 32 --prepass 4 -o "$T/lmpi.pfm" -q 2>"$T/light.err"
if [ $? -eq 0 ] && cmp -s "$T/lref.pfm" "$T/lmpi.pfm"; then ok "image with --light/--material == kdrender"
else bad "image with --light/--material"; cat "$T/light.err"; fi
# the flags must change the picture, or the comparison above proves nothing
"$KDRENDER" "$T/demo.kdtree" --size 120x90 --threads 1 -o "$T/lplain.pfm" -q &&
    ! cmp -s "$T/lref.pfm" "$T/lplain.pfm" && ok "--light/--material change the image" || bad "--light/--material had no effect"
mkdir "$T/lref" "$T/lseq"
"$KDRENDER" "$T/demo.kdtree" $lm --frames 3 -o "$T/lref/f.pfm" -q || { echo "kdrender --light --frames failed"; exit 1; }
$MPIRUN "$MPI_TOOL" "$T/demo.kdtree" $lm --frames 3 -o "$T/lseq/f.pfm" -q 2>"$T/lseq.err"
rc=$?
same=0
for f in 1 2 3; do cmp -s "$T/lref/f_000$f.pfm" "$T/lseq/f_000$f.pfm" && same=$((same + 1)); done
[ $rc -eq 0 ] && [ $same -eq 3 ] && ok "frames with --light/--material: 3 of 3 == kdrender" ||
    { bad "frames with --light/--material: exit $rc, $same of 3 identical"; cat "$T/lseq.err"; }
$MPIRUN "$MPI_TOOL" "$T/demo.kdtree" --size 8x8 --material nosuch:kd=1,0,0 -o "$T/x.png" -q 2>"$T/nomat.err"
rc=$?
[ $rc -eq 1 ] && [ "$(grep -c 'no material of that name' "$T/nomat.err")" -eq 1 ] &&
    ok "unknown --material: exit 1, reported once (rank 0)" || { bad "unknown --material: exit $rc"; cat "$T/nomat.err"; }

# --- frame sequence: every frame once, equal to kdrender --frames ----------------------------
fr="--size 96x64 --threads 1 --frames 9"
mkdir "$T/ref" "$T/seq"
"$KDRENDER" "$T/demo.kdtree" $fr -o "$T/ref/f.pfm" -q || { echo "kdrender --frames failed"; exit 1; }
$MPIRUN "$MPI_TOOL" "$T/demo.kdtree" $fr -o "$T/seq/f.pfm" -q 2>"$T/seq.err"
rc=$?
J="$T/seq/f.pfm.journal"
[ $rc -eq 0 ] && ok "frames: exit 0" || { bad "frames: exit $rc"; cat "$T/seq.err"; }
dups=$(awk '/^done/ {n[$2]++} END {for (f in n) if (n[f] != 1) print f}' "$J")
ndone=$(grep -c '^done' "$J")
[ "$ndone" -eq 9 ] && [ -z "$dups" ] && ok "frames: journal has 9 frames done, each once" || bad "frames: $ndone done, duplicates '$dups'"
same=0
for f in 1 2 3 4 5 6 7 8 9; do cmp -s "$T/ref/f_000$f.pfm" "$T/seq/f_000$f.pfm" && same=$((same + 1)); done
[ $same -eq 9 ] && ok "frames: all 9 bit-identical to kdrender --frames" || bad "frames: $same of 9 identical"
[ "$(ls "$T/seq" | grep -c '^f_')" -eq 9 ] && ok "frames: no stray temporary files" || { bad "stray files"; ls "$T/seq"; }
# rerun: everything on disk, nothing rendered
$MPIRUN "$MPI_TOOL" "$T/demo.kdtree" $fr -o "$T/seq/f.pfm" -q 2>"$T/seq2.err"
rc=$?
run2=$(awk '/^run/ {r++} r == 2' "$J")
[ $rc -eq 0 ] && [ "$(echo "$run2" | grep -c '^skip')" -eq 9 ] && [ "$(echo "$run2" | grep -c '^done')" -eq 0 ] &&
    ok "frames: rerun skips all 9" || { bad "rerun: exit $rc"; echo "$run2"; }

# --- a killed rank: unfinished frames listed, a rerun completes them -------------------------
kf="--size 160x120 --aa 3 --threads 1 --frames 40"
mkdir "$T/kill"
J="$T/kill/f.png.journal"
$MPIRUN "$MPI_TOOL" "$T/demo.kdtree" $kf -o "$T/kill/f.png" -q >/dev/null 2>"$T/kill.err" &
job=$!
i=0
while [ $i -lt 600 ]; do
    n=$(grep -c '^done' "$J" 2>/dev/null)
    [ "${n:-0}" -ge 3 ] && break
    sleep 0.05
    i=$((i + 1))
done
victim=$(awk '$1 == "rank" && $2 == 1 {print $6}' "$J")
[ -n "$victim" ] && kill -9 "$victim" 2>/dev/null
wait $job
rc=$?
on_disk=$(ls "$T/kill" | grep -c '^f_.*png$')
if grep -q '^end complete' "$J"; then
    echo "note: the run finished before the kill (machine too fast); the resume check is weaker"
fi
# Rank 0 lists the unfinished frames when mpirun sends it SIGTERM; on a loaded machine mpirun may
# escalate to SIGKILL first (exit 137), and then only the journal survives: the resumed run below
# must report them ("previous run ... did not finish"), which is checked separately.
if [ $rc -ne 0 ] && [ "$on_disk" -lt 40 ] && grep -q 'unfinished' "$T/kill.err"; then
    ok "killed rank 1 (pid $victim): exit $rc, $on_disk of 40 frames on disk, unfinished frames listed"
    grep -A3 'unfinished' "$T/kill.err" | sed 's/^/     /'
elif [ $rc -ne 0 ] && [ "$on_disk" -lt 40 ] && ! grep -q '^end complete' "$J"; then
    ok "killed rank 1 (pid $victim): exit $rc, $on_disk of 40 frames on disk; rank 0 was killed before it could list them (journal kept)"
else
    bad "killed run: exit $rc, $on_disk on disk"; cat "$T/kill.err"
fi
$MPIRUN "$MPI_TOOL" "$T/demo.kdtree" $kf -o "$T/kill/f.png" -q 2>"$T/resume.err"
rc=$?
on_disk=$(ls "$T/kill" | grep -c '^f_.*png$')
dups=$(awk '/^done/ {n[$2]++} END {for (f in n) if (n[f] != 1) print f}' "$J")
[ $rc -eq 0 ] && [ "$on_disk" -eq 40 ] && [ -z "$dups" ] && grep -q '^end complete' "$J" &&
    ok "resumed: exit 0, 40 of 40 frames, no frame rendered twice" ||
    { bad "resume: exit $rc, $on_disk on disk, twice: '$dups'"; cat "$T/resume.err"; }
grep -q 'previous run .* did not finish' "$T/resume.err" && ok "resume reported the previous run's unfinished frames" ||
    bad "resume did not report the previous run"
mkdir "$T/kref"
"$KDRENDER" "$T/demo.kdtree" $kf -o "$T/kref/f.png" -q
same=0
for p in "$T"/kref/f_*.png; do cmp -s "$p" "$T/kill/$(basename "$p")" && same=$((same + 1)); done
[ $same -eq 40 ] && ok "resumed frames: 40 of 40 identical to kdrender" || bad "resumed frames: $same of 40 identical"

# --- ranks mapping different scenes stop with a clear message --------------------------------
printf 'v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n' >"$T/tri.obj"
"$KDBUILD" "$T/tri.obj" -o "$T/tri.kdtree" -q
mpirun --oversubscribe -np 1 "$MPI_TOOL" "$T/demo.kdtree" --size 32x32 -o "$T/x.png" -q : \
    -np 2 "$MPI_TOOL" "$T/tri.kdtree" --size 32x32 -o "$T/x.png" -q >/dev/null 2>"$T/mismatch.err"
rc=$?
if [ $rc -ne 0 ] && grep -q 'rank 1 .*different scene' "$T/mismatch.err" && [ ! -e "$T/x.png" ]; then
    ok "scene hash mismatch: exit $rc, '$(grep -o 'rank 1 ([^)]*) has a different scene' "$T/mismatch.err")'"
else bad "scene mismatch: exit $rc"; cat "$T/mismatch.err"; fi

# --- the mpi4py example gives kdrender's frames ----------------------------------------------
PY=""
for p in python3 /usr/bin/python3; do
    if "$p" -c 'import mpi4py, numpy' 2>/dev/null; then PY=$p; break; fi
done
if [ -n "$PY" ]; then
    mkdir "$T/py"
    KDRT_LIBRARY=$LIBKDRT PYTHONPATH=$(dirname "$PYEXAMPLE")/.. $MPIRUN "$PY" "$PYEXAMPLE" "$T/demo.kdtree" \
        --size 96x64 --threads 1 --frames 9 -o "$T/py/f.pfm" 2>"$T/py.err"
    rc=$?
    same=0
    for f in 1 2 3 4 5 6 7 8 9; do cmp -s "$T/ref/f_000$f.pfm" "$T/py/f_000$f.pfm" && same=$((same + 1)); done
    [ $rc -eq 0 ] && [ $same -eq 9 ] && ok "python mpi_frames.py: 9 of 9 frames identical to kdrender" ||
        { bad "python example: exit $rc, $same of 9 identical"; cat "$T/py.err"; }
else
    echo "skip python example: no python3 with mpi4py and numpy (apt-get install python3-mpi4py)"
fi

[ $fails -eq 0 ] && echo "all MPI checks passed" || echo "$fails MPI check(s) failed"
[ $fails -eq 0 ]
