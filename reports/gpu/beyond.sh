#!/usr/bin/env bash
# Beyond the paper on one card: the CUDA tests of the chunked root round, the sparse light on
# every backend, Torch's culled render and shadows, the recordings and the fused paths,
# Torch's render and direct-light kernels against the reference and the dynamic box's frames
# (kernels), the building floor and ten thousand faces in fast mode (floor: the floor gated, when the lease
# has the minutes its reference takes), both light storages, Torch's fast paths again, the growth
# sweep (growth: Warp first, then the others), the fully dynamic furnished room (room) and the
# three backends' fast paths in one run (parity), the dynamic box on the three backends in one
# run, each posed on the device (dynamic).
#
#   reports/gpu/beyond.sh OUT_DIR [PARTS]
#   # PARTS: any of "tests kernels thousands floor storage torch growth room parity dynamic"
#
# Writes OUT_DIR/card.txt, tests.txt and, per part, PART.txt (the command's output, its tables
# last) and PART.tar.gz (the run directory: manifest, points, summaries). Each part runs under
# its own time limit (LINKBENCH_PART_TIMEOUT, default 240 s), so a slow one leaves the others
# their time (the tests: LINKBENCH_TEST_TIMEOUT, default 200 s); the run directories are written as the points finish, so a part cut short keeps
# the points it measured.
set -uo pipefail
out=${1:?usage: $0 OUT_DIR [PARTS]}
parts=${2:-tests thousands storage torch}
limit=${LINKBENCH_PART_TIMEOUT:-240}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv \
    > "$out/card.txt" 2>&1
echo "commit: ${LINKBENCH_COMMIT:-unknown}" >> "$out/card.txt"
runs=$(mktemp -d)
wants() { [[ " $parts " == *" $1 "* ]]; }
run() {  # NAME ARGS...: linkbench run ARGS --out RUNS/NAME, under the limit
    local name=$1
    shift
    timeout --kill-after=20 "$limit" python -m framework run "$@" --device gpu \
        --out "$runs/$name" > "$out/$name.txt" 2>&1
    echo "$name: exit $?"
    tar -czf "$out/$name.tar.gz" -C "$runs" "$name" 2>/dev/null
    grep -E "ok|mismatch|error|unchecked" "$out/$name.txt" | grep -E "cuda|nvidia" | tail -n 12
}
if wants tests; then
    timeout "${LINKBENCH_TEST_TIMEOUT:-200}" python -m pytest -q -p no:cacheprovider -rs -k "cuda or nvidia or gpu" \
        tests/test_root_chunks.py tests/test_warp_sparse.py tests/test_light_sparse.py \
        tests/test_schedule.py tests/test_torch_sparse.py tests/test_opencl_sparse.py \
        tests/test_torch_culling.py tests/test_torch_graphs.py tests/test_opencl_recording.py \
        tests/test_fused.py > "$out/tests.txt" 2>&1
    echo "tests: exit $?"; tail -n 3 "$out/tests.txt"
fi
if wants kernels; then   # Torch's kernels (render, direct light, posing), compiled, and its walk and posing
    timeout "${LINKBENCH_TEST_TIMEOUT:-200}" python -m pytest -q -p no:cacheprovider -rs -k "torch and cuda" \
        tests/test_light_conformance.py tests/test_frame_schedule.py tests/test_torch_graphs.py \
        tests/test_dynamic_conformance.py tests/test_torch_posing.py tests/test_torch_upload.py \
        tests/test_torch_triton_pose.py > "$out/kernels.txt" 2>&1
    echo "kernels: exit $?"; tail -n 3 "$out/kernels.txt"
    timeout --kill-after=20 "$limit" python -m framework animate dynamic --backend torch \
        --device gpu --mode fast --frames 36 --warmup 3 --out "$out/kernels_torch.gif" \
        --results "$runs/kernels_torch" > "$out/kernels_torch.txt" 2>&1
    echo "kernels torch: exit $?"; tail -n 2 "$out/kernels_torch.txt"
    tar -czf "$out/kernels_torch.tar.gz" -C "$runs" kernels_torch 2>/dev/null
fi
wants floor && run floor floor
wants thousands && run thousands thousands
wants storage && run storage storage
wants torch && run torch fast_paths --backend torch
wants parity && run parity fast_paths
if wants growth; then
    run growth_warp growth --backend warp
    run growth_others growth --backend torch,opencl
fi
if wants room; then
    for b in ${LINKBENCH_ROOM_BACKENDS:-warp torch opencl}; do
        timeout --kill-after=20 "$limit" python -m framework animate scenarios/dynamic_room.yaml \
            --backend "$b" --device gpu --mode fast --out "$out/room_$b.gif" \
            --results "$runs/room_$b" > "$out/room_$b.txt" 2>&1
        echo "room $b: exit $?"; tail -n 2 "$out/room_$b.txt"
        tar -czf "$out/room_$b.tar.gz" -C "$runs" "room_$b" 2>/dev/null
    done
fi
if wants dynamic; then
    for b in ${LINKBENCH_DYNAMIC_BACKENDS:-warp torch opencl}; do
        timeout --kill-after=20 "$limit" python -m framework animate dynamic --backend "$b" \
            --device gpu --mode fast --frames 72 --warmup 3 --out "$out/dynamic_$b.gif" \
            --results "$runs/dynamic_$b" > "$out/dynamic_$b.txt" 2>&1
        echo "dynamic $b: exit $?"; tail -n 2 "$out/dynamic_$b.txt"
        tar -czf "$out/dynamic_$b.tar.gz" -C "$runs" "dynamic_$b" 2>/dev/null
    done
fi
exit 0
