#!/usr/bin/env bash
# The main job on the embedded default: a scan of the simulated rig (config/sim.yaml, the
# built-in machined part on a turntable of 8 stops), captured through the simulator's fake
# GigE Vision camera and the real Aravis client, each view decoded and denoised while the
# next is captured, then registered, merged and simplified by the k-means method to 10%,
# with its report and poses. Then the paper's own check: a dense cloud sampled from CGAL's
# fandisk (Fig. 16, 103,570 points) simplified to 10% and scored with the paper's
# metrics. Everything lands in out/.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/build.sh
mkdir -p out
bin=build/app/scanpipe
$bin scan -o out/part.ply
$bin sample data/meshes/fandisk.off -n 103570 --seed 1 -o out/fandisk_dense.ply
$bin simplify out/fandisk_dense.ply -o out/fandisk_simplified.ply --normal-tol 0.13 --target 10357 \
  --report out/fandisk_report.json
$bin eval out/fandisk_dense.ply out/fandisk_simplified.ply --report out/fandisk_eval.json
echo "demo: wrote out/part.ply (with out/part.report.json, out/part.poses.yaml), out/fandisk_simplified.ply and their reports"
