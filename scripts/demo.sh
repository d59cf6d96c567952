#!/usr/bin/env bash
# The main job on the embedded default: a dense cloud sampled from CGAL's fandisk (the
# paper's Fig. 16 model, 103,570 points), simplified to about 10% by the k-means method.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/build.sh
mkdir -p out
bin=build/app/scanpipe
$bin sample data/meshes/fandisk.off -n 103570 --seed 1 -o out/fandisk_dense.ply
$bin simplify out/fandisk_dense.ply -o out/fandisk_simplified.ply --normal-tol 0.13 --target 10357 \
  --report out/fandisk_report.json
echo "demo: wrote out/fandisk_simplified.ply and out/fandisk_report.json"
