# Written by hand; the mesh by make_meshes.py (python tools/make_meshes.py).
description: One floor of an office building, 40 m x 15 m x 3 m (y up), 4,686 faces - a corridor between two rows of 5 furnished offices,
  walls with door openings, a floor and a ceiling per room - and 38 ceiling lamps (emissive quads of the mesh, area lights). The camera
  looks down through the ceiling, which faces inward (away from it) and is culled.
mesh: building_floor.obj
camera:
  position: [20.0, 34.0, 22.0]
  look_at: [20.0, 0.0, 7.5]
  up: [0, 1, 0]
  vertical_fov_deg: 50
  width: 640
  height: 320
