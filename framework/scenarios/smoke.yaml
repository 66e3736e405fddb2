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
  repeats: 5  # compare's rank test decides from 4 a side (p 0.029 at best), 5 (p 0.008) leave room for its false-discovery control over many keys
  bounces: 1
