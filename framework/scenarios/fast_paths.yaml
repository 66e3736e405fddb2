name: fast_paths
description: "Each fast path against the stages it replaces, at the target case (256 bins, A_min
  1/1024, AR and IV): staged, refinement alone fused (one graph replay on Warp's CUDA devices),
  all of link creation fused; 3 bounces staged and fused; 10 repetitions. Module load and
  kernel compilation are the build row of the first run."
scene: scenes/cornell_box.yaml
axes:
  bins: [256]
  a_min: [1/1024]
  method: [ar, iv]
  backend: [all]
  device: [all]
measure:
  modes: [staged, refinement, fast]
  warmup: 2
  repeats: 10
  bounces: 3
