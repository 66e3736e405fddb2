name: storage
description: "The light in both storages at the target case (256 bins, A_min 1/1024, AR and IV): the paper's dense bins against the
  sparse storage (docs/spec-choices.md, Sparse light storage), 3 bounces in fast mode, every point's light gated against the
  reference's dense light; the summary gives both storages' MB. Every first-party backend keeps both storages; a plug-in that keeps only the dense one has its sparse points refused by name."
scene: scenes/cornell_box.yaml
axes:
  bins: [256]
  a_min: [1/1024]
  method: [ar, iv]
  storage: [dense, sparse]
  backend: [all]
  device: [all]
measure: {modes: [fast], warmup: 2, repeats: 10, bounces: 3}
