#!/usr/bin/env bash
# End-to-end checks of the vplane command-line tool (run by `meson test cli`):
# phantom -> info -> compress on real files, vdb_print reading our .vdb, and a
# matrix of bad inputs, each of which must fail with one stderr line naming
# the file, without crashing and without leaving any file behind.
#
# usage: tests/test_cli.sh PATH/TO/vplane [files|render|harness]   exit 0: all passed, 1: failures
# VPLANE_SHOW_ERRORS=1 also prints the error line of every bad-input case.
set -u

vplane=${1:?usage: test_cli.sh PATH/TO/vplane}
vplane=$(cd "$(dirname "$vplane")" && pwd)/$(basename "$vplane")
data=$(cd "$(dirname "$0")" && pwd)/data
checks_py=$(cd "$(dirname "$0")" && pwd)/cli_checks.py
checks() { /usr/bin/python3 "$checks_py" "$@"; }

tmp=$(mktemp -d "${TMPDIR:-/tmp}/vplane_cli.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
mkdir "$tmp/work" "$tmp/log"
cd "$tmp/work" || exit 1
out=$tmp/log/stdout
err=$tmp/log/stderr

failures=0
passed=0
fail() {
  echo "FAIL: $*"
  failures=$((failures + 1))
}

# ok NAME ARGS...: the command succeeds; its stdout is left in $out.
ok() {
  local name=$1
  shift
  "$vplane" "$@" >"$out" 2>"$err"
  local rc=$?
  if [ $rc -ne 0 ]; then
    fail "$name: exit $rc: $(head -c 300 "$err")"
    return 1
  fi
  passed=$((passed + 1))
}

# expect_stdout NAME TEXT: the last command printed TEXT (a fixed string).
expect_stdout() {
  if grep -qF -- "$2" "$out"; then
    passed=$((passed + 1))
  else
    fail "$1: stdout lacks '$2': $(head -c 300 "$out")"
  fi
}

# expect_markdown NAME FILE.md: the last command's stdout is the Markdown it
# wrote to FILE.md, apart from lines naming the files written ("wrote ...").
expect_markdown() {
  if [ -s "$2" ] && diff -q <(grep -v '^wrote ' "$out") "$2" >/dev/null; then
    passed=$((passed + 1))
  else
    fail "$1: stdout is not $2: $(diff <(grep -v '^wrote ' "$out") "$2" 2>&1 | head -4 | tr '\n' ' ')"
  fi
}

# bad NAME MUST_NAME ARGS...: the command fails with the exit status of its
# error class (2: bad input, a file, a flag, a protocol field or a resource
# refused before allocating; set expect_rc=1 for a failure while running)
# and exactly one line on stderr containing MUST_NAME (if not empty), nothing
# on stdout, and the
# working directory is unchanged afterwards: every file and folder under it,
# with its size and modification time, the same (no output, no temporary
# file, no file overwritten, nothing written in a subfolder).
# VPLANE_BAD_INPUT_LOG=FILE appends "name, exit, error line" for each case.
# Folders by name (a temporary file made and removed changes a folder's time), files with size and time.
tree_state() { find . \( -type f -printf '%p %s %T@\n' \) -o -printf '%p\n' | LC_ALL=C sort; }
bad() {
  local name=$1 must=$2
  shift 2
  local before after
  before=$(tree_state)
  "$vplane" "$@" >"$out" 2>"$err"
  local rc=$?
  after=$(tree_state)
  [ -n "${VPLANE_SHOW_ERRORS:-}" ] && echo "  $name: $(cat "$err")"
  local lines
  lines=$(wc -l <"$err")
  local ok=1
  if [ $rc -eq 0 ]; then
    fail "$name: exit 0 for bad input"
    ok=0
  elif [ $rc -ge 128 ]; then
    fail "$name: crashed (exit $rc)"
    ok=0
  elif [ $rc -ne "${expect_rc:-2}" ]; then
    fail "$name: exit $rc, expected ${expect_rc:-2} ($( [ "${expect_rc:-2}" = 2 ] && echo 'bad input' || echo 'failure'))"
    ok=0
  fi
  [ -n "${VPLANE_BAD_INPUT_LOG:-}" ] && printf '%s\t%s\t%s\n' "$name" "$rc" "$(head -1 "$err")" >>"$VPLANE_BAD_INPUT_LOG"
  if [ "$lines" -ne 1 ]; then
    fail "$name: $lines lines on stderr, expected 1: $(head -c 300 "$err")"
    ok=0
  fi
  if [ -s "$out" ]; then
    fail "$name: printed on stdout for bad input: $(head -c 200 "$out")"
    ok=0
  fi
  if [ -n "$must" ] && ! grep -qF -- "$must" "$err"; then
    fail "$name: stderr does not name '$must': $(head -c 300 "$err")"
    ok=0
  fi
  if [ "$before" != "$after" ]; then
    fail "$name: changed the working directory: $(diff <(echo "$before") <(echo "$after") | grep '^[<>]' | head -4 | tr '\n' ' ')"
    ok=0
  fi
  [ $ok -eq 1 ] && passed=$((passed + 1))
}

# The cases come in three parts that meson runs as separate tests (in
# parallel, and each within its timeout under the sanitizers): files (help,
# phantom, info, compress, every reader and its bad input), render (render,
# splatting, protocol) and harness (table1, memory, error-time, scaling,
# limits, progressive, termination, peer). A second argument runs one part;
# without it, all three run in order.
part=${2:-all}
case "$part" in all | files | render | harness) ;; *) echo "test_cli.sh: unknown part '$part' (files, render, harness)" >&2; exit 2 ;; esac
in_part() { [ "$part" = all ] || [ "$part" = "$1" ]; }
mri_tf="$data/../../datasets/mri.tf.json"
# The sloth phantom and its x-halved raw copy, which the render and harness
# parts use; the files part makes them as its own cases.
need_sloth() {
  [ -f sloth.vdb ] || "$vplane" phantom --kind sloth --out sloth.vdb >/dev/null || fail "cannot make sloth.vdb"
  [ -f sloth_x.raw ] || "$vplane" compress --axis x sloth.vdb --out sloth_x.raw >/dev/null || fail "cannot make sloth_x.raw"
}

if in_part files; then
# ---- Help ----------------------------------------------------------------------
for cmd in phantom info compress; do
  ok "$cmd --help" "$cmd" --help && expect_stdout "$cmd --help" "usage: vplane $cmd"
done

# ---- phantom -> info -> compress ---------------------------------------------
ok "phantom fog" phantom --kind fog --out fog.vdb &&
  expect_stdout "phantom fog" "kind=fog dims=32x32x2048"
ok "info fog" info fog.vdb && expect_stdout "info fog" "dims: 32x32x2048"

ok "phantom thin-sheet raw" phantom --kind thin-sheet --out sheet.raw --labels sheet_labels.raw &&
  expect_stdout "phantom thin-sheet raw" "dims=32x32x32"
for f in sheet.raw sheet.raw.json sheet_labels.raw sheet_labels.raw.json; do
  [ -f "$f" ] || fail "phantom thin-sheet raw: $f not written"
