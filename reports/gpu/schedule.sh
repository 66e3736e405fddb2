#!/usr/bin/env bash
# The framework's fused schedule on one card, for Warp, Torch and OpenCL.
#
#   reports/gpu/schedule.sh OUT_DIR tests   # the CUDA tests of every lowering
#   reports/gpu/schedule.sh OUT_DIR bench   # the target case gated, kernel profiles, dynamic scene
#
# tests: OUT_DIR/card.txt, backends.txt, tests.txt (pytest -k "cuda or nvidia" over the fused,
# schedule, conformance and backend tests) and schedule.txt (every backend's trace of steps,
# CPU and GPU devices together). bench: OUT_DIR/target_case.tar.gz (the run directory of
# `linkbench run target_case --device gpu`, every point gated), target_case.md (its Table 1 and
# Table 2), profiles.txt and profiles.tar.gz (`linkbench profile BACKEND --case fast`, printed
# and as JSON), dynamic.txt (the
# frame rates of `linkbench animate dynamic --mode fast` per backend).
set -uo pipefail
out=${1:?usage: $0 OUT_DIR tests|bench}
part=${2:?usage: $0 OUT_DIR tests|bench}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv \
    > "$out/card.txt" 2>&1
echo "commit: ${LINKBENCH_COMMIT:-unknown}" >> "$out/card.txt"
if [[ $part == tests ]]; then
    python -m framework backends > "$out/backends.txt" 2>&1
    timeout "${LINKBENCH_TEST_TIMEOUT:-420}" python -m pytest -q -p no:cacheprovider -rs \
        -k "cuda or nvidia" tests/test_fused.py tests/test_warp_backend.py \
        tests/test_torch_backend.py tests/test_torch_graphs.py tests/test_opencl_backend.py \
        tests/test_opencl_recording.py tests/test_unlinked_face.py tests/test_conformance.py \
        tests/test_light_conformance.py tests/test_deferred_frames.py tests/test_frame_graphs.py \
        tests/test_capture.py > "$out/tests.txt" 2>&1
    echo "tests: exit $?"; tail -n 4 "$out/tests.txt"
    timeout 150 python -m pytest -q -p no:cacheprovider tests/test_schedule.py \
        > "$out/schedule.txt" 2>&1
    echo "schedule: exit $?"; tail -n 2 "$out/schedule.txt"
    exit 0
fi
run=/tmp/target_case
rm -rf "$run"
timeout "${LINKBENCH_RUN_TIMEOUT:-240}" python -m framework run target_case --device gpu \
    --out "$run" > "$out/run.txt" 2>&1 || echo "run: exit $?"
tar -czf "$out/target_case.tar.gz" -C /tmp target_case
{ python -m framework report "$run" --table 1; python -m framework report "$run" --table 2; } \
    > "$out/target_case.md" 2>&1
mkdir -p /tmp/profiles
for target in "warp cuda:0" "torch cuda:0" "opencl gpu"; do
    set -- $target
    echo "== profile $1 $2"
    timeout 120 python -m framework profile "$1" --device "$2" --case fast --force \
        --out "/tmp/profiles/profile-$1.json" 2>&1 || echo "profile $1: exit $?"
done > "$out/profiles.txt"
tar -czf "$out/profiles.tar.gz" -C /tmp profiles
for backend in warp torch opencl; do
    echo "== $backend"
    timeout 120 python -m framework animate dynamic --backend "$backend" --device gpu \
        --mode fast --frames 36 --warmup 3 --out "/tmp/dynamic-$backend.gif" 2>&1 | tail -n 4
done > "$out/dynamic.txt"
tail -n 25 "$out/run.txt"; cat "$out/dynamic.txt"
