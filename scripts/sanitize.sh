#!/usr/bin/env bash
# The sanitizer builds, with clang: the whole project and its libFuzzer targets under
# AddressSanitizer + UndefinedBehaviorSanitizer in build-asan/, where the whole test
# suite runs once more; then the camera tests (their threads are plain threads) under
# ThreadSanitizer in build-tsan/. Any report fails the run (no error is recovered from).
set -euo pipefail
cd "$(dirname "$0")/.."
SCANPIPE_SANITIZERS=1 scripts/setup.sh
here=$(pwd)
# Warnings are the release build's business (-Werror there in CI): instrumented code
# defeats the vectorizer, and clang then warns about every `omp simd` loop it could not
# vectorize. Here only the sanitizers' reports count.
common=(-G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++-14 -DSCANPIPE_WERROR=OFF -DSCANPIPE_TESTS=ON)

echo "sanitize: AddressSanitizer + UndefinedBehaviorSanitizer"
cmake -S . -B build-asan "${common[@]}" -DSCANPIPE_SANITIZE=address,undefined -DSCANPIPE_FUZZ=ON >/dev/null
cmake --build build-asan -j"$(nproc)"
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:strict_string_checks=1
export LSAN_OPTIONS=suppressions=$here/tests/sanitizers/lsan.supp:print_suppressions=0
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
# The whole-set registration runs (8 views each, 8-34 s in the release build: the
# multi-view and no-prior ones, the merges from an off prior, from none and from a
# calibrated axis) take over five minutes each here, and the README's examples (a
# test that runs the command as a user would) several times that; their code runs under
# ASan in the other registration, calibration and merge tests (pairwise ICP, FPFH and
# RANSAC on refused and symmetric pairs, a failing 8-view registration, the axis fit).
# The couplingdown's no-prior runs (4-6 s in the release build, a rendered turntable set
# and two no-prior matchings; the pinion's 4 s take 146 s here) are left out too: their
# rivals refined by ICP and their loop checks run here in the pinion's and the chain's
# tests.
# The final pass's test registers 8 views six times (7 s in the release build); the final
# pass itself runs here in every other multi-view test (it is on by default). So do the
# rendered sets registered both ways, with and without the window planes and the crease
# pairs (8 s each in the release build, 275 s and over 300 s here): the projection and
# the crease marks run here in the normals' roof test, and on decoded views in the
# merges of a recording (Merge.PairsWhoseNormalsAgree...).
# The scan pipeline's whole runs register too (over 7 minutes for the first here); its
# stages run under ASan in Pipeline.TwoViewsThroughEveryStageButRegistration, and all of
# it under ThreadSanitizer below.
ctest --test-dir build-asan --output-on-failure -j"$(nproc)" \
  -E '^(WindowProjector|ReadmeExamples|Multiview\.EightViewsOfTheFandiskFromAnOffPrior|Multiview\.TheFinalPassOverMoreSamples|Multiview\.ViewsOnTheirWindowPlanes|Multiview\.TheFinalPassWithoutCreasePairs|Coarse\.PlacesEvery|Coarse\.SkipOnePairs|Coarse\.AmbiguousPairs|Merge\.ATurntableRunFromAnOffPriorIsRegisteredAndReduced|Merge\.PriorsFromACalibratedTurntableAxis|Merge\.ARecordingWithNoPrior|Pipeline\.AScan|Pipeline\.TheScanCommand|Pipeline\.ABrokenFrame)'
# Qt's X11 layer hands libxkbcommon a keymap name that is not NUL-terminated within its
# buffer and strndup's length bounds the copy: correct, but strict_string_checks reads
# to the NUL. Only here, where our code under test is a window, is that check off.
ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 ctest --test-dir build-asan --output-on-failure -R '^WindowProjector'

echo "sanitize: ThreadSanitizer (camera, recorder and scan pipeline tests)"
cmake -S . -B build-tsan "${common[@]}" -DSCANPIPE_SANITIZE=thread >/dev/null
cmake --build build-tsan -j"$(nproc)" --target test_camera test_acquire_units test_pipeline scanpipe
export TSAN_OPTIONS="halt_on_error=1:second_deadlock_stack=1:suppressions=$here/tests/sanitizers/tsan.supp"
# One OpenMP thread: the OpenMP runtime is not instrumented, and the camera's threads are the subject.
OMP_NUM_THREADS=1 build-tsan/tests/test_camera
OMP_NUM_THREADS=1 build-tsan/tests/test_acquire_units
# The scan pipeline: capture, decode and view threads joined by bounded queues.
OMP_NUM_THREADS=1 build-tsan/tests/test_pipeline