done
ok "info raw" info sheet.raw && expect_stdout "info raw" "dims: 32x32x32"
ok "info sidecar name" info sheet.raw.json && expect_stdout "info sidecar name" "dims: 32x32x32"

ok "phantom sloth" phantom --kind sloth --out sloth.vdb --labels sloth_labels.raw &&
  expect_stdout "phantom sloth" "kind=sloth dims=128x197x128 voxels=3227648"
[ "$(wc -l <"$out")" -eq 1 ] || fail "phantom sloth: summary is not one line"
ok "info sloth" info sloth.vdb && expect_stdout "info sloth" "dims: 128x197x128"
expect_stdout "info sloth" "bone"
expect_stdout "info sloth" "transparent"
ok "info sloth with tf file" info sloth.vdb --tf "$data/../../datasets/sloth.tf.json" &&
  expect_stdout "info sloth with tf file" "dims: 128x197x128"
ok "info labels" info sloth_labels.raw && expect_stdout "info labels" "dims: 128x197x128"

if command -v vdb_print >/dev/null 2>&1; then
  if vdb_print sloth.vdb >"$out" 2>"$err"; then
    passed=$((passed + 1))
    expect_stdout "vdb_print" "density"
    expect_stdout "vdb_print" "float"
  else
    fail "vdb_print cannot read sloth.vdb: $(head -c 300 "$err")"
  fi
else
  echo "SKIP: vdb_print not installed (Debian package libopenvdb-tools); .vdb interoperability not checked"
fi

ok "compress z" compress --axis z sloth.vdb --out sloth_z.vdb &&
  expect_stdout "compress z" "compressed=128x197x64"
ok "info compressed" info sloth_z.vdb && expect_stdout "info compressed" "dims: 128x197x64"
expect_stdout "info compressed" "spacing: 1 1 2"
ok "compress to raw" compress --axis x sloth.vdb --out sloth_x.raw &&
  expect_stdout "compress to raw" "compressed=64x197x128"
ok "info compressed raw" info sloth_x.raw && expect_stdout "info compressed raw" "dims: 64x197x128"

# ---- Bad input ---------------------------------------------------------------
bad "missing file" missing.vdb info missing.vdb
bad "missing raw" missing.raw info missing.raw
bad "unknown extension" volume.nii info volume.nii
echo "not a vdb" >text.vdb
bad "not a vdb" text.vdb info text.vdb

head -c 1000 sheet.raw >trunc.raw
cp sheet.raw.json trunc.raw.json
bad "truncated raw" trunc.raw info trunc.raw

cp sheet.raw dims.raw
echo '{"dims": [32, 32, 31], "type": "f32", "endian": "little", "spacing": [1, 1, 1]}' >dims.raw.json
bad "sidecar dims mismatch" dims.raw info dims.raw
cp sheet.raw type.raw
echo '{"dims": [32, 32, 32], "type": "f64", "endian": "little", "spacing": [1, 1, 1]}' >type.raw.json
bad "unknown voxel type" type.raw.json info type.raw
cp sheet.raw nosidecar.raw
bad "missing sidecar" nosidecar.raw.json info nosidecar.raw
cp sheet.raw badjson.raw
echo '{"dims": [32, 32, 32], "type": "f32",, }' >badjson.raw.json
bad "malformed sidecar" badjson.raw.json info badjson.raw

bad "vdb without the grid" sloth.vdb info sloth.vdb --grid nope
bad "non-float vdb grid" int32_grid.vdb info "$data/int32_grid.vdb"

# 2x1x1 f32 little endian: 1.0, NaN.
printf '\x00\x00\x80\x3f\x00\x00\xc0\x7f' >nan.raw
echo '{"dims": [2, 1, 1], "type": "f32", "endian": "little", "spacing": [1, 1, 1]}' >nan.raw.json
bad "NaN voxels" nan.raw info nan.raw
ok "NaN voxels mapped" info nan.raw --nonfinite zero && expect_stdout "NaN voxels mapped" "dims: 2x1x1"
bad "bad --nonfinite" "--nonfinite" info nan.raw --nonfinite ignore
bad "NaN voxels in compress" nan.raw compress --axis x nan.raw --out nan_x.raw

# ---- NIfTI and NRRD -------------------------------------------------------------
# patch FILE OFFSET BYTES: overwrite bytes in place (printf escapes).
patch() { printf "$3" | dd of="$1" bs=1 seek="$2" conv=notrunc status=none; }
ok "info nii" info "$data/small_i16.nii" && expect_stdout "info nii" "dims: 6x5x4" &&
  expect_stdout "info nii format" "format: nifti-1, i16" && expect_stdout "info nii spacing" "spacing: 0.9 0.9 1.5"
ok "info nii.gz" info "$data/small_u8.nii.gz" --tf "$mri_tf" && expect_stdout "info nii.gz" "dims: 6x5x4" &&
  expect_stdout "info nii.gz format" "format: nifti-1, u8" && expect_stdout "info nii.gz range" "range: 0 .. 80"
ok "info nrrd" info "$data/small.nrrd" && expect_stdout "info nrrd" "dims: 6x5x4" &&
  expect_stdout "info nrrd format" "format: nrrd, i16, raw encoding, little endian" &&
  expect_stdout "info nrrd spacing" "spacing: 0.9 0.9 1.5"
ok "compress nrrd" compress --axis z "$data/small.nrrd" --out small_z.vdb &&
  expect_stdout "compress nrrd" "compressed=6x5x2"
ok "info compressed nrrd" info small_z.vdb && expect_stdout "info compressed nrrd" "dims: 6x5x2"
ok "render nii" render "$data/small_i16.nii" --tf "$mri_tf" --method exact --out small.png &&
  if [ -s small.png ]; then passed=$((passed + 1)); else fail "render nii: no image written"; fi
rm -f small_z.vdb small.png
bad "compress to nii" out.nii compress --axis z "$data/small.nrrd" --out out.nii
bad "compress to nrrd" out.nrrd compress --axis z "$data/small.nrrd" --out out.nrrd
bad "phantom to nii.gz" fog.nii.gz phantom --kind fog --out fog.nii.gz

# 4-D with two volumes: the first is read.
cp "$data/small_i16.nii" t2.nii
patch t2.nii 40 '\x04\x00'
patch t2.nii 48 '\x02\x00'
tail -c 240 "$data/small_i16.nii" >>t2.nii
ok "info 4-D nii" info t2.nii && expect_stdout "info 4-D nii" "first of 2 volumes" &&
  expect_stdout "info 4-D nii dims" "dims: 6x5x4"

