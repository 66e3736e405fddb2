name: default
description: "The main job, about half a minute on a 2-core laptop: 64 bins at A_min 1/256 and 256 bins at 1/16 (Table 1's rows of about 65k and 70k AR links, few and many bins), AR and IV, staged and fused, on every backend and device present, beside the paper's GTX 260."
scene: scenes/cornell_box.yaml
axes:
  bins: [64, 256]
  a_min: [1/256, 1/16]
  method: [ar, iv]
  backend: [all]
  device: [all]
zip: [[bins, a_min]]
measure:
  modes: [staged, fast]
  warmup: 1
  repeats: 5  # compare's rank test decides from 4 a side (p 0.029 at best), 5 (p 0.008) leave room for its false-discovery control over many keys
  bounces: 1
