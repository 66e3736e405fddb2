name: table1
description: The paper's Table 1 on the canonical Cornell box; 64 and 256 bins, four A_min, AR and IV.
scene: scenes/cornell_box.yaml
axes:
  bins: [64, 256]
  a_min: [1/16, 1/64, 1/256, 1/1024]
  method: [ar, iv]
  backend: [all]
  device: [all]
measure:
  modes: [staged, fast]
  warmup: 1
  repeats: 3
  bounces: 3
