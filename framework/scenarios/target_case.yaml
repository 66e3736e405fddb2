name: target_case
description: "The case the performance targets are stated for: 256 bins, A_min 1/1024, AR and IV
  (about a million AR links), staged and fast, 10 repetitions, 1 bounce."
scene: scenes/cornell_box.yaml
axes:
  bins: [256]
  a_min: [1/1024]
  method: [ar, iv]
  backend: [all]
  device: [all]
measure:
  modes: [staged, fast]
  warmup: 2
  repeats: 10
  bounces: 1
