#!/bin/sh
# kdview under Xvfb: scripted keys (--keys, --keys-file) render and save numbered frames, move
# the camera (--print-camera), toggle AA/progressive/lights/background; --no-save saves nothing;
# real X key events through xdotool when it is installed. Exit 77 (skip) without xvfb-run or GL.
# usage: test_kdview.sh KDVIEW SCENE.obj
set -u
kdview=$1 scene=$2
command -v xvfb-run >/dev/null 2>&1 || { echo "SKIP: xvfb-run not installed"; exit 77; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
failures=0 checks=0
# Under AddressSanitizer (make sanitize) LeakSanitizer reports ~112 bytes allocated by Mesa's GL
# driver, which glfwTerminate() has unloaded by exit ("<unknown module>", so no suppression can
# name it). Leak checking is left off for kdview's process only; ASan's memory-error checks stay
# on, and the library's own allocations are leak-checked by every other test.
case "${ASAN_OPTIONS:-}" in *detect_leaks=1*) export ASAN_OPTIONS="$ASAN_OPTIONS:detect_leaks=0" ;; esac
xrun() { timeout 120 xvfb-run -a -s "-screen 0 640x480x24" "$@"; }
check() {  # check CONDITION-EXIT-CODE DESCRIPTION
    checks=$((checks + 1))
    if [ "$1" -eq 0 ]; then echo "ok: $2"; else echo "FAIL: $2"; failures=$((failures + 1)); fi
}

# Can a GL window open at all here?
xrun "$kdview" "$scene" --size 32x32 --no-save --keys "." >"$tmp/probe" 2>&1
rc=$?
if [ $rc -ne 0 ]; then
    if grep -q "cannot open\|cannot initialise GLFW" "$tmp/probe"; then
        echo "SKIP: no OpenGL window under Xvfb:"; cat "$tmp/probe"; exit 77
    fi
    echo "FAIL: probe run exit $rc"; cat "$tmp/probe"; exit 1
fi

# 1. still camera: one frame, saved
xrun "$kdview" "$scene" --size 96x64 --out-dir "$tmp/still" --keys "." --print-camera >"$tmp/still.txt" 2>&1
check $? "still run exits 0"
n=$(ls "$tmp/still" 2>/dev/null | grep -c '^scene_[0-9][0-9][0-9][0-9]\.png$')
[ "$n" -ge 1 ]; check $? "still run saved a frame ($n)"
grep '^camera ' "$tmp/still.txt" >"$tmp/cam0"

# 2. scripted moves: orbit, tilt, zoom, each waited for ('.'), plus toggles
xrun "$kdview" "$scene" --size 96x64 --out-dir "$tmp/moves" --keys ".8.6.w.z.x.i.o.g.l.k.h." \
    --key-delay 10 --print-camera >"$tmp/moves.txt" 2>&1
check $? "scripted run exits 0"
n=$(ls "$tmp/moves" | grep -c '^scene_[0-9][0-9][0-9][0-9]\.png$')
[ "$n" -ge 11 ]; check $? "scripted run saved a frame per change ($n >= 11)"
[ -f "$tmp/moves/scene_0001.png" ] && [ -f "$tmp/moves/scene_0002.png" ]; check $? "numbered from scene_0001.png"
! cmp -s "$tmp/moves/scene_0001.png" "$tmp/moves/scene_0002.png"; check $? "the orbit changed the image"
grep '^camera ' "$tmp/moves.txt" >"$tmp/cam1"
[ -s "$tmp/cam1" ] && ! cmp -s "$tmp/cam0" "$tmp/cam1"; check $? "the camera moved ($(cat "$tmp/cam1"))"
grep -q "adaptive supersampling on" "$tmp/moves.txt"; check $? "i toggles adaptive supersampling"
grep -q "progressive off" "$tmp/moves.txt"; check $? "o toggles progressive rendering"
grep -q "^light 1 at" "$tmp/moves.txt" && grep -q "removed light" "$tmp/moves.txt"; check $? "l adds and k removes a light"
grep -q "kdview keys:" "$tmp/moves.txt"; check $? "h prints the help"

