#!/usr/bin/env bash
# End-to-end checks of the vplane command-line tool (run by `meson test cli`):
# phantom -> info -> compress on real files, vdb_print reading our .vdb, and a
# matrix of bad inputs, each of which must fail with one stderr line naming
# the file, without crashing and without leaving any file behind.
#
# usage: tests/test_cli.sh PATH/TO/vplane     exit 0: all passed, 1: failures
# VPLANE_SHOW_ERRORS=1 also prints the error line of every bad-input case.
set -u

vplane=${1:?usage: test_cli.sh PATH/TO/vplane}
vplane=$(cd "$(dirname "$vplane")" && pwd)/$(basename "$vplane")
data=$(cd "$(dirname "$0")" && pwd)/data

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

# bad NAME MUST_NAME ARGS...: the command fails (exit 1..127) with exactly
# one line on stderr containing MUST_NAME (if not empty), and the working
# directory is unchanged afterwards (no output, no temporary file).
bad() {
  local name=$1 must=$2
  shift 2
  local before after
  before=$(ls -A | sort)
  "$vplane" "$@" >"$out" 2>"$err"
  local rc=$?
  after=$(ls -A | sort)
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
  fi
  if [ "$lines" -ne 1 ]; then
    fail "$name: $lines lines on stderr, expected 1: $(head -c 300 "$err")"
    ok=0
  fi
  if [ -n "$must" ] && ! grep -qF -- "$must" "$err"; then
    fail "$name: stderr does not name '$must': $(head -c 300 "$err")"
    ok=0
  fi
  if [ "$before" != "$after" ]; then
    fail "$name: left files behind: $(comm -13 <(echo "$before") <(echo "$after") | tr '\n' ' ')"
    ok=0
  fi
  [ $ok -eq 1 ] && passed=$((passed + 1))
}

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

# render: a picture out, and its bad input.
ok "render" render sloth.vdb --method vp --out render.png --error render_err.png
expect_stdout "render reports the plane's error" "rmse"
if [ -s render.png ] && [ -s render_err.png ]; then passed=$((passed + 1)); else fail "render: no image written"; fi
rm -f render.png render_err.png
bad "render missing input" missing.vdb render missing.vdb --out bad.png
bad "render bad --rate" "--rate" render sloth.vdb --rate 65 --out bad.png
bad "render bad --method" "--method" render sloth.vdb --method magic --out bad.png
bad "render unknown image format" bad.xyz render sloth.vdb --out bad.xyz
bad "render missing directory" no/dir/bad.png render sloth.vdb --out no/dir/bad.png

echo "$passed passed, $failures failed"
[ "$failures" -eq 0 ]
