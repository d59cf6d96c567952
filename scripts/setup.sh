#!/usr/bin/env bash
# Installs every Debian 12 package scanpipe's build, tests and demo need, then extracts
# the few CGAL demo meshes and point sets the tests and benchmarks use into data/.
# Non-interactive and idempotent; nothing is fetched from anywhere but Debian's archive.
set -euo pipefail
cd "$(dirname "$0")/.."

packages=(
  build-essential cmake ninja-build ccache pkg-config
  libeigen3-dev libnanoflann-dev libcli11-dev nlohmann-json3-dev libyaml-cpp-dev
  libfmt-dev libgtest-dev
  libopencv-dev libaravis-dev aravis-tools libusb-1.0-0-dev libceres-dev
  xvfb xauth libx11-dev iproute2
  libcgal-demo
  python3-open3d python3-numpy
)
# Benchmark-only peers (CGAL, OpenCV's structured_light module): SCANPIPE_BENCH=1.
if [[ "${SCANPIPE_BENCH:-0}" == 1 ]]; then packages+=(libcgal-dev libtbb-dev libopencv-contrib-dev); fi
# The sanitizer builds and fuzzers (scripts/sanitize.sh, scripts/fuzz.sh): clang and its runtimes.
if [[ "${SCANPIPE_SANITIZERS:-0}" == 1 ]]; then packages+=(clang-14 libclang-rt-14-dev libomp-14-dev); fi

as_root() { if [[ $(id -u) -eq 0 ]]; then "$@"; else sudo "$@"; fi; }

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup: installing ${missing[*]}"
  as_root apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "setup: all Debian packages present"
fi

# CGAL's demo data set ships as one tarball in the package's documentation folder.
archive=/usr/share/doc/libcgal-demo/data.tar.gz
[[ -f $archive ]] || { echo "setup: $archive not found (is libcgal-demo installed?)" >&2; exit 1; }
wanted=(
  data/meshes/fandisk.off data/meshes/bunny00.off data/meshes/armadillo.off data/meshes/ChineseDragon-10kv.off
  data/meshes/anchor_dense.off data/meshes/couplingdown.off data/meshes/blade.off data/meshes/cube.off
  data/meshes/pinion.off data/meshes/sphere.ply data/meshes/cheese.off data/meshes/mech-holes-shark.off data/meshes/camel.off
  data/points_3
)
mkdir -p data
stamp=data/.extracted
if [[ ! -f $stamp || $archive -nt $stamp || "$(cat "$stamp")" != "${wanted[*]}" ]]; then
  tar -xzf "$archive" -C data --strip-components=1 "${wanted[@]}"
  echo "${wanted[*]}" > "$stamp"
  echo "setup: extracted CGAL demo data into data/"
fi
