#!/usr/bin/env bash
# Regenerates the light figures of reports/figures/ with the reference backend: the canonical box
# with Antiradiance and Implicit Visibility, 64 and 256 bins, A_min 1/64 and 1/1024, 3 bounces,
# smoothed (the paper's Figure 6, right column), and two patch-outline images (Figure 6 a and e).
#
# Usage: reports/make_figures.sh [LINKBENCH_COMMAND]   (default: "python -m framework")
set -euo pipefail
cd "$(dirname "$0")/.."
LINKBENCH=${1:-"python -m framework"}
SCENE=scenarios/scenes/cornell_box.yaml
OUT=reports/figures
mkdir -p "$OUT"

for method in ar iv; do
  for bins in 64 256; do
    for amin in 64 1024; do
      $LINKBENCH render "$SCENE" --method "$method" --bins "$bins" --amin "1/$amin" --bounces 3 \
        --smooth --out "$OUT/box_${method}_${bins}bins_amin1-${amin}.png" --force
    done
  done
done

$LINKBENCH render "$SCENE" --method ar --bins 64 --amin 1/16 --bounces 3 --patches \
  --out "$OUT/box_patches_64bins_amin1-16.png" --force
$LINKBENCH render "$SCENE" --method ar --bins 256 --amin 1/1024 --bounces 3 --patches \
  --out "$OUT/box_patches_256bins_amin1-1024.png" --force
