#!/bin/sh
# Command-line behaviour of kdrender: exit codes and messages, output formats by extension,
# --json, --frames numbering, identical images for any thread count and schedule, .kdtree input.
# usage: test_kdrender.sh KDRENDER KDBUILD|none SCENE.obj
set -u
kdrender=$1 kdbuild=$2 scene=$3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
failures=0 checks=0

# expect CODE DESCRIPTION -- command...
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
grep_in() {
    checks=$((checks + 1))
    if ! grep -q -- "$2" "$1"; then
        echo "FAIL: $3: '$2' not in $(basename "$1"):"; sed 's/^/  /' "$1"
        failures=$((failures + 1))
    fi
}
check() {
    checks=$((checks + 1))
    if ! eval "$1"; then echo "FAIL: $2"; failures=$((failures + 1)); fi
}

small="--size 24x16 --area-samples 1 -q"
expect 0 "--help" -- "$kdrender" --help
grep_in "$tmp/out" "usage: kdrender" "--help text"
grep_in "$tmp/out" "point:X,Y,Z" "--help documents --light"
expect 1 "no arguments" -- "$kdrender"
expect 1 "unknown option" -- "$kdrender" "$scene" -o "$tmp/a.png" --frobnicate
grep_in "$tmp/err" "unknown option" "unknown option message"
expect 1 "missing output" -- "$kdrender" "$scene"
expect 1 "bad --size" -- "$kdrender" "$scene" -o "$tmp/a.png" --size 10y10
expect 1 "bad --aa" -- "$kdrender" "$scene" -o "$tmp/a.png" --aa sometimes
expect 1 "bad --schedule" -- "$kdrender" "$scene" -o "$tmp/a.png" --schedule fair
expect 1 "bad --light" -- "$kdrender" "$scene" -o "$tmp/a.png" --light point:1,2
expect 1 "bad output extension" -- "$kdrender" "$scene" -o "$tmp/a.bmp"
expect 1 "unknown material" -- "$kdrender" "$scene" -o "$tmp/a.png" $small --material nosuch:kd=1,0,0
expect 1 "degenerate camera" -- "$kdrender" "$scene" -o "$tmp/a.png" $small --eye 0,5,0 --look-at 0,0,0
expect 2 "missing input" -- "$kdrender" "$tmp/nonexistent.obj" -o "$tmp/a.png"
grep_in "$tmp/err" "nonexistent.obj" "missing input names the file"
printf 'v 0 0 0\nf 1 2 3\n' >"$tmp/bad.obj"
expect 2 "malformed input" -- "$kdrender" "$tmp/bad.obj" -o "$tmp/a.png"
expect 3 "unwritable output" -- "$kdrender" "$scene" -o "$tmp/no/such/dir/a.png" $small
check '[ -z "$(ls "$tmp" | grep -v "^bad.obj$" | grep -v "^out$" | grep -v "^err$")" ]' "no leftovers after failures"

expect 0 "png" -- "$kdrender" "$scene" -o "$tmp/a.png" $small
check '[ "$(od -An -tx1 -N4 "$tmp/a.png" | tr -d " ")" = "89504e47" ]' "PNG signature"
check '[ ! -s "$tmp/err" ]' "-q prints nothing"
# the default material (triangles without one): '*' and 'default' reach it
printf 'v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nf 1 2 3\nf 1 3 4\n' > "$tmp/bare.obj"
expect 0 "bare mesh, built-in default material" -- "$kdrender" "$tmp/bare.obj" -o "$tmp/bare0.ppm" $small --background 0,0,0
expect 0 "bare mesh, --material default:" -- "$kdrender" "$tmp/bare.obj" -o "$tmp/bare1.ppm" $small --background 0,0,0 \
    --material 'default:kd=0,0,0:ks=0,0,0:ka=0,0,0'
check '[ "$(tail -c +14 "$tmp/bare1.ppm" | od -An -v -tu1 | tr -s " " "\n" | grep -v "^$" | sort -u)" = 0 ]' \
    "a black default material renders black"
check '[ "$(tail -c +14 "$tmp/bare0.ppm" | od -An -v -tu1 | tr -s " " "\n" | grep -v "^$" | sort -u | wc -l)" -gt 1 ]' \
    "the built-in default material is lit"
expect 0 "bare mesh, --material '*:'" -- "$kdrender" "$tmp/bare.obj" -o "$tmp/bare2.ppm" $small --background 0,0,0 \
    --material '*:kd=0,0,0:ks=0,0,0:ka=0,0,0'
check 'cmp -s "$tmp/bare1.ppm" "$tmp/bare2.ppm"' "'*' includes the default material"
expect 0 "ppm" -- "$kdrender" "$scene" -o "$tmp/a.ppm" $small
check '[ "$(head -c 2 "$tmp/a.ppm")" = "P6" ]' "PPM magic"
expect 0 "pfm, 1 thread static" -- "$kdrender" "$scene" -o "$tmp/t1.pfm" $small --aa adaptive --threads 1 --schedule static
check '[ "$(head -c 2 "$tmp/t1.pfm")" = "PF" ]' "PFM magic"
expect 0 "hdr" -- "$kdrender" "$scene" -o "$tmp/a.hdr" $small
check '[ "$(head -c 10 "$tmp/a.hdr")" = "#?RADIANCE" ]' "Radiance HDR magic"
expect 0 "pfm, 2 threads guided" -- "$kdrender" "$scene" -o "$tmp/t2.pfm" $small --aa adaptive --threads 2 --schedule guided,2 --tile 5
check 'cmp -s "$tmp/t1.pfm" "$tmp/t2.pfm"' "same image for 1 and 2 threads"
expect 0 "camera flags, lights, materials" -- "$kdrender" "$scene" -o "$tmp/c.png" $small \
    --eye 0,1,3 --look-at 0,1,0 --up 0,1,0 --fov 50 --light point:0,1.5,1:1,1,1:2 \
    --light spot:0,1.9,0:0,-1,0:40 --light area:-0.2,1.9,-0.2:0.4,0,0:0,0,0.4 --attenuation 1,0,0.1 \
    --material 'mirror:reflect=0.5:kd=0.1,0.1,0.1' --background 0.1,0.2,0.3 --aa 2 --max-depth 3