bad "nii missing" missing.nii info missing.nii
: >empty.nii
bad "nii empty" "empty.nii: empty file" info empty.nii
echo "not a nifti file, just some text that is long enough to hold a header" >text.nii
bad "nii not NIfTI" "text.nii: not a NIfTI file" info text.nii
head -c 200 "$data/small_i16.nii" >header.nii
bad "nii truncated header" "header.nii: truncated header" info header.nii
head -c 500 "$data/small_i16.nii" >short.nii
bad "nii truncated data" "short.nii: truncated" info short.nii
bad "nii truncated data in render" "short.nii: truncated" render short.nii --out bad.png
head -c 100 "$data/small_u8.nii.gz" >short.nii.gz
bad "nii.gz truncated" "short.nii.gz: truncated or corrupt" info short.nii.gz
cp "$data/small_i16.nii" magic.nii && patch magic.nii 344 'xyz'
bad "nii bad magic" "magic.nii: no NIfTI-1 magic" info magic.nii
cp "$data/small_i16.nii" complex.nii && patch complex.nii 70 '\x20\x00'
bad "nii complex" "complex.nii: datatype COMPLEX64" info complex.nii
cp "$data/small_i16.nii" rgb.nii && patch rgb.nii 70 '\x80\x00'
bad "nii RGB" "rgb.nii: datatype RGB24" info rgb.nii
cp "$data/small_i16.nii" zero.nii && patch zero.nii 44 '\x00\x00'
bad "nii zero dim" "zero.nii: dim[2] is 0" info zero.nii
cp "$data/small_i16.nii" negative.nii && patch negative.nii 42 '\xfd\xff'
bad "nii negative dim" "negative.nii: dim[1] is -3" info negative.nii
cp "$data/small_i16.nii" huge.nii && patch huge.nii 42 '\xff\x7f\xff\x7f\xff\x7f'
bad "nii absurd dims" "huge.nii: dims 32767x32767x32767 exceed the limit" info huge.nii
cp "$data/small_i16.nii" big.nii && patch big.nii 42 '\x00\x04\x00\x04\x00\x04'
bad "nii dims beyond the file" "big.nii: truncated: the file is 592 bytes" info big.nii
cp "$data/small_i16.nii" nan.nii && patch nan.nii 80 '\x00\x00\xc0\x7f'
bad "nii NaN pixdim" "nan.nii: pixdim[1] is nan" info nan.nii

tail -c 240 "$data/small.nrrd" >small.raw
printf 'NRRD0004\ntype: short\ndimension: 3\nsizes: 6 5 4\nspacings: 2 2 3\nencoding: raw\nendian: little\ndata file: small.raw\n' >small.nhdr
ok "info nhdr" info small.nhdr && expect_stdout "info nhdr" "data file ./small.raw" &&
  expect_stdout "info nhdr spacing" "spacing: 2 2 3"
bad "nrrd missing" missing.nrrd info missing.nrrd
head -c 300 "$data/small.nrrd" >short.nrrd
bad "nrrd truncated" "short.nrrd: NRRD: fread got only" info short.nrrd
printf 'NRRX0004\ntype: short\n' >magic.nrrd
bad "nrrd bad magic" "magic.nrrd: not a NRRD file (it does not start with NRRD000 and a version digit)" info magic.nrrd
nrrd_head() { printf 'NRRD0004\ntype: %s\ndimension: %s\nsizes: %s\n%sencoding: raw\nendian: little\n\n' "$@"; }
{ nrrd_head "long long" 3 "6 5 4" ""; head -c 960 /dev/zero; } >llong.nrrd
bad "nrrd unsupported type" "llong.nrrd: type 'long long int' is not supported" info llong.nrrd
{ nrrd_head complex 3 "6 5 4" ""; } >complex.nrrd
bad "nrrd unknown type" "complex.nrrd: NRRD: couldn't parse type" info complex.nrrd
{ nrrd_head short 3 "6 0 4" ""; } >zero.nrrd
bad "nrrd zero size" "zero.nrrd: NRRD: axis 1 size is zero" info zero.nrrd
{ nrrd_head short 4 "2 6 5 4" ""; head -c 480 /dev/zero; } >four.nrrd
bad "nrrd 4-D" "four.nrrd: 4-D NRRD" info four.nrrd
{ nrrd_head short 3 "400000 400000 400000" ""; } >huge.nrrd
bad "nrrd absurd sizes" "huge.nrrd: sizes 400000 400000 400000 exceed the limit" info huge.nrrd
{ nrrd_head short 3 "4000000000 4000000000 4000000000" ""; } >overflow.nrrd
bad "nrrd sizes overflow" "overflow.nrrd: NRRD: total # of elements too large" info overflow.nrrd
{ nrrd_head short 3 "6 5 4" "spacings: inf 1 1\n"; head -c 240 /dev/zero; } >inf.nrrd
bad "nrrd inf spacing" "inf.nrrd: NRRD: axis 0 spacing (inf) invalid" info inf.nrrd
printf 'NRRD0004\ntype: short\ndimension: 3\nsizes: 6 5 4\nencoding: raw\nendian: little\ndata file: gone.raw\n' >gone.nhdr
bad "nhdr missing data file" "gone.nhdr: NRRD: couldn't open" info gone.nhdr

# The real volume: the Colin 27 MRI of Debian's mricron-data (harness/setup.sh installs it).
ch2=/usr/share/mricron/templates/ch2.nii.gz
if [ -f "$ch2" ]; then
  ok "info ch2" info "$ch2" --tf "$mri_tf" && expect_stdout "info ch2" "dims: 181x217x181" &&
    expect_stdout "info ch2 format" "format: nifti-1, u8"
  ok "render ch2" render --volume "$ch2" --tf "$mri_tf" --method exact --out ch2.png &&
    if [ -s ch2.png ]; then passed=$((passed + 1)); else fail "render ch2: no image written"; fi
  rm -f ch2.png
else
  echo "SKIP: $ch2 missing (Debian package mricron-data); the real MRI volume not checked"
fi

cat >opacity.tf.json <<'EOF'
{"unit_distance": 1, "classes": [
  {"name": "bone", "range": [450, 3072], "color": [1, 1, 1], "opacity": [[450, 0], [1000, 1.5]]}]}
EOF
bad "TF opacity > 1" opacity.tf.json info sloth.vdb --tf opacity.tf.json
cat >overlap.tf.json <<'EOF'
{"unit_distance": 1, "classes": [
  {"name": "fat", "range": [-300, -20], "color": [1, 1, 0], "opacity": [[-300, 0.01]]},
  {"name": "skin", "range": [-30, 30], "color": [1, 0.8, 0.7], "opacity": [[0, 0.03]]}]}
EOF
bad "TF overlapping ranges" overlap.tf.json info sloth.vdb --tf overlap.tf.json
echo '{"classes": [' >malformed.tf.json
bad "TF malformed JSON" malformed.tf.json info sloth.vdb --tf malformed.tf.json
bad "TF missing" nope.tf.json info sloth.vdb --tf nope.tf.json

