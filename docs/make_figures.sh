#!/usr/bin/env bash
# Renders the figures of docs/reconstruction.md into docs/figures/ (lod-spot.png, transfer.png):
# builds bench/lod_figures (Release) in build-figures/ unless BUILD_DIR names a configured build,
# then runs it. Takes a few minutes (bands 0..48 of spot-6k are computed exactly).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${BUILD_DIR:-$root/build-figures}"
if [ ! -f "$build/CMakeCache.txt" ]; then
  cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release -DCHIHAT_BUILD_TESTS=OFF -DCHIHAT_BUILD_BENCH=ON
fi
cmake --build "$build" --target lod_figures -j "${JOBS:-2}"
"$build/bench/lod_figures" --out "$root/docs/figures"
