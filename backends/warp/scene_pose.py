"""Device posing (``Backend.upload_posed``): a frame of a moving scene uploaded as its groups'
poses, the face and light records computed on the device (``kernels.pose``).

The host's frame (``framework.dynamic.frames.pose``: the posed scene and every table of its
geometry, about a millisecond of Python) and the upload of its records become one copy of the
poses (15 float64 a group, from pinned memory on CUDA) and two launches. The rest scene's
float64 corners and edges, materials and light radiance, and the group of every face and light,
are copied to the device once per rest geometry and pose table layout (``RestScene``). The
records are written into an ``UploadSlot`` of the rest layout, so a posed scene is a WarpScene
like any other: the same arrays, graphs and plans serve both.
"""

from __future__ import annotations

import weakref

import numpy as np
import warp as wp

from backends.warp.device_graphs import arrays_key
from backends.warp.kernels import pose as kp
from backends.warp.scene import WarpScene
from backends.warp.scene_upload import UploadPool, UploadSlot, check_indices
from framework.toolkit import POSE_STRIDE, PerRest, PoseTable, SceneGeometry, frame_graph


class RestScene:
    """The rest scene's float64 origins and edges, materials, radiance and group members on
    one device, and the poses' arrays (device, and pinned host staging on CUDA), G groups.

    Args:
        rest: the rest scene's geometry.
        poses: a pose table of the animation (its members and group count are kept).
        device: Warp device name.
    """

    def __init__(self, rest: SceneGeometry, poses: PoseTable, device: str):
        self.device = device
        faces, lights = rest.faces, rest.lights

        def put(array: np.ndarray, dtype) -> wp.array:
            return wp.array(np.ascontiguousarray(array), dtype=dtype, device=device)
        self.faces = [put(getattr(faces, n), wp.vec3d) for n in ("origin", "u", "v")]
        self.materials = [put(faces.albedo.astype(np.float32), wp.vec3),
                          put(faces.emission.astype(np.float32), wp.vec3)]
        self.lights = [put(getattr(lights, n), wp.vec3d) for n in ("origin", "u", "v")]
        self.radiance = put(lights.radiance.astype(np.float32), wp.vec3)
        self.face_group = put(poses.face_group, wp.int32)
        self.light_group = put(poses.light_group, wp.int32)
        groups = max(poses.rotation.shape[0], 1)
        self.poses = wp.zeros(groups * POSE_STRIDE, dtype=wp.float64, device=device)
        on_cuda = wp.get_device(device).is_cuda
        self.host = (wp.zeros(groups * POSE_STRIDE, dtype=wp.float64, device="cpu", pinned=True)
                     if on_cuda else self.poses)
        self.copied = wp.Event(device) if on_cuda else None

    def send(self, poses: PoseTable) -> None:
        """Writes ``poses`` (its G groups) into the device's pose arrays: one copy from pinned
        memory on CUDA, which the host does not wait for (it waits, before writing the staging
        again, for the copy before)."""
        if poses.rotation.shape[0] == 0:
            return
        frame_graph.note(("poses", *arrays_key(self.poses, self.host)), self)
        if frame_graph.inlined():  # a frame graph copies the staging that each replay writes
            frame_graph.host_input(self.write)
            wp.copy(self.poses, self.host)
            return
        self.write(poses)
        if self.copied is not None:
            wp.copy(self.poses, self.host)
            wp.record_event(self.copied)

    def write(self, poses: PoseTable) -> None:
        """``poses``' rows into the host staging (the device's pose array on the CPU), once
        the copy of the staging before has run."""
        if self.copied is not None:
            wp.synchronize_event(self.copied)
        poses.rows(self.host.numpy())

    def pose(self, slot: UploadSlot) -> None:
        """Launches the posing of every face and light into ``slot``'s records."""
        arrays = slot.arrays
        wp.launch(kp.pose_faces_kernel, dim=arrays["faces"].shape[0], device=self.device,
                  inputs=[*self.faces, *self.materials, self.face_group, self.poses,
                          arrays["faces"], arrays["albedo"], arrays["emission"]])
        wp.launch(kp.pose_lights_kernel, dim=arrays["lights"].shape[0], device=self.device,
                  inputs=[*self.lights, self.radiance, self.light_group, self.poses,
                          arrays["lights"]])


def upload_posed(device: str, pool: UploadPool, rests: PerRest[RestScene], rest: SceneGeometry,
                 poses: PoseTable) -> WarpScene:
    """The WarpScene of ``rest`` posed by ``poses`` on the device, in a slot of ``pool``: the
    records ``upload`` of the host's posed geometry would hold, bit for bit.

    Raises:
        ValueError: the TREE does not fit int32 indices, or the pose table does not fit the
            rest scene (``PoseTable.check_members``).
    """
    check_indices(rest)
    poses.check_members(rest.faces.count, rest.lights.count)
    slot = pool.take(rest, device)
    slot.fill_settings(rest)
    scene_rest = rests.take(rest, poses.layout(), lambda: RestScene(rest, poses, device))
    scene_rest.send(poses)
    scene_rest.pose(slot)
    scene = WarpScene(geometry=rest, data=slot.data, device=device, tree_size=rest.tree.size,
                      albedo=slot.arrays["albedo"], emission=slot.arrays["emission"],
                      lights=slot.arrays["lights"])
    weakref.finalize(scene, pool.give_back, slot)
    return scene
