"""The face, material and light records the kernels read (``kernels/patch.cl``), made on the
host at upload, and the table of TREE nodes that ``patch_at`` decodes patches from.

A patch's geometry itself (corners, centre, frame, area, front bins) is evaluated on the device
from these records; the host side only lays them out as ``float4`` rows. A face's bounding box
rides in its record: the oracle's plane tolerance and the bin search's rounding bound of a link
are taken from its two faces' boxes, so distant geometry changes neither.
"""

from __future__ import annotations

import numpy as np

from backends.opencl.device_runtime import DeviceArray, Runtime
from framework.toolkit import SceneGeometry

#: float4 rows per face: (origin, area), u, v, normal, tangent, bitangent, box_min, box_max
#: (``FACE_STRIDE`` of kernels/common.cl).
FACE_ROWS = 8
#: double4 rows per face of the float64 records: origin, u, v, normal, tangent, bitangent.
FACE64_ROWS = 6
NODE_ID = np.dtype((np.int32, 4))


def vec4(array: np.ndarray) -> np.ndarray:
    """(N, 3) -> (N, 4) float32 with a zero fourth component."""
    out = np.zeros((array.shape[0], 4), dtype=np.float32)
    out[:, :3] = array
    return out


def face_table(geometry: SceneGeometry) -> np.ndarray:
    """(F, 8, 4) float32: (origin, area), (u, 0), (v, 0), (normal, 0), (tangent, 0),
    (bitangent, 0), (box_min, 0), (box_max, 0) per face; the bounding box gives the oracle's
    per-link tolerance."""
    faces = geometry.faces
    table = np.zeros((faces.count, FACE_ROWS, 4), dtype=np.float32)
    for slot, vectors in enumerate((faces.origin, faces.u, faces.v, faces.normal,
                                    faces.tangent, faces.bitangent, faces.box_min,
                                    faces.box_max)):
        table[:, slot, :3] = vectors
    table[:, 0, 3] = faces.area
    return table


def face_table64(geometry: SceneGeometry) -> np.ndarray:
    """(F, 6, 4) float64: origin, u, v, normal, tangent, bitangent (w = 0) per face, the host's
    float64 values, for the bin search in double (``FACE64_STRIDE`` of kernels/recode.cl)."""
    faces = geometry.faces
    table = np.zeros((faces.count, FACE64_ROWS, 4), dtype=np.float64)
    for slot, vectors in enumerate((faces.origin, faces.u, faces.v, faces.normal,
                                    faces.tangent, faces.bitangent)):
        table[:, slot, :3] = vectors
    return table


def material_table(geometry: SceneGeometry) -> np.ndarray:
    """(F, 2, 4) float32: (albedo, 0), (emission, 0) per face."""
    faces = geometry.faces
    return np.stack([vec4(faces.albedo), vec4(faces.emission)], axis=1)


def light_table(geometry: SceneGeometry) -> np.ndarray:
    """(NLt, 4, 4) float32: (origin, area), (u, 0), (v, 0), (radiance, 0) per light."""
    lights = geometry.lights
    table = np.stack([vec4(lights.origin), vec4(lights.u), vec4(lights.v),
                      vec4(lights.radiance)], axis=1)
    table[:, 0, 3] = lights.area
    return table


def node_ids(runtime: Runtime, geometry: SceneGeometry, tree_offset: DeviceArray) -> DeviceArray:
    """int4 (T) (face, level, i, j) of every TREE node (kernel ``node_ids``), so that patch
    geometry needs no search over faces and levels."""
    size = geometry.tree.size
    ids = runtime.empty(size, NODE_ID)
    runtime.launch("links", "node_ids", size, tree_offset, geometry.faces.count, size, ids)
    return ids
