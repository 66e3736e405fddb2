name: thousands
description: Thousands of faces in fast mode on a card - the shipped building floor (4,686 faces) and ten thousand random quads
  (0.2-0.6 m in a cube; framework/core/randomscene.py, seed 1), AR and IV at 16 bins and A_min 1/4 m^2 (the growth scenario's
  configuration), without the reference's gate, whose link creation takes minutes (the floor) to half an hour (10,000 faces) on a
  CPU; floor.yaml gates the floor. The root round's 22 M and 100 M face pairs run in chunks (LINKBENCH_ROOT_CHUNK). linkbench run
  thousands --device gpu.
scenes:
- building_floor
- {random: 10000, seed: 1}
axes:
  bins: [16]
  a_min: [1/4]
  method: [iv, ar]
  backend: [all]
  device: [all]
measure: {modes: [fast], warmup: 1, repeats: 5, bounces: 0, check: false}
memory_limit_gb: 110
