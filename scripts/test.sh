#!/usr/bin/env bash
# Builds scanpipe and runs every GoogleTest suite through CTest.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/build.sh
ctest --test-dir build --output-on-failure -j"$(nproc)"
