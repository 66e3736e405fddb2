"""Device posing (``Backend.upload_posed``): a frame of a moving scene uploaded as its groups'
poses, the face, material and light records computed on the device (``kernels/pose.cl``).

The host's frame (the posed scene and every table of its geometry) and the upload of its
records become one write of the poses (15 float64 a group) and two launches. The rest scene's
float64 origins and edges, its material table and light radiance, and the group of every face
and light, are copied to the device once per rest geometry and pose table layout
(``RestScene``). A posed scene is a ``DeviceScene`` like ``scene.upload``'s: new face,
material and light arrays (and the float64 face records where the runtime searches bins in
double), the layout arrays shared through ``scene.Layouts``. Needs cl_khr_fp64.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from backends.opencl import patch
from backends.opencl.device_runtime import DeviceArray, Runtime
from backends.opencl.scene import DeviceScene, Layouts, check_int32, layout_key, upload_layout
from framework.toolkit import POSE_STRIDE, Capabilities, PerRest, PoseTable, SceneGeometry

#: float4 rows per face of the material table and per light record (patch.material_table,
#: patch.light_table).
MATERIAL_ROWS = 2
LIGHT_ROWS = 4


@dataclass(frozen=True)
class PosedRecords:
    """The arrays one posed scene's records go to, new for every scene as ``scene.upload``
    makes them (flat, on the device): faces float32 (F * 8 * 4), faces64 float64 (F * 6 * 4)
    where the runtime searches bins in double else None, materials float32 (F * 2 * 4), lights
    float32 (NLt * 4 * 4)."""

    faces: DeviceArray
    faces64: DeviceArray | None
    materials: DeviceArray
    lights: DeviceArray


def rest_rows(origin: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, 3, 4) float64 rows origin, u, v (w = 0) of N rest faces or lights, from (N, 3)
    float64 host arrays (``REST_ROWS`` of kernels/pose.cl)."""
    rows = np.zeros((origin.shape[0], 3, 4), dtype=np.float64)
    for slot, vectors in enumerate((origin, u, v)):
        rows[:, slot, :3] = vectors
    return rows


class RestScene:
    """The rest scene on one runtime's device, G groups: origin, u, v rows of faces double4
    (F * 3) and of lights double4 (NLt * 3), the material table float4 (F * 2), the light
    radiance float4 (NLt), the groups int32 (F) and (NLt), and the pose buffer float64
    (max(G, 1) * 15) with its host staging (G * 15, float64).

    Args:
        runtime: the device's runtime.
        rest: the rest scene's geometry.
        poses: a pose table of the animation (its members and group count are kept).
    """

    def __init__(self, runtime: Runtime, rest: SceneGeometry, poses: PoseTable):
        self.runtime = runtime
        faces, lights = rest.faces, rest.lights
        self.faces = runtime.upload(rest_rows(faces.origin, faces.u, faces.v))
        self.materials = runtime.upload(patch.material_table(rest))
        self.lights = runtime.upload(rest_rows(lights.origin, lights.u, lights.v))
        self.radiance = runtime.upload(patch.light_table(rest)[:, 3])
        self.face_group = runtime.upload(poses.face_group.astype(np.int32))
        self.light_group = runtime.upload(poses.light_group.astype(np.int32))
        groups = poses.rotation.shape[0]
        self.poses = runtime.empty(max(groups, 1) * POSE_STRIDE, np.float64)
        self.host = np.zeros(max(groups, 1) * POSE_STRIDE, dtype=np.float64)
        self._written: cl.Event | None = None

    def send(self, poses: PoseTable) -> None:
        """Writes ``poses`` (its G groups) into the device's pose buffer: one copy from the
        host staging, which the host does not wait for (it waits, before writing the staging
        again, for the copy before). The in-order queue runs it after the kernels before."""
        if poses.rotation.shape[0] == 0:
            return
        if self._written is not None:
            self._written.wait()
        poses.rows(self.host)
        self._written = cl.enqueue_copy(self.runtime.queue, self.poses.buffer, self.host,
                                        is_blocking=False)

    def pose(self, records: PosedRecords) -> None:
        """Launches the posing of every face and light into ``records``, on the device."""
        runtime = self.runtime
        num_faces, num_lights = self.face_group.length, self.light_group.length
        faces64 = records.faces if records.faces64 is None else records.faces64
        runtime.launch("pose", "pose_faces", num_faces, self.faces, self.face_group,
                       self.poses, self.materials, num_faces, records.faces, faces64,
                       int(records.faces64 is not None), records.materials)
        runtime.launch("pose", "pose_lights", num_lights, self.lights, self.light_group,
                       self.poses, self.radiance, num_lights, records.lights)


def narrowed(capabilities: Capabilities, runtime: Runtime) -> Capabilities:
    """``capabilities`` with ``device_posing`` only where ``runtime``'s device has
    cl_khr_fp64 (the pose program's kernels are double precision)."""
    return dataclasses.replace(capabilities, device_posing=capabilities.device_posing
                               and runtime.features.fp64)


def upload_posed(runtime: Runtime, layouts: Layouts, rests: PerRest[RestScene], rest: SceneGeometry,
                 poses: PoseTable) -> DeviceScene:
    """The DeviceScene of ``rest`` posed by ``poses`` on the device: the records that
    ``scene.upload`` of the host's posed geometry would hold, bit for bit, on ``rest``'s
    layout (from ``layouts``; the rest scene from ``rests``).

    Raises:
        NotImplementedError: the device has no cl_khr_fp64 (no device posing).
        IndexRangeError: the TREE has more nodes than int32 indices reach.
        ValueError: the pose table does not fit the rest scene (``PoseTable.check_members``).
    """
    if not runtime.features.fp64:
        raise NotImplementedError(f"opencl: no device posing on {runtime.named.name} (no "
                                  "cl_khr_fp64); upload the host's posed geometry instead")
    check_int32("the TREE size", rest.tree.size)
    poses.check_members(rest.faces.count, rest.lights.count)
    layout = layouts.take(layout_key(rest), lambda: upload_layout(runtime, rest))
    scene_rest = rests.take(rest, poses.layout(), lambda: RestScene(runtime, rest, poses))
    scene_rest.send(poses)
    faces, lights = rest.faces.count, rest.lights.count
    records = PosedRecords(
        faces=runtime.empty(faces * patch.FACE_ROWS * 4, np.float32),
        faces64=(runtime.empty(faces * patch.FACE64_ROWS * 4, np.float64)
                 if runtime.bin_search_double else None),
        materials=runtime.empty(faces * MATERIAL_ROWS * 4, np.float32),
        lights=runtime.empty(lights * LIGHT_ROWS * 4, np.float32))
    scene_rest.pose(records)
    return DeviceScene(
        geometry=rest, faces=records.faces, tree_offset=layout.tree_offset,
        face_levels=layout.face_levels, node_ids=layout.node_ids,
        cosine_weight=layout.cosine_weight, materials=records.materials,
        lights=records.lights,
        faces64=(records.faces64 if records.faces64 is not None
                 else runtime.full(1, np.float32, 0.0)))
