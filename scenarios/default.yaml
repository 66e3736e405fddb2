name: default
description: "The main job, Table 1's middle rows on the canonical box, on every backend and device present."
scene: scenes/cornell_box.yaml
axes:
  bins: [64, 256]
  a_min: [1/64, 1/256]
  method: [ar, iv]
  backend: [all]
  device: [all]
measure:
  modes: [staged, fast]
  warmup: 1
  repeats: 3
  bounces: 3