expect 0 "view fit with orbit" -- "$kdrender" "$scene" -o "$tmp/f.png" $small --view fit --orbit 30,10
expect 0 "--json" -- "$kdrender" "$scene" -o "$tmp/j.png" $small --json
grep_in "$tmp/out" '"mrays_per_second"' "--json has Mrays/s"
grep_in "$tmp/out" '"shadow"' "--json has rays per kind"
expect 0 "--aa jitter:2" -- "$kdrender" "$scene" -o "$tmp/j2.png" $small --aa jitter:2 --json
grep_in "$tmp/out" '"supersample": 1152,' "jitter:2 traces 3 more camera rays per pixel (24x16x3)"
expect 0 "--min-contribution" -- "$kdrender" "$scene" -o "$tmp/mc.png" $small --min-contribution 2 --json
grep_in "$tmp/out" '"reflection": 0, "refraction": 0,' "--min-contribution 2 cuts every secondary ray"
expect 1 "--aa jitter:0" -- "$kdrender" "$scene" -o "$tmp/bad.png" $small --aa jitter:0
expect 0 "--stats" -- "$kdrender" "$scene" -o "$tmp/s.png" --size 24x16 --area-samples 1 --stats
grep_in "$tmp/out" "Mrays/s" "--stats prints Mrays/s"
expect 0 "--frames 3" -- "$kdrender" "$scene" -o "$tmp/anim.png" $small --frames 3
check '[ -f "$tmp/anim_0001.png" ] && [ -f "$tmp/anim_0002.png" ] && [ -f "$tmp/anim_0003.png" ]' "numbered frames"
check '! cmp -s "$tmp/anim_0001.png" "$tmp/anim_0002.png"' "frames differ along the path"
# --camera-path: one frame per line; the first frame equals a render with the same --eye/--look-at
printf '# eye look-at [fov]\n0,1.2,4 0,0.5,0\n\n1.5,1,3.5 0,0.5,0 30\n' > "$tmp/path.txt"
expect 0 "--camera-path" -- "$kdrender" "$scene" -o "$tmp/cp.ppm" $small --camera-path "$tmp/path.txt"
check '[ -f "$tmp/cp_0001.ppm" ] && [ -f "$tmp/cp_0002.ppm" ] && [ ! -e "$tmp/cp_0003.ppm" ]' "one frame per path line"
expect 0 "--eye/--look-at of the first path line" -- "$kdrender" "$scene" -o "$tmp/cp1.ppm" $small --eye 0,1.2,4 --look-at 0,0.5,0
check 'cmp -s "$tmp/cp_0001.ppm" "$tmp/cp1.ppm"' "path frame 1 is that camera"
check '! cmp -s "$tmp/cp_0001.ppm" "$tmp/cp_0002.ppm"' "path frames differ"
printf '0,1.2,4 0,0.5,0 20\n0,1.2,4 0,0.5,0\n' > "$tmp/fovpath.txt"
expect 0 "--camera-path lines with and without a FOV" -- "$kdrender" "$scene" -o "$tmp/fp.ppm" $small --fov 60 --camera-path "$tmp/fovpath.txt"
expect 0 "--fov 60 alone" -- "$kdrender" "$scene" -o "$tmp/fp60.ppm" $small --fov 60 --eye 0,1.2,4 --look-at 0,0.5,0
check 'cmp -s "$tmp/fp_0002.ppm" "$tmp/fp60.ppm"' "a path line without FOV uses --fov, not the line before"
printf '0,1,4 0,0.5,0\n0,1,4 0,1,4\n' > "$tmp/badpath.txt"
expect 2 "--camera-path with eye = look-at" -- "$kdrender" "$scene" -o "$tmp/bp.ppm" $small --camera-path "$tmp/badpath.txt"
grep_in "$tmp/err" "badpath.txt:2:" "the bad line is named"
check '[ ! -e "$tmp/bp_0001.ppm" ]' "nothing written when a path line is bad"
printf '0,1,4 0,0.5\n' > "$tmp/badpath2.txt"
expect 2 "--camera-path with a short look-at" -- "$kdrender" "$scene" -o "$tmp/bp.ppm" $small --camera-path "$tmp/badpath2.txt"
grep_in "$tmp/err" "badpath2.txt:1:" "file:line of a malformed path line"
expect 1 "--frames with --camera-path" -- "$kdrender" "$scene" -o "$tmp/bp.ppm" $small --frames 2 --camera-path "$tmp/path.txt"

if [ "$kdbuild" != none ] && [ -x "$kdbuild" ]; then
    expect 0 "kdbuild the scene" -- "$kdbuild" "$scene" -o "$tmp/s.kdtree" -q
    expect 0 ".kdtree input" -- "$kdrender" "$tmp/s.kdtree" -o "$tmp/k1.pfm" $small --aa adaptive --threads 1 --schedule static
    check 'cmp -s "$tmp/k1.pfm" "$tmp/t1.pfm"' ".kdtree renders like the OBJ"
    printf 'garbage' >"$tmp/bad.kdtree"
    expect 2 "invalid .kdtree" -- "$kdrender" "$tmp/bad.kdtree" -o "$tmp/a.png"
fi

echo "$checks checks, $failures failures"
[ "$failures" -eq 0 ]
