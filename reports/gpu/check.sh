#!/usr/bin/env bash
# The GPU half of the test suite on the card, then every fast path against the stages it
# replaces (scenarios/fast_paths.yaml) with Table 2's report.
#
#   reports/gpu/check.sh OUT_DIR
#
# Writes OUT_DIR/card.txt, OUT_DIR/tests.txt and tests-switched.txt (pytest's summaries, with the
# kernel switches' defaults and their other values), OUT_DIR/fast_paths/ (the run)
# and OUT_DIR/table2.md. LINKBENCH_TEST_TIMEOUT and LINKBENCH_RUN_TIMEOUT (seconds) bound the
# two halves.
set -uo pipefail
out=${1:?usage: $0 OUT_DIR}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > "$out/card.txt" 2>&1
python -m framework backends > "$out/backends.txt" 2>&1
tests=(tests/test_fused.py tests/test_warp_backend.py tests/test_warp_rounds.py tests/test_warp_gather.py
       tests/test_torch_backend.py tests/test_torch_triton.py tests/test_opencl_backend.py
       tests/test_opencl_scan.py tests/test_conformance.py tests/test_conformance_large.py
       tests/test_light_conformance.py tests/test_capture.py tests/test_dynamic_conformance.py)
# Every kernel form on the card: the defaults, then Torch's Triton kernels, Warp's one-pass
# rounds and its segmented gather (each switch's other value).
timeout "${LINKBENCH_TEST_TIMEOUT:-300}" python -m pytest -q -p no:cacheprovider -rs \
    -k "cuda or nvidia" "${tests[@]}" > "$out/tests.txt" 2>&1
echo "tests: exit $?"; tail -n 5 "$out/tests.txt"
LINKBENCH_TORCH_TRITON=1 LINKBENCH_WARP_ROUNDS=one-pass LINKBENCH_WARP_GATHER=segmented \
    timeout "${LINKBENCH_TEST_TIMEOUT:-300}" \
    python -m pytest -q -p no:cacheprovider -rs -k "(torch or warp) and cuda" "${tests[@]}" \
    > "$out/tests-switched.txt" 2>&1
echo "tests with the switches' other values: exit $?"
tail -n 5 "$out/tests-switched.txt"
timeout "${LINKBENCH_RUN_TIMEOUT:-240}" python -m framework run scenarios/fast_paths.yaml \
    --device gpu --out "$out/fast_paths" > "$out/run.txt" 2>&1 || echo "run: exit $?"
python -m framework report "$out/fast_paths" --table 2 > "$out/table2.md" 2>&1
python -m framework report "$out/fast_paths" --table 1 > "$out/table1.md" 2>&1
tail -n 30 "$out/run.txt"
