#!/usr/bin/env bash
# Kernel times per phase of a fast-mode frame on every GPU backend (linkbench profile),
# for the canonical box at 256 bins, A_min 1/1024 and for the dynamic scene at t = 0.4 s. Torch
# runs twice: with its Triton kernels (torch, LINKBENCH_TORCH_TRITON=1) and without (torch-eager);
# OpenCL with its GPU scan (opencl) and with the CPU's serial chunks (opencl-chunks); Warp with
# its three-pass rounds (warp), its one-pass rounds (warp-one-pass, LINKBENCH_WARP_ROUNDS) and its
# segmented gather (warp-segmented, LINKBENCH_WARP_GATHER).
#   bash reports/gpu/profile.sh OUT      (LINKBENCH_PROFILE_CASES="fast" for one case)
set -uo pipefail
out=${1:?usage: profile.sh OUT}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader > "$out/card.txt"
profile() {  # label backend device case [env assignments]
  local label=$1 backend=$2 device=$3 case=$4
  shift 4
  env "$@" timeout "${LINKBENCH_PROFILE_TIMEOUT:-150}" python -m framework profile \
    "$backend" --device "$device" --case "$case" --out "$out/$label-$case.json" --force \
    > "$out/$label-$case.txt" 2>&1 \
    || echo "$label $case: exit $?" >> "$out/$label-$case.txt"
}
for case in ${LINKBENCH_PROFILE_CASES:-fast dynamic}; do
  profile warp warp cuda:0 "$case" LINKBENCH_WARP_ROUNDS=three-pass
  profile warp-one-pass warp cuda:0 "$case" LINKBENCH_WARP_ROUNDS=one-pass
  profile warp-segmented warp cuda:0 "$case" LINKBENCH_WARP_GATHER=segmented
  profile opencl opencl gpu "$case"
  profile opencl-chunks opencl gpu "$case" LINKBENCH_OPENCL_SCAN=chunks
  profile torch torch cuda:0 "$case" LINKBENCH_TORCH_TRITON=1
  profile torch-eager torch cuda:0 "$case" LINKBENCH_TORCH_TRITON=0
done