bad "unknown option" "--bogus" info sloth.vdb --bogus
bad "no file" "FILE" info
bad "two files" "" info sloth.vdb fog.vdb
bad "bad --scale 0" "--scale" phantom --kind sloth --scale 0 --out bad.vdb
bad "bad --scale 9" "--scale" phantom --kind sloth --scale 9 --out bad.vdb
bad "bad --scale abc" "--scale" phantom --kind sloth --scale abc --out bad.vdb
bad "bad --seed" "--seed" phantom --kind sloth --seed -1 --out bad.vdb
bad "unknown kind" "octopus" phantom --kind octopus --out bad.vdb
bad "missing --out" "--out" phantom --kind fog
bad "phantom unknown format" bad.txt phantom --kind fog --out bad.txt
bad "phantom missing directory" no/such/dir/bad.vdb phantom --kind fog --out no/such/dir/bad.vdb
bad "phantom labels not raw" labels.vdb phantom --kind fog --out bad.vdb --labels labels.vdb
bad "compress bad axis" "--axis" compress --axis w sloth.vdb --out bad.vdb
bad "compress missing input" missing.vdb compress --axis z missing.vdb --out bad.vdb
bad "compress unknown format" bad.png compress --axis z sloth.vdb --out bad.png
bad "compress missing directory" no/dir/bad.vdb compress --axis z sloth.vdb --out no/dir/bad.vdb
bad "compress --grid on raw" sheet.raw compress --axis z sheet.raw --out bad.raw --grid density

# vplane serve: refused before it listens (the page's own requests are
# tests/test_viewer.cpp's and tests/test_viewer_browser.py's).
bad "serve missing volume" missing.vdb serve missing.vdb --port 0
bad "serve not a vdb" text.vdb serve text.vdb --port 0
bad "serve missing tf" missing.tf.json serve --tf missing.tf.json --port 0
bad "serve bad --port" "--port" serve --port 70000
bad "serve bad --levels" "--levels" serve --levels 9 --port 0
bad "serve unknown phantom" "octopus" serve --phantom octopus --port 0
bad "serve two volumes" "expects one volume" serve sloth.vdb sheet.raw --port 0
bad "serve volume and phantom" "expects one volume" serve sloth.vdb --phantom sloth --port 0
bad "serve unknown option" "--bogus" serve --bogus 1
bad "serve bad host" "cannot listen" serve --host 203.0.113.7 --port 8080
# A port in use: another server holds it.
"$vplane" serve --port 0 --levels 0 >serve.out 2>/dev/null &
serve_pid=$!
for _ in $(seq 100); do [ -s serve.out ] && break; sleep 0.1; done
serve_port=$(sed -n 's|^vplane: serving http://127.0.0.1:\([0-9]*\)/$|\1|p' serve.out)
if [ -n "$serve_port" ]; then
  rm -f serve.out
  bad "serve port in use" "cannot listen on 127.0.0.1:$serve_port" serve --port "$serve_port"
else
  fail "serve --port 0 printed no address: $(head -c 200 serve.out)"
  rm -f serve.out
fi
kill "$serve_pid" 2>/dev/null
wait "$serve_pid" 2>/dev/null

fi  # files

if in_part render; then
need_sloth
# render: a picture out, and its bad input.
ok "render" render sloth.vdb --method vp --out render.png --error render_err.png
# Three lines: the run, the plane's error against exact (K = 8: above 0, as
# a plane of 8 x 8 cells is not exact, and below 0.01), and the file.
if [ "$(wc -l <"$out")" -eq 3 ] && grep -q '^vp: 128x197 pixels (ortho-z 128x197), ' "$out" &&
  awk '/^error against exact: rmse / { r = $5 + 0; found = 1 } END { exit !(found && r > 0 && r < 0.01) }' "$out" &&
  [ "$(tail -1 "$out")" = "wrote render.png" ]; then
  passed=$((passed + 1)); else fail "render: stdout: $(head -c 400 "$out")"; fi
if [ -s render.png ] && [ -s render_err.png ]; then passed=$((passed + 1)); else fail "render: no image written"; fi
rm -f render.png render_err.png
bad "render missing input" missing.vdb render missing.vdb --out bad.png
bad "render bad --rate" "--rate" render sloth.vdb --rate 65 --out bad.png
bad "render bad --method" "--method" render sloth.vdb --method magic --out bad.png
bad "render unknown image format" bad.xyz render sloth.vdb --out bad.xyz
bad "render unknown --error image format" bad.xyz render sloth.vdb --out ok.png --error bad.xyz
bad "render missing directory" no/dir/bad.png render sloth.vdb --out no/dir/bad.png
# The sample buffers keep 8-bit colours: each channel within 0.5/255 of
# exact (times the pixel's alpha), plus float round-off.
for m in sb sb-array; do
  ok "render $m" render --volume sloth.vdb --method $m --compress z --out r.exr --stats r.json &&
    if awk '/^error against exact: rmse/ { gsub(",", ""); found = 1; if ($5 + 0 > 0.5 / 255 || $8 + 0 > 0.5 / 255 + 2e-6) bad = 1 }
            END { exit !found || bad }' "$out"; then
      passed=$((passed + 1)); else fail "render $m: not exact up to 8-bit colours: $(head -c 300 "$out")"; fi
  # --stats has the keys, and its counts are the ones stdout printed.
  if /usr/bin/python3 - "$out" <<'PY'
import json, re, sys
d = json.load(open('r.json'))
line = open(sys.argv[1]).readline()
m = re.search(r', (\d+) samples \((\d+) skipped in empty bricks\), (\d+) rays terminated', line)
keys = ('seconds', 'samples', 'cells_written', 'bytes', 'peak_rss')
sys.exit(0 if all(k in d for k in keys) and m and
         [int(g) for g in m.groups()] == [d['samples'], d['skipped'], d['terminated']] else 1)
PY
  then
    passed=$((passed + 1)); else fail "render $m: --stats lacks keys or disagrees with stdout: $(head -1 "$out")"; fi
  if oiiotool --info -v r.exr 2>/dev/null | grep -q "float"; then passed=$((passed + 1)); else fail "render $m: EXR is not float"; fi
  rm -f r.exr r.json
done
ok "render persp" render sloth.vdb --camera persp --size 64x48 --eye 64,98,-200 --method vp --out p.png && rm -f p.png
ok "render ortho" render sloth.vdb --camera ortho --size 40x60 --view 1,0,0.2 --method exact --out o.png && rm -f o.png
bad "render bad --step" "--step" render sloth.vdb --step 0 --out bad.png
bad "render negative --step" "--step" render sloth.vdb --step -1 --out bad.png
bad "render rate 1" "--rate" render sloth.vdb --method vp --rate 1 --out bad.png
bad "render zero size" "--size" render sloth.vdb --camera persp --size 0x10 --out bad.png
bad "render huge size" "more than the memory limit" render sloth.vdb --camera persp --size 65535x65535 --method vp --out bad.png
bad "render size on ortho-z" "--size" render sloth.vdb --size 10x10 --out bad.png
bad "render bad camera" "--camera" render sloth.vdb --camera fisheye --out bad.png
bad "render bad view" "--view" render sloth.vdb --camera ortho --view 1,0 --out bad.png
bad "render view parallel to up" "up" render sloth.vdb --camera ortho --view 0,1,0 --out bad.png
bad "render bad compress" "compress" render sloth.vdb --compress w --out bad.png

