name: smoke
description: "A few seconds on any machine, every installed backend and device, checked against the reference."
scene: scenes/cornell_box.yaml
axes:
  bins: [64]
  a_min: [1/16, 1/64]
  method: [ar, iv]
  backend: [all]
  device: [all]
measure:
  modes: [staged]
  warmup: 1
  repeats: 2
  bounces: 1