# 2b. p on a mesh without materials: the presets reach the default material
printf 'v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nf 1 2 3\nf 1 3 4\n' >"$tmp/bare.obj"
xrun "$kdview" "$tmp/bare.obj" --size 48x32 --out-dir "$tmp/bare" --keys ".p.p." >"$tmp/bare.txt" 2>&1
check $? "p on a bare mesh exits 0"
grep -q "surface: matte clay" "$tmp/bare.txt" && grep -q "surface: shiny plastic" "$tmp/bare.txt"
check $? "p cycles the surfaces of a mesh without materials"
! cmp -s "$tmp/bare/scene_0001.png" "$tmp/bare/scene_0002.png"; check $? "the preset changed the image"

# 3. the same keys from a file and stdin; --no-save writes nothing
printf '.4.\n' >"$tmp/keys.txt"
xrun "$kdview" "$scene" --size 64x48 --out-dir "$tmp/file" --keys-file "$tmp/keys.txt" >"$tmp/file.txt" 2>&1
check $? "--keys-file run exits 0"
[ "$(ls "$tmp/file" | wc -l)" -ge 2 ]; check $? "--keys-file saved frames"
printf '5.' | xrun "$kdview" "$scene" --size 64x48 --no-save --out-dir "$tmp/nosave" --keys-file - >"$tmp/nosave.txt" 2>&1
check $? "--keys-file - (stdin) with --no-save exits 0"
[ ! -e "$tmp/nosave" ] || [ -z "$(ls "$tmp/nosave")" ]; check $? "--no-save saved nothing"
grep -q "frames saved: 0" "$tmp/nosave.txt"; check $? "--no-save reports 0 saved"

# 4. usage errors
"$kdview" >/dev/null 2>&1; [ $? -eq 1 ]; check $? "no input: exit 1"
"$kdview" "$scene" --grid 3 >/dev/null 2>&1; [ $? -eq 1 ]; check $? "--grid 3: exit 1"
"$kdview" "$scene" --bogus >/dev/null 2>&1; [ $? -eq 1 ]; check $? "unknown option: exit 1"
xrun "$kdview" "$tmp/missing.obj" --keys "." >/dev/null 2>&1; [ $? -eq 2 ]; check $? "missing scene: exit 2"

# 5. real key events through the X server
if command -v xdotool >/dev/null 2>&1; then
    cat >"$tmp/xdo.sh" <<'XEOF'
#!/bin/sh
"$1" "$2" --size 64x48 --out-dir "$3" --print-camera >"$3.txt" 2>&1 &
pid=$!
wid=""
# Waits are polls with generous limits: under a loaded test run (CI runs the suites in
# parallel on two cores) the window and the frames can take seconds to appear.
for i in $(seq 1 600); do
    wid=$(xdotool search --name '^kdview' 2>/dev/null | head -1)
    [ -n "$wid" ] && break
    sleep 0.1
done
[ -n "$wid" ] || { kill $pid; exit 3; }
sleep 0.5
xdotool windowfocus --sync "$wid"
xdotool key --delay 300 8 Left z
# the first frame and one per key: wait for them to be saved before quitting
for i in $(seq 1 600); do
    [ "$(ls "$3" 2>/dev/null | wc -l)" -ge 4 ] && break
    sleep 0.1
done
xdotool key q
wait $pid
XEOF
    xrun sh "$tmp/xdo.sh" "$kdview" "$scene" "$tmp/xdo"
    check $? "xdotool run exits 0"
    n=$(ls "$tmp/xdo" 2>/dev/null | wc -l)
    [ "$n" -ge 3 ]; check $? "xdotool keys rendered and saved frames ($n >= 3)"
    grep '^camera ' "$tmp/xdo.txt" >"$tmp/cam2"
    [ -s "$tmp/cam2" ] && ! cmp -s "$tmp/cam0" "$tmp/cam2"; check $? "xdotool keys moved the camera"
else
    echo "note: xdotool not installed; X key events not tested"
fi

echo "$checks checks, $failures failures"
[ "$failures" -eq 0 ]