# splatting: an image of a finer compression frame, and its bad input (on
# the sloth halved along x and y: splatting is slow under the sanitizers).
ok "compress for splatting" compress --axis y sloth_x.raw --out small.vdb
ok "render splat-vp frame 4" render small.vdb --method splat-vp --rate 8 --frame 4 --compress z --out s.png --stats s.json
expect_stdout "render splat-vp is measured against splat-exact" "error against splat-exact"
if /usr/bin/python3 -c "import json,sys; d=json.load(open('s.json')); sys.exit(0 if (d['width'], d['height'], d['frame'], d['zoom']) == (128, 198, 4, 2) else 1)" &&
  oiiotool --info s.png 2>/dev/null | grep -q "128 x  198"; then
  passed=$((passed + 1)); else fail "render splat-vp --frame 4: not a 128 x 198 image"; fi
rm -f s.png s.json
bad "render --frame not dividing K" "--frame" render sloth.vdb --method splat-vp --frame 3 --out bad.png
bad "render --frame on ray casting" "--frame" render sloth.vdb --method vp --frame 4 --out bad.png
bad "render splat-vp frame 1" "--frame" render sloth.vdb --method splat-vp --frame 1 --out bad.png
bad "render --sigma on ray casting" "--sigma" render sloth.vdb --method exact --sigma 0.5 --out bad.png
bad "render splat radius above 4 sigma" "radius" render sloth.vdb --method splat-exact --sigma 0.2 --radius 1.5 --out bad.png
bad "render splat eye inside the volume" "eye" render sloth.vdb --method splat-exact --camera persp --eye 64,98,64 --target 64,98,128 --size 16x16 --out bad.png
bad "projection bad --frames-rate" "--frames-rate" projection --frames-rate 10 --out pj
bad "progressive splat method" "--method" progressive --phantom sloth --method splat-vp --out pg

# protocol: the four-step exploration on a small volume, and its bad input.
cat > proto.json <<'JSON'
{"volume": "sloth.vdb", "camera": "ortho-z", "rate": 8, "runs": 2,
 "methods": ["vp", "sb", "sb-array", "exact"],
 "steps": [
  {"name": "initial", "op": "render", "compress": {"axis": "z", "factor": 2}},
  {"name": "reduction", "op": "reduce", "classes": ["skin", "fat"], "region": [0, 60, 128, 140], "factor": 0.0},
  {"name": "intensification", "op": "intensify", "classes": ["heart"], "region": [30, 70, 100, 130], "factor": 3.0},
  {"name": "refinement", "op": "refine", "region": [30, 70, 100, 130], "depth": [0, 40], "to": "full"}]}
JSON
ok "protocol" protocol proto.json --out demo 2>/dev/null
header="step,method,median_s,min_s,max_s,runs,samples,cells_written,bytes,rmse,max_abs_error"
if [ "$(grep -v '^#' demo/steps.csv | head -c ${#header})" = "$header" ] && [ "$(grep -vc '^#' demo/steps.csv)" -eq 17 ] &&
  grep -q '^# commit: ' demo/steps.csv && grep -q '^# cpu: ' demo/steps.csv; then
  passed=$((passed + 1)); else fail "protocol: steps.csv header or rows: $(head -3 demo/steps.csv)"; fi
for s in initial reduction intensification refinement; do
  for m in vp sb sb-array exact; do
    [ -s "demo/$s-$m.exr" ] && [ -s "demo/$s-$m.png" ] || fail "protocol: demo/$s-$m.exr/.png missing"
  done
done
# tests/cli_checks.py: every row has 2 runs and min <= median <= max; exact
# is exact; sb and sb-array equal exact up to their 8-bit colours (0.5/255
# plus round-off); every vp pixel is within the plane's own bound and vp's
# rmse is above 0; steps.md has every row with the CSV's median, and its
# acceleration table is the one the medians give.
if msg=$(checks protocol demo 2); then
  passed=$((passed + 1)); else fail "protocol: $msg"; fi
# The protocol runner takes the splatting methods and measures splat-vp
# against splat-exact: within the bound at every step.
cat > sproto.json <<'JSON'
{"volume": "small.vdb", "camera": "ortho-z", "rate": 8, "runs": 1,
 "methods": ["splat-vp", "splat-exact"],
 "steps": [
  {"name": "initial", "op": "render", "compress": {"axis": "z", "factor": 2}},
  {"name": "reduction", "op": "reduce", "classes": ["skin", "fat"], "region": [0, 30, 64, 70], "factor": 0.0},
  {"name": "intensification", "op": "intensify", "classes": ["heart"], "region": [15, 35, 50, 65], "factor": 3.0},
  {"name": "refinement", "op": "refine", "region": [15, 35, 50, 65], "depth": [0, 40], "to": "full"}]}
JSON
ok "protocol with splatting" protocol sproto.json --out sdemo 2>/dev/null
if awk -F, '/^#/ || $1 == "step" { next } $2 == "splat-vp" { n++; if ($11 > 0.1 || $17 != "0") bad = 1 } END { exit bad || n != 4 }' sdemo/steps.csv &&
  [ -s sdemo/refinement-splat-vp.png ] && [ -s sdemo/refinement-splat-vp-error.png ]; then
  passed=$((passed + 1)); else fail "protocol with splatting: $(cat sdemo/steps.csv)"; fi
