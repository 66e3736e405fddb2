name: growth_cpu
description: Growth with the number of faces, at sizes a CPU runs today - the canonical box (16 faces), random scenes of 32 to 512 faces and
  the furnished room (975 faces) - link creation only (no bounces), AR at 16 bins and A_min 1/4 m^2 on every CPU backend. growth.yaml goes
  on to 10,000 faces on a GPU.
scenes:
- cornell_box
- {random: 32, seed: 1}
- {random: 64, seed: 1}
- {random: 128, seed: 1}
- {random: 256, seed: 1}
- {random: 512, seed: 1}
- furnished_room
axes:
  bins: [16]
  a_min: [1/4]
  method: [ar]
  backend: [all]
  device: [cpu]
measure: {modes: [staged], warmup: 1, repeats: 3, bounces: 0, check: false}
