name: faces_10k
description: Ten thousand random quads (0.2-0.6 m in a cube; framework/core/randomscene.py, seed 1) in fast mode, AR and IV at 16
  bins and A_min 1/4 m^2 (the growth scenario's largest point), without the reference's gate (its link creation would take about
  half an hour on a CPU); the root round's 100 M face pairs run in chunks (LINKBENCH_ROOT_CHUNK). For a card - linkbench run
  faces_10k --device gpu.
scenes:
- {random: 10000, seed: 1}
axes:
  bins: [16]
  a_min: [1/4]
  method: [iv, ar]
  backend: [all]
  device: [all]
measure: {modes: [fast], warmup: 1, repeats: 3, bounces: 0, check: false}
memory_limit_gb: 110
