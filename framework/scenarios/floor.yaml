name: floor
description: The shipped building floor (4,686 faces, 38 lamps) in fast mode, every point gated against the reference - link creation of
  Implicit Visibility and Antiradiance at 16 bins and A_min 1/4 m^2, the growth scenario's configuration, for the card's target of a
  5,000-face floor in under 10 ms with Warp (linkbench run floor --device gpu). The reference's link creation of the floor takes
  minutes on a CPU; it is computed once per configuration and cached.
scene: scenes/building_floor.yaml
axes:
  bins: [16]
  a_min: [1/4]
  method: [iv, ar]
  backend: [all]
  device: [all]
measure: {modes: [fast], warmup: 1, repeats: 5, bounces: 0}
memory_limit_gb: 110
