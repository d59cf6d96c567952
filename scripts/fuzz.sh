#!/usr/bin/env bash
# Runs each libFuzzer target (built by scripts/sanitize.sh into build-asan/) for SECONDS
# over its corpus: seeds from CGAL's demo data and from files scanpipe writes itself
# (clouds in every format, a recording's manifest, the rigs, a configuration), grown by
# earlier runs in build-asan/corpus/. Prints executions and findings per target; a
# finding (crash-*, leak-*, oom-*, timeout-*) fails the run and is kept for a test.
#   scripts/fuzz.sh 30              # every target, 30 s each (CI)
#   scripts/fuzz.sh 600 ply pcd     # the named ones, ten minutes each
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-30}
shift || true
targets=("$@")
((${#targets[@]})) || targets=(ply pcd xyz off manifest rig config)
bin=build-asan
[[ -x $bin/tests/fuzz/fuzz_ply ]] || { echo "fuzz: build first: scripts/sanitize.sh" >&2; exit 1; }
corpus=$bin/corpus
seeds=$bin/fuzz-seeds
findings=$bin/fuzz-findings
mkdir -p "$findings"

# Seeds, made once: small real files only (libFuzzer works best on small inputs).
if [[ ! -f $seeds/.made ]]; then
  rm -rf "$seeds"
  mkdir -p "$seeds"/{ply,pcd,xyz,off,manifest,rig,config}
  sp=build/app/scanpipe
  [[ -x $sp ]] || sp=$bin/app/scanpipe
  for f in data/meshes/*.off; do [[ $(stat -c %s "$f") -lt 200000 ]] && cp "$f" "$seeds/off/"; done
  for f in data/points_3/*.xyz; do [[ $(stat -c %s "$f") -lt 200000 ]] && { printf '\0'; cat "$f"; } > "$seeds/xyz/$(basename "$f")"; done
  tmp=$(mktemp -d)
  exec 3>&1 >/dev/null  # the commands' summaries
  $sp -q sample data/meshes/cube.off -n 60 --seed 1 -o "$tmp/c.ply"
  $sp -q convert "$tmp/c.ply" "$seeds/ply/binary.ply"
  $sp -q convert "$tmp/c.ply" "$seeds/ply/ascii.ply" --ascii
  $sp -q convert "$tmp/c.ply" "$seeds/ply/big_endian.ply" --big-endian
  $sp -q convert data/meshes/cube.off "$seeds/ply/mesh.ply" --ascii
  cp data/meshes/sphere.ply "$seeds/ply/" 2>/dev/null || true
  $sp -q convert "$tmp/c.ply" "$seeds/pcd/binary.pcd"
  $sp -q convert "$tmp/c.ply" "$seeds/pcd/ascii.pcd" --ascii
  $sp -q convert "$tmp/c.ply" "$tmp/c.xyzn" && { printf '\1'; cat "$tmp/c.xyzn"; } > "$seeds/xyz/normals.xyzn"
  cat > "$tmp/small.yaml" <<'YAML'
camera: {width: 64, height: 48, fx: 150, fy: 150}
projector: {width: 64, height: 40, fx: 110, fy: 110, pose: {translation: [150, 0, 0], rotation_deg: [0, -16.7, 0]}}
turntable: {angles_deg: [0]}
patterns: {gray_columns: true, inverse: true, phase_steps: 4, phase_period: 16}
YAML
  $sp -q sim render --rig "$tmp/small.yaml" -o "$tmp/rec"
  cp "$tmp/rec/manifest.json" "$seeds/manifest/"
  cp config/*.yaml "$tmp/small.yaml" "$seeds/rig/"
  printf 'threads: 2\nsimplify:\n  normal-tol: 0.3\n  init: grid\n  boundary: angle\n' > "$seeds/config/simplify.yaml"
  printf 'reconstruct:\n  min-contrast: 10\n  local-fit: true\nsim:\n  render:\n    scale: 2\n' > "$seeds/config/nested.yaml"
  exec >&3 3>&-
  rm -rf "$tmp"
  touch "$seeds/.made"
fi

status=0
for t in "${targets[@]}"; do
  mkdir -p "$corpus/$t"
  log=$bin/fuzz-$t.log
  # -malloc_limit_mb: a reader that allocates more than its input justifies is a finding.
  "$bin/tests/fuzz/fuzz_$t" "$corpus/$t" "$seeds/$t" -max_total_time="$seconds" -max_len=65536 -malloc_limit_mb=512 \
    -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 -artifact_prefix="$findings/$t-" >"$log" 2>&1 || status=1
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  found=$(ls "$findings" | grep -c "^$t-" || true)
  echo "fuzz: $t: ${seconds} s, $execs executions, $found findings"
  if grep -q "ERROR: \|==ERROR\|runtime error" "$log"; then status=1; grep -m5 "ERROR\|runtime error\|SUMMARY" "$log"; fi
done
exit $status
