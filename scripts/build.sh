#!/usr/bin/env bash
# Configures and builds scanpipe into build/ (Release, Ninja, ccache when present).
# Extra CMake arguments pass through, e.g. scripts/build.sh -DSCANPIPE_BENCH=ON
set -euo pipefail
cd "$(dirname "$0")/.."
werror=OFF
[[ "${CI:-}" == true ]] && werror=ON
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DSCANPIPE_WERROR=$werror -DSCANPIPE_TESTS=ON "$@" >/dev/null
cmake --build build -j"$(nproc)"