rm -rf sdemo sproto.json small.vdb
rm -rf demo proto.json
bad_protocol() {  # NAME MUST_NAME JSON
  printf '%s' "$3" >p.json
  bad "$1" "$2" protocol p.json --out pout
  rm -f p.json
}
steps='"steps": [{"op": "render"}]'
bad_protocol "protocol unknown method" "magic" '{"volume": "sloth.vdb", "methods": ["magic"], '"$steps"'}'
bad_protocol "protocol unknown op" "twirl" '{"volume": "sloth.vdb", "methods": ["vp"], "steps": [{"op": "render"}, {"op": "twirl"}]}'
bad_protocol "protocol unknown class" "bogus" '{"volume": "sloth.vdb", "methods": ["vp"], "steps": [{"op": "render"}, {"op": "reduce", "classes": ["bogus"], "factor": 0.5}]}'
bad_protocol "protocol region outside" "outside" '{"volume": "sloth.vdb", "methods": ["vp"], "steps": [{"op": "render"}, {"op": "reduce", "region": [0, 0, 129, 10], "factor": 0.5}]}'
bad_protocol "protocol vp rays" "sideways" '{"volume": "sloth.vdb", "vp_rays": "sideways", "methods": ["vp"], '"$steps"'}'
bad_protocol "protocol rate 65" "rate" '{"volume": "sloth.vdb", "rate": 65, "methods": ["vp"], '"$steps"'}'
bad_protocol "protocol rate 1" "rate" '{"volume": "sloth.vdb", "rate": 1, "methods": ["vp"], '"$steps"'}'
bad_protocol "protocol step 0" "step" '{"volume": "sloth.vdb", "step": 0, "methods": ["vp"], '"$steps"'}'
bad_protocol "protocol zero size" "size" '{"volume": "sloth.vdb", "camera": {"type": "persp", "size": [0, 10]}, "methods": ["vp"], '"$steps"'}'
bad_protocol "protocol huge size" "more than the memory limit" '{"volume": "sloth.vdb", "camera": {"type": "persp", "size": [65535, 65535]}, "methods": ["vp"], '"$steps"'}'
bad_protocol "protocol missing volume" "missing.vdb" '{"volume": "missing.vdb", "methods": ["vp"], '"$steps"'}'
echo "not a volume" >junk.vdb
bad_protocol "protocol unreadable volume" "junk.vdb" '{"volume": "junk.vdb", "methods": ["vp"], '"$steps"'}'
rm -f junk.vdb
bad_protocol "protocol not json" "p.json" '{"volume": '
bad_protocol "protocol refine without compress" "nothing to refine" '{"volume": "sloth.vdb", "methods": ["vp"], "steps": [{"op": "render"}, {"op": "refine"}]}'
bad_protocol "protocol reduce factor 2" "factor" '{"volume": "sloth.vdb", "methods": ["vp"], "steps": [{"op": "render"}, {"op": "reduce", "factor": 2}]}'
bad_protocol "protocol render not first" "first" '{"volume": "sloth.vdb", "methods": ["vp"], "steps": [{"op": "reduce", "factor": 0.5}]}'
bad_protocol "protocol unknown key" "colour" '{"volume": "sloth.vdb", "colour": 1, "methods": ["vp"], '"$steps"'}'
bad_protocol "protocol number overflow" "p.json" '{"volume": "sloth.vdb", "methods": ["vp"], "steps": [{"op": "render"}, {"op": "intensify", "factor": 1e400}]}'
bad_protocol "protocol size on ortho-z" "does not apply" '{"volume": "sloth.vdb", "camera": {"type": "ortho-z", "size": [10, 10]}, "methods": ["vp"], '"$steps"'}'
bad_protocol "protocol eye on ortho" "does not apply" '{"volume": "sloth.vdb", "camera": {"type": "ortho", "eye": [1, 2, 3]}, "methods": ["vp"], '"$steps"'}'
bad_protocol "protocol step name with newline" "name" '{"volume": "sloth.vdb", "methods": ["vp"], "steps": [{"op": "render", "name": "a\nb"}]}'
bad_protocol "protocol far eye" "eye" '{"volume": "sloth.vdb", "camera": {"type": "persp", "eye": [1e300, 0, 0]}, "methods": ["vp"], '"$steps"'}'
bad_protocol "protocol huge step" "step" '{"volume": "sloth.vdb", "step": 1e300, "methods": ["vp"], '"$steps"'}'
bad_protocol "protocol depth beyond keys" "depth" '{"volume": "sloth.vdb", "step": 0.2, "methods": ["vp"], "steps": [{"op": "render"}, {"op": "reduce", "factor": 0, "depth": [858993459.2, 9e8]}]}'
bad "protocol missing file" nothere.json protocol nothere.json --out pout

# SIGINT during a protocol: exit 130, a clear line, and only whole results.
cat > slow.json <<'JSON'
{"volume": "sloth.vdb", "runs": 200, "methods": ["vp", "sb", "exact"],
 "steps": [{"name": "initial", "op": "render", "compress": {"axis": "z"}}, {"name": "r", "op": "reduce", "factor": 0.5}]}
JSON
timeout --preserve-status -s INT 3 "$vplane" protocol slow.json --out slow >"$out" 2>"$err"
rc=$?
if [ $rc -eq 130 ] && grep -q "interrupted by SIGINT" "$err" && [ -z "$(find . -name '*.tmp*')" ] &&
  { [ ! -e slow/steps.csv ] || grep -q '^# interrupted by SIGINT' slow/steps.csv; }; then
  passed=$((passed + 1)); else fail "protocol SIGINT: exit $rc: $(tail -2 "$err")"; fi
rm -rf slow slow.json

fi  # render

if in_part harness; then
need_sloth
# table1 and memory: quick runs, their files, and bad input.
mkdir t1 mem
ok "table1" table1 --runs 2 --warmup 0 --min-seconds 0 --no-images --out t1 2>/dev/null
expect_markdown "table1 stdout" t1/table1.md && expect_stdout "table1 names its files" "wrote t1/table1.csv, table1-runs.csv and table1.md"
# Rows, timings and errors as for the protocol; the paper's ratio column
# agrees with its seconds, and ours with the medians of the ratios run by
# run (table1-runs.csv).
if [ "$(grep -vc '^#' t1/table1.csv)" -eq 17 ] && grep -q '^step,method,median_s,min_s,max_s,samples,cells_written,bytes,rmse,max_abs_error' t1/table1.csv &&
  grep -q '^## Targets' t1/table1.md && grep -q 'vp-rays full' t1/table1.md; then
  passed=$((passed + 1)); else fail "table1: table1.csv or table1.md incomplete"; fi
if msg=$(checks table1 t1); then passed=$((passed + 1)); else fail "table1: $msg"; fi
ok "memory" memory --size 4 --out mem 2>/dev/null &&
  expect_markdown "memory stdout" mem/memory.md
if [ "$(grep -vc '^#' mem/memory.csv)" -eq 29 ] &&
  awk -F, '/^#/ || $1 == "rate" { next } $13 > 1 { bad = 1 } END { exit bad }' mem/memory.csv; then
  passed=$((passed + 1)); else fail "memory: rows or model error: $(head -12 mem/memory.csv)"; fi
rm -rf t1 mem
bad "table1 bad scale" "--scale" table1 --scale 9 --no-images --out .
bad "table1 bad rate" "--rate" table1 --rate 1 --no-images --out .
bad "table1 bad vp rays" "--vp-rays" table1 --vp-rays sideways --no-images --out .
bad "table1 bad min-seconds" "--min-seconds" table1 --min-seconds -1 --no-images --out .
bad "memory bad size" "--size" memory --size 1 --out .
bad "memory missing directory" "no/dir" memory --out no/dir

# error-time: a small sweep, its model, and render --target-rmse reading it.
mkdir et
ok "error-time" error-time --phantoms thin-sheet,slabs --rates 2,4 --runs 1 --out et 2>/dev/null &&
  expect_markdown "error-time stdout" et/error_time.md
