#!/usr/bin/env bash
# Runs every example command of README.md's "The command" section, in the order written,
# in a fresh folder holding a copy of config/ and data/ (and the build tree linked as
# build/), so the README and what it claims cannot drift apart. Example lines are the
# indented code lines outside ``` fences, comments skipped, backslash continuations
# joined; a line ending in & runs in the background (a later `wait` line waits for it). Stops at the first command that
# fails, naming it.
#
#   scripts/readme_examples.sh [README.md] [BUILD_DIR]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
readme="${1:-$root/README.md}"
build="$(cd "${2:-$root/build}" && pwd)"
work="$(mktemp -d /tmp/scanpipe-readme.XXXXXX)"
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT
cp -r "$root/config" "$root/data" "$work/"
ln -s "$build" "$work/build"

commands="$work/commands.txt"
awk '
  /^## / { inside = ($0 == "## The command") ; next }
  !inside { next }
  /^```/ { fenced = !fenced; next }
  fenced { next }
  /^    / {
    line = substr($0, 5)
    if (cont != "") { line = cont " " line; cont = "" }
    if (line ~ /^[ \t]*#/ || line ~ /^[ \t]*$/) next
    if (line ~ /\\$/) { cont = substr(line, 1, length(line) - 1); next }
    print line
  }' "$readme" > "$commands"
count=$(wc -l < "$commands")
if [ "$count" -lt 10 ]; then
  echo "readme_examples: found only $count example commands in $readme" >&2
  exit 1
fi
cd "$work"
n=0
while IFS= read -r cmd; do
  n=$((n + 1))
  echo "[$n/$count] $cmd"
  start=$(date +%s%N)
  # In this shell (not a child): a background example stays this script's job, and a
  # later `wait` example waits for it.
  if ! eval "$cmd" < /dev/null; then
    echo "readme_examples: example $n failed: $cmd" >&2
    exit 1
  fi
  echo "    $(( ($(date +%s%N) - start) / 1000000 )) ms"
done < "$commands"
wait
echo "readme_examples: all $count example commands ran"
