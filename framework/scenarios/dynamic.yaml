# A fully dynamic canonical box (the paper's Figure 1): the tall block turns once about the
# vertical axis through its centre while it moves, and the ceiling light circles under the
# ceiling. Every frame rebuilds links, tree, direct light and 3 Antiradiance bounces from scratch.
name: dynamic
description: Canonical Cornell box, tall block turning and moving, ceiling light orbiting;
  Figure 1's scale (about 4k patches and 215k links per frame with 64 bins, A_min 1/512, two
  rounds of push-down).
scene: scenes/cornell_box.yaml
config:
  bins: 64
  a_min: 1/512
  method: ar
  push_down: 2
  note: 'NP 3976, NL 215k on the reference at rest; the paper reports 4k patches and 280k links'
bounces: 3
render:
  width: 512
  height: 512
  exposure: 1.0
  smooth: true
animation:
  duration: 3.0
  frames: 36
  playback_fps: 12
  groups:
  - name: tall_block
    faces: [tall_*]
    pivot: centre
    note: the turning block clears the short block by at least 5 cm and the walls by 5 cm
    keyframes:
    - {t: 0.0, translate: [0.0, 0.0, 0.0], rotate: {axis: [0, 1, 0], angle_deg: 0}}
    - {t: 0.75, translate: [-0.05, 0.0, 0.05], rotate: {axis: [0, 1, 0], angle_deg: 90}}
    - {t: 1.5, translate: [-0.06, 0.0, 0.12], rotate: {axis: [0, 1, 0], angle_deg: 180}}
    - {t: 2.25, translate: [-0.03, 0.0, 0.06], rotate: {axis: [0, 1, 0], angle_deg: 270}}
    - {t: 3.0, translate: [0.0, 0.0, 0.0], rotate: {axis: [0, 1, 0], angle_deg: 360}}
  - name: ceiling_light
    lights: [ceiling_light]
    path: {type: orbit, centre: [0.5, 0.995, 0.5], radius: 0.15, axis: [0, 1, 0], period: 3.0}