if [ "$(grep -vc "^#" et/error_time.csv)" -eq 85 ] && grep -q '"thin-sheet"' et/error_time_model.json &&
  grep -q 'vp rmse = d K^-p + e h^q' et/error_time.md; then
  passed=$((passed + 1)); else fail "error-time: files incomplete: $(head -3 et/error_time.csv)"; fi
ok "render --target-rmse" render sloth.vdb --method vp --target-rmse 0.3 --model et/error_time_model.json --model-phantom slabs --out t.png &&
  expect_stdout "render --target-rmse reports" "against the step-0.25 reference"
rm -f t.png
bad "render --target-rmse without vp" "--target-rmse" render sloth.vdb --target-rmse 0.1 --out bad.png
bad "render --target-rmse with --rate" "--target-rmse" render sloth.vdb --method vp --rate 8 --target-rmse 0.1 --out bad.png
bad "render --target-rmse missing model" "nomodel.json" render sloth.vdb --method vp --target-rmse 0.1 --model nomodel.json --out bad.png
bad "render --target-rmse unknown phantom" "bogus" render sloth.vdb --method vp --target-rmse 0.1 --model et/error_time_model.json --model-phantom bogus --out bad.png
rm -rf et
bad "error-time unknown phantom" "bogus" error-time --phantoms bogus --out .
bad "error-time bad rates" "--rates" error-time --rates 2,x --out .

# scaling: one scale, one K, and bad input.
mkdir sc
ok "scaling" scaling --scales 1 --rates 2 --runs 1 --out sc 2>/dev/null &&
  expect_markdown "scaling stdout" sc/scaling.md
if grep -q '^sweep,' sc/scaling.csv && grep -q '^# commit: ' sc/scaling.csv && [ -s sc/scaling.md ]; then
  passed=$((passed + 1)); else fail "scaling: files incomplete: $(head -12 sc/scaling.csv)"; fi
rm -rf sc
bad "scaling bad scale" "--scales" scaling --scales 0 --out .
bad "scaling bad rates" "--rates" scaling --rates 1 --out .
bad "scaling missing directory" "no/dir" scaling --out no/dir

# A damaged .vdb whose length field would make OpenVDB's reader allocate a
# huge string (found by fuzzing): the structure check (datasets/vdb_check.h)
# refuses it first, with one error line naming the file and the field.
bad "vdb damaged length field" "damaged_length.vdb" info "$data/damaged_length.vdb"
bad "vdb damaged length field named" "grid descriptor 1: instance parent name length 1885405184 exceeds" \
  info "$data/damaged_length.vdb"

# Resource limits: --max-memory on every command, volumes of 2^31 voxels and
# more refused by size or by memory before anything is allocated (a 2 GiB
# sparse file stands for a 2048^3/4 u8 volume).
bad "max-memory volume" "--max-memory" render sloth.vdb --max-memory 1M --out bad.png
bad "max-memory syntax" "--max-memory" info sloth.vdb --max-memory 12X
bad "max-memory zero" "--max-memory" info sloth.vdb --max-memory 0
bad "max-memory plane" "more than the memory limit" render sloth.vdb --method vp --rate 64 --max-memory 40M --out bad.png
bad "max-memory phantom" "--max-memory" phantom --kind sloth --scale 4 --max-memory 64M --out bad.vdb
printf '{"dims": [2048, 1024, 1024], "type": "u8", "endian": "little", "spacing": [1, 1, 1]}' >big.raw.json
: >big.raw
bad "2^31 voxels, short file" "2147483648" info big.raw
truncate -s 2147483648 big.raw
bad "2^31 voxels over the limit" "8.0 GiB" info big.raw --max-memory 1G
printf '{"dims": [4096, 4096, 4096], "type": "u8", "endian": "little", "spacing": [1, 1, 1]}' >big.raw.json
bad "2^36 voxels" "2^34" info big.raw
rm -f big.raw big.raw.json

# progressive: three methods side by side on the sloth, stop conditions,
# and bad input.
ok "progressive" progressive sloth.vdb --method vp,sb,exact --levels 2 --batches 4 --schedule pixels --roi 40,60,80,120 --out pg 2>/dev/null &&
  expect_stdout "progressive names its files" "wrote pg/anytime.csv and anytime.md (3 runs)"
if grep -q '^method,run,point,elapsed_s,samples,rmse,level,refined_pixels,pass_end,roi_rmse,bound$' pg/anytime.csv &&
  grep -q '^# commit: ' pg/anytime.csv && [ "$(grep -c '^vp,0,' pg/anytime.csv)" -ge 5 ] &&
  [ "$(grep -c '^exact,0,' pg/anytime.csv)" -eq 3 ] && grep -q '^| vp |' pg/anytime.md &&
  grep -q 'octrees of levels 0..2' pg/anytime.md; then
  passed=$((passed + 1)); else fail "progressive: files incomplete: $(head -12 pg/anytime.csv)"; fi
for f in reference.png vp_L2.png vp_L1.png vp_L0.png sb_L0.png exact_L0.png; do
  [ -s "pg/$f" ] || fail "progressive: pg/$f not written"
done
# Every method ends at level 0: exact with no error, sb within its 8-bit
# colours (rmse at most 0.5/255), vp within its rounding.
awk -F, '!/^#/ && $1 != "method" { last[$1] = $6; lvl[$1] = $7 } END {
  exit !(lvl["vp"] == 0 && lvl["sb"] == 0 && lvl["exact"] == 0 && last["sb"] <= 0.5 / 255 && last["exact"] < 1e-6 && last["vp"] < 0.01) }' pg/anytime.csv &&
  passed=$((passed + 1)) || fail "progressive: the runs do not end at level 0 with the expected error: $(tail -3 pg/anytime.csv)"
ok "progressive budget" progressive sloth.vdb --levels 2 --budget-s 1e-6 --no-images --out pg2 2>/dev/null &&
  grep -q '| budget |' pg2/anytime.md && [ ! -e pg2/reference.png ] && passed=$((passed + 1)) ||
  fail "progressive budget: $(cat pg2/anytime.md 2>/dev/null | tail -3)"
ok "progressive target" progressive sloth.vdb --levels 2 --target-rmse 0.1 --no-images --out pg2 2>/dev/null &&
  grep -q '| target |' pg2/anytime.md && grep -q 'schedule segments (estimate order)' pg2/anytime.md &&
  passed=$((passed + 1)) || fail "progressive target (and the default order): $(tail -3 pg2/anytime.md)"
# The segment schedule in the bound order: vp and sb end at level 0 within
# their rounding, and every point's error bound is at least its measured rmse.
ok "progressive segments" progressive sloth.vdb --method vp,sb --levels 2 --schedule segments --segment-order bound --no-images --out pg3 2>/dev/null &&
  grep -q 'schedule segments' pg3/anytime.md &&
  awk -F, '!/^#/ && $1 != "method" { n++; if ($3 > 0 && ($11 == "" || $11 + 0 < $6 + 0)) bad++; last[$1] = $6; lvl[$1] = $7 } END {
    exit !(n >= 4 && bad == 0 && lvl["vp"] == 0 && lvl["sb"] == 0 && last["vp"] < 0.01 && last["sb"] <= 0.5 / 255) }' pg3/anytime.csv &&
  passed=$((passed + 1)) || fail "progressive segments: $(tail -4 pg3/anytime.csv)"
bad "progressive schedule" "--schedule must be pixels or segments" progressive sloth.vdb --schedule levels --out pg3
# Estimates first (the default, asked for by name): the same end, and the
# points after the estimate phase carry a bound at least their rmse (the
# phase's own log none).
ok "progressive segment order estimate" progressive sloth.vdb --method vp,sb --levels 2 --segment-order estimate --no-images --out pg4 2>/dev/null &&
  grep -q 'schedule segments (estimate order)' pg4/anytime.md &&
  awk -F, '!/^#/ && $1 != "method" { n++; if ($11 == "") nob++; else if ($11 + 0 < $6 + 0) bad++; last[$1] = $6; lvl[$1] = $7 } END {
    exit !(n >= 4 && nob >= 3 && bad == 0 && lvl["vp"] == 0 && lvl["sb"] == 0 && last["vp"] < 0.01 && last["sb"] <= 0.5 / 255) }' pg4/anytime.csv &&
  passed=$((passed + 1)) || fail "progressive segment order estimate: $(tail -4 pg4/anytime.csv)"
