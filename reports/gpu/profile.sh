#!/usr/bin/env bash
# Kernel times per phase of a fast-mode frame on every GPU backend (reports/gpu/kernel_profile.py),
# for the canonical box at 256 bins, A_min 1/1024 and for the dynamic scene at t = 0.4 s.
#   bash reports/gpu/profile.sh OUT
set -uo pipefail
out=${1:?usage: profile.sh OUT}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader > "$out/card.txt"
for case in fast dynamic; do
  for backend in warp opencl torch; do
    device=cuda:0; [ "$backend" = opencl ] && device=gpu
    timeout "${LINKBENCH_PROFILE_TIMEOUT:-150}" python reports/gpu/kernel_profile.py "$backend" \
      "$device" --case "$case" --out "$out/$backend-$case.json" > "$out/$backend-$case.txt" 2>&1 \
      || echo "$backend $case: exit $?" >> "$out/$backend-$case.txt"
  done
done
