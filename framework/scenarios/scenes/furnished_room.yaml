# Written by hand; the mesh by make_meshes.py (python tools/make_meshes.py).
description: A furnished office of 8 m x 6.4 m x 3 m (y up), 975 faces - 12 desks with monitors and chairs, 3 shelves of books - and 6 ceiling
  lamps (emissive quads of the mesh, area lights). Every face is an axis-aligned rectangle of furnished_room.obj; walls face inward.
mesh: furnished_room.obj
camera:
  position: [7.6, 2.6, 6.1]
  look_at: [3.5, 0.7, 2.4]
  up: [0, 1, 0]
  vertical_fov_deg: 60
  width: 512
  height: 384