bad "progressive segment order" "--segment-order must be estimate or bound" progressive sloth.vdb --segment-order best --out pg4
# exact at level 0 in one go: one point, at level 0, rmse 0, as many samples
# as a level-0 render (the md's samples table says 1 of it), and no pass image.
ok "progressive exact-l0" progressive sloth.vdb --method vp,exact-l0 --levels 2 --out pg6 2>/dev/null &&
  awk -F, '!/^#/ && $1 == "exact-l0" { n++; lvl = $7; e = $6 } END { exit !(n == 1 && lvl == 0 && e == 0) }' pg6/anytime.csv &&
  grep -q '^| exact-l0 | [0-9.e+]* | 1 |$' pg6/anytime.md && [ ! -e pg6/exact-l0_L0.png ] && [ -s pg6/vp_L0.png ] &&
  passed=$((passed + 1)) || fail "progressive exact-l0: $(grep exact-l0 pg6/anytime.csv pg6/anytime.md 2>/dev/null | head -4)"
bad "progressive exact-l0 twice" "--method lists 'exact-l0' twice" progressive sloth.vdb --method exact-l0,exact-l0 --out pg6
# The study: the best fronts never need more samples than the best whole
# pixels (a whole pixel is one of a pixel's fronts), and every row has a total.
ok "progressive study" progressive sloth.vdb --levels 2 --study --out pg5 2>/dev/null &&
  [ -s pg5/study.md ] && [ ! -e pg5/anytime.csv ] &&
  awk -F, '!/^#/ && $1 != "selection" { n++ } /^"fronts/ { fronts = $3 } /^"whole pixels/ { whole = $3 }
    END { exit !(n >= 8 && fronts != "" && fronts + 0 <= whole + 0) }' pg5/study.csv &&
  passed=$((passed + 1)) || fail "progressive study: $(tail -6 pg5/study.csv 2>/dev/null)"
rm -rf pg5
rm -rf pg4
rm -rf pg pg2
bad "progressive unknown method" "bogus" progressive sloth.vdb --method vp,bogus --out pgx
bad "progressive method twice" "twice" progressive sloth.vdb --method vp,vp --out pgx
bad "progressive levels 9" "--levels" progressive sloth.vdb --levels 9 --out pgx
bad "progressive roi syntax" "--roi" progressive sloth.vdb --roi 1,2,3 --out pgx
bad "progressive roi outside" "--roi" progressive sloth.vdb --roi 0,0,500,10 --out pgx
bad "progressive budget 0" "--budget-s" progressive sloth.vdb --budget-s 0 --out pgx
bad "progressive target negative" "--target-rmse" progressive sloth.vdb --target-rmse -1 --out pgx
bad "progressive batches 0" "--batches" progressive sloth.vdb --batches 0 --out pgx
bad "progressive missing volume" "nothere.vdb" progressive nothere.vdb --out pgx
bad "progressive no volume" "expects one volume" progressive --out pgx
bad "progressive volume and phantom" "expects one volume" progressive sloth.vdb --phantom sloth --out pgx
bad "progressive scale without phantom" "--scale" progressive sloth.vdb --scale 2 --out pgx
bad "progressive unknown phantom" "bogus" progressive --phantom bogus --out pgx
bad "progressive missing tf" "none.tf.json" progressive sloth.vdb --tf none.tf.json --out pgx
bad "progressive out parent missing" "no/dir" progressive sloth.vdb --out no/dir/pg
: >afile
bad "progressive out is a file" "afile" progressive sloth.vdb --out afile
rm -f afile

# ---- --termination vtk (every command) and peer ---------------------------------
ok "render termination vtk" render sloth.vdb --termination vtk --out tv.png &&
  expect_stdout "render termination vtk" "T < 0.00778"
rm -f tv.png
bad "render termination word" "--termination" render sloth.vdb --termination vtx --out tv.png
bad "render termination 1" "--termination" render sloth.vdb --termination 1 --out tv.png
bad "peer unknown option" "--bogus" peer --bogus 1 --out pr
bad "peer bad termination" "--termination" peer --termination -1 --out pr
bad "peer termination word" "--termination" peer --termination vtkk --out pr
bad "peer runs 0" "--runs" peer --runs 0 --out pr
bad "peer unknown method" "bogus" peer --methods exact,bogus --out pr
bad "peer without exact" "exact" peer --methods vp --out pr
bad "peer scale with file" "--scale" peer sloth.vdb --scale 2 --out pr
bad "peer tf without file" "--tf" peer --tf x.json --out pr
bad "peer missing volume" "nothere.vdb" peer nothere.vdb --out pr
bad "peer out parent missing" "no/dir" peer --out no/dir/pr
bad "peer no python" "/nonexistent/python3" peer sloth.vdb --python /nonexistent/python3 --out pr
# A tiny run beside VTK when it is installed: the sloth averaged down to
# 32x50x32, one run; every row present, and VTK's image within 0.08 rmse of
# our exact one (measured 0.064 for the first image at this size; 0.035 at
# full size).
if command -v xvfb-run >/dev/null 2>&1 && /usr/bin/python3 -c "import vtk" >/dev/null 2>&1; then
  "$vplane" compress --axis x sloth.vdb --out p1.vdb >/dev/null && "$vplane" compress --axis y p1.vdb --out p2.vdb >/dev/null &&
    "$vplane" compress --axis z p2.vdb --out p3.vdb >/dev/null && "$vplane" compress --axis x p3.vdb --out p4.vdb >/dev/null &&
    "$vplane" compress --axis y p4.vdb --out p5.vdb >/dev/null && "$vplane" compress --axis z p5.vdb --out tiny.vdb >/dev/null ||
    fail "peer: cannot make the small volume"
  if ok "peer tiny" peer tiny.vdb --runs 1 --warmup 0 --out pr; then
    awk -F, '!/^#/ && $1 != "termination" { n++; if ($4 == "vtk") { v++; if ($10 == "" || $10 > 0.08) bad_rmse++ } }
      END { exit !(n == 34 && v == 10 && bad_rmse == 0) }' pr/peer.csv &&
      [ -f pr/peer.md ] && [ -f pr/tiny-tvtk-initial.png ] && [ -f pr/tiny-t0.0001-intensification.png ] &&
      passed=$((passed + 1)) || fail "peer tiny: rows or rmse: $(grep -v '^#' pr/peer.csv | head -30)"
  fi
  rm -rf pr p1.vdb p2.vdb p3.vdb p4.vdb p5.vdb tiny.vdb
else
  echo "SKIP: python3-vtk9 or xvfb not installed; the peer run beside VTK not checked (harness/run peer installs them)"
fi

fi  # harness

echo "$passed passed, $failures failed"
[ "$failures" -eq 0 ]
