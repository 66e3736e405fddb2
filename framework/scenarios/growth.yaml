name: growth
description: Growth with the number of faces from the canonical box (16 faces) through random scenes and the two shipped meshes (the
  furnished room, 975 faces; the building floor, 4,686) up to 10,000 faces - link creation only, AR and IV at 16 bins and A_min 1/4 m^2, on
  a card. The memory estimate of the 10,000-face root round is 100 GB (memory_limit_gb 110 lets it through; the CPU backends measured about 50 B
  per root pair, 5 GB); growth_cpu.yaml is the CPU-sized variant.
scenes:
- cornell_box
- {random: 64, seed: 1}
- {random: 256, seed: 1}
- furnished_room
- {random: 1000, seed: 1}
- {random: 2000, seed: 1}
- building_floor
- {random: 7000, seed: 1}
- {random: 10000, seed: 1}
axes:
  bins: [16]
  a_min: [1/4]
  method: [ar, iv]
  backend: [all]
  device: [all]  # run it on a card: linkbench run growth --device gpu
measure: {modes: [staged], warmup: 1, repeats: 3, bounces: 0, check: false}
memory_limit_gb: 110
