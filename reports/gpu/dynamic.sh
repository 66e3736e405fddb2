#!/usr/bin/env bash
# Frame rate of the fully dynamic box (Figure 1's scale) on every GPU backend, one card, one run.
#
#   reports/gpu/dynamic.sh OUT_DIR [FRAMES]
#
# For each backend with a GPU device: `linkbench animate scenarios/dynamic.yaml --device gpu
# --mode fast` (links, tree, direct light, 3 AR bounces and a 512 x 512 render rebuilt every
# frame), writing OUT_DIR/dynamic-BACKEND.gif and the per-frame tables in OUT_DIR/dynamic-BACKEND/.
# Each backend gets at most LINKBENCH_DYNAMIC_TIMEOUT seconds (default 150), so one slow or hung
# backend cannot take the others' time.
set -uo pipefail
out=${1:?usage: $0 OUT_DIR [FRAMES]}
frames=${2:-36}
limit=${LINKBENCH_DYNAMIC_TIMEOUT:-150}
mkdir -p "$out"
for backend in warp torch opencl; do
    echo "== dynamic: $backend (gpu), $frames frames"
    timeout "$limit" python -m framework animate scenarios/dynamic.yaml --backend "$backend" \
        --device gpu --mode fast --frames "$frames" --warmup 3 \
        --out "$out/dynamic-$backend.gif" --results "$out/dynamic-$backend" \
        || echo "dynamic: $backend failed or ran past ${limit} s (exit $?)"
done
