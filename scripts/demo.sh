#!/usr/bin/env bash
# The main job on the embedded default: the simulated rig (config/sim.yaml, the built-in
# machined part) is rendered, view 0 is decoded and triangulated into an organized cloud,
# which is denoised and simplified by the k-means method to 10%. Then the paper's own
# check: a dense cloud sampled from CGAL's fandisk (Fig. 16, 103,570 points) simplified
# to 10% and scored with the paper's metrics. Everything lands in out/.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/build.sh
mkdir -p out
bin=build/app/scanpipe
$bin sim render --rig config/sim.yaml -o out/sim_recording
$bin reconstruct out/sim_recording/view_000 -o out/sim_view0.ply
$bin simplify out/sim_view0.ply -o out/sim_view0_simplified.ply --normal-tol 0.3 --target 25000 --denoise \
  --report out/sim_view0_report.json
$bin sample data/meshes/fandisk.off -n 103570 --seed 1 -o out/fandisk_dense.ply
$bin simplify out/fandisk_dense.ply -o out/fandisk_simplified.ply --normal-tol 0.13 --target 10357 \
  --report out/fandisk_report.json
$bin eval out/fandisk_dense.ply out/fandisk_simplified.ply --report out/fandisk_eval.json
echo "demo: wrote out/sim_view0_simplified.ply, out/fandisk_simplified.ply and their reports"
