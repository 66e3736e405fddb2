# The fully dynamic scene at a thousand faces: the furnished office (975 faces, 6 lamps) with one
# chair turning in place while it slides back from its desk, and one lamp circling under the
# ceiling. Every frame rebuilds links, tree, direct light and 3 Antiradiance bounces from scratch.
name: dynamic_room
description: The furnished room (975 faces), a chair turning and sliding, a ceiling lamp orbiting; the growth scenario's
  configuration (16 bins, A_min 1/4 m^2), 3 Antiradiance bounces a frame. linkbench animate dynamic_room --backend warp --device gpu
  --mode fast.
scene: scenes/furnished_room.yaml
config:
  bins: 16
  a_min: 1/4
  method: ar
  push_down: 0
bounces: 3
render:
  width: 512
  height: 384
  exposure: 1.0
  smooth: true
animation:
  duration: 3.0
  frames: 24
  playback_fps: 8
  groups:
  - name: chair
    faces: [chair0_0*]
    pivot: centre
    keyframes:
    - {t: 0.0, translate: [0.0, 0.0, 0.0], rotate: {axis: [0, 1, 0], angle_deg: 0}}
    - {t: 1.5, translate: [0.0, 0.0, 0.3], rotate: {axis: [0, 1, 0], angle_deg: 180}}
    - {t: 3.0, translate: [0.0, 0.0, 0.0], rotate: {axis: [0, 1, 0], angle_deg: 360}}
  - name: lamp
    lights: [lamp0*]
    path: {type: orbit, centre: [1.6, 2.99, 1.8], radius: 0.3, axis: [0, 1, 0], period: 3.0}
