name: table2
description: The paper's Table 2 (per-stage times) on the canonical box; 256 bins, A_min 1/1024.
scene: scenes/cornell_box.yaml
axes:
  bins: [256]
  a_min: [1/1024]
  method: [ar, iv]
  backend: [all]
  device: [all]
measure:
  modes: [staged, fast]
  warmup: 1
  repeats: 5
  bounces: 3
