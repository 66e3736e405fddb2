"""The scene upload: faces, lights, materials, the TREE offsets and the bin table as views of one
device buffer, refilled in place frame after frame with one copy.

A dynamic scene uploads every frame. Each upload takes an ``UploadSlot`` of its layout (device,
face and light counts, TREE offsets, front bins) from the backend's ``UploadPool``: a device
buffer holding every scene array at a fixed place, and a host buffer of the same layout. The
values are written into the host buffer's NumPy views (the face and light records in place, by
field), and one copy moves the part that a pose can change (faces, lights, albedo, emission)
to the device; the layout's own part (offsets, bin table, each face's deepest level) is written
once, when the slot is made. On the CPU the host buffer is the device buffer, and nothing is
copied. A slot comes back to the pool only when the ``WarpScene`` that held it is freed, so
the arrays of a live scene are never overwritten; the frames of a moving scene then refill the
same device memory, and the graphs captured on one frame's arrays replay on the next.
"""

from __future__ import annotations

import functools
import weakref

import numpy as np
import warp as wp

from backends.warp.kernels.light import AreaLight
from backends.warp.patch import METHOD_AR, METHOD_IV, Face, SceneData
from backends.warp.scene import INT32_LIMIT, WarpScene
from framework.toolkit import SceneGeometry, frame_graph

#: Bytes between the starts of the views: the alignment of any dtype they hold.
ALIGN = 256
FACE_VECTORS = ("origin", "u", "v", "normal", "tangent", "bitangent")
LIGHT_FIELDS = ("origin", "u", "v", "normal", "area", "radiance")
#: The roles written on every upload (what a pose or the materials change), at the buffer's start.
POSED = ("faces", "lights", "albedo", "emission")


@functools.cache
def record_dtype(struct) -> np.dtype:
    """The NumPy dtype of the records of a Warp struct (``Face``, ``AreaLight``), built once."""
    return np.dtype(struct.numpy_dtype())


def layout_key(geometry: SceneGeometry, device: str) -> tuple:
    """What a slot's views depend on: device, F, the number of lights, TREE offsets, bin table."""
    return (str(device), geometry.faces.count, geometry.lights.count,
            geometry.tree.offset.tobytes(), geometry.bins.cosine_weight.tobytes())


def _roles(geometry: SceneGeometry) -> tuple[tuple[str, object, np.dtype, tuple[int, ...]], ...]:
    """(role, Warp dtype, host dtype, host shape) of each view, the POSED roles first."""
    faces, lights = geometry.faces.count, geometry.lights.count
    return (("faces", Face, record_dtype(Face), (faces,)),
            ("lights", AreaLight, record_dtype(AreaLight), (lights,)),
            ("albedo", wp.vec3, np.dtype(np.float32), (faces, 3)),
            ("emission", wp.vec3, np.dtype(np.float32), (faces, 3)),
            ("offset", wp.int32, np.dtype(np.int32), (faces + 1,)),
            ("cosine_weight", wp.float32, np.dtype(np.float32), (geometry.config.front_bins,)))


def _aligned(nbytes: int) -> int:
    return -(-nbytes // ALIGN) * ALIGN


class UploadSlot:
    """One scene's device arrays as views of one device buffer, and the host buffer their values
    are written into.

    Attributes:
        key: the layout it serves (``layout_key``).
        buffer: (nbytes,) uint8 on the device.
        staging: (nbytes,) uint8 on the host (pageable): ``buffer`` itself on the CPU.
        arrays: role -> view of ``buffer`` on the device: ``faces`` (F,) Face, ``lights`` (L,)
            AreaLight, ``albedo`` and ``emission`` (F,) vec3, ``offset`` (F + 1,) int32,
            ``cosine_weight`` (n/2,) float32.
        host: role -> NumPy view of ``staging`` (records, (F, 3) float32, (F + 1,) int32, ...).
        posed: bytes at the start of both buffers that every upload writes (the POSED roles).
        data: the kernels' SceneData on the views; its scalars are set by every upload.
    """

    def __init__(self, geometry: SceneGeometry, device: str):
        self.key = layout_key(geometry, device)
        self.device = device
        roles = _roles(geometry)
        starts, end = {}, 0
        for role, _, host_dtype, shape in roles:
            starts[role] = end
            end += _aligned(int(np.prod(shape)) * host_dtype.itemsize)
            if role == POSED[-1]:
                self.posed = end
        self.buffer = wp.zeros(end, dtype=wp.uint8, device=device)
        on_host = not wp.get_device(device).is_cuda
        self.staging = self.buffer if on_host else wp.zeros(end, dtype=wp.uint8, device="cpu")
        raw = self.staging.numpy()
        self.arrays, self.host = {}, {}
        for role, dtype, host_dtype, shape in roles:
            start = starts[role]
            self.host[role] = raw[start:start + int(np.prod(shape)) * host_dtype.itemsize].view(
                host_dtype).reshape(shape)
            self.arrays[role] = wp.array(ptr=self.buffer.ptr + start, dtype=dtype,
                                         shape=(shape[0],), device=device)
        self._write_layout(geometry)
        self.data = self._scene_data()

    def _write_layout(self, geometry: SceneGeometry) -> None:
        """Writes what depends on the layout only, each face's deepest level included (in
        the face records), and copies the whole buffer to the device: a slot that device
        posing fills (``scene_pose``) is never filled from the host, and its kernels keep
        the levels they find in the records."""
        self.host["offset"][:] = geometry.tree.offset
        self.host["cosine_weight"][:] = geometry.bins.cosine_weight
        self.host["faces"]["levels"] = geometry.tree.levels
        if self.staging is not self.buffer:
            wp.copy(self.buffer, self.staging)

    def _scene_data(self) -> SceneData:
        data = SceneData()
        data.faces = self.arrays["faces"]
        data.offset = self.arrays["offset"]
        data.cosine_weight = self.arrays["cosine_weight"]
        data.num_faces = self.arrays["faces"].shape[0]
        return data

    def fill(self, geometry: SceneGeometry) -> None:
        """Writes ``geometry``'s faces, lights and materials and the configuration's scalars;
        one host-to-device copy of ``posed`` bytes where the buffers differ."""
        faces, records = geometry.faces, self.host["faces"]
        for name in FACE_VECTORS:
            vectors = getattr(faces, name)
            records[name] = vectors
            records[name + "64"] = vectors
        for name in ("area", "box_min", "box_max"):
            records[name] = getattr(faces, name)
        lights = self.host["lights"]
        for name in LIGHT_FIELDS:
            lights[name] = getattr(geometry.lights, name)
        self.host["albedo"][:] = faces.albedo
        self.host["emission"][:] = faces.emission
        if self.staging is not self.buffer:
            wp.copy(self.buffer, self.staging, count=self.posed)
        self.fill_settings(geometry)

    def fill_settings(self, geometry: SceneGeometry) -> None:
        """Sets the configuration's scalars of the kernels' SceneData."""
        data = self.data
        data.omega_bin = float(geometry.bins.omega_bin)
        data.k = geometry.bins.k
        data.half = geometry.config.front_bins
        data.method = METHOD_AR if geometry.config.method == "ar" else METHOD_IV


class UploadPool:
    """Slots of uploaded scenes that are gone, by layout, for the next upload of that layout to
    refill. A slot comes back only when the WarpScene that held it has been freed, so no live
    scene's arrays are ever overwritten. At most ``SPARE`` slots are kept per layout."""

    SPARE = 2

    def __init__(self):
        self.spare: dict[tuple, list[UploadSlot]] = {}

    def take(self, geometry: SceneGeometry, device: str) -> UploadSlot:
        """A free slot of ``geometry``'s layout on ``device``: a spare one, else a new one."""
        spares = self.spare.get(layout_key(geometry, device))
        if spares:
            return spares.pop()
        frame_graph.creating("a new upload slot")
        return UploadSlot(geometry, device)

    def give_back(self, slot: UploadSlot) -> None:
        """The slot of a freed scene (called by its finalizer)."""
        spares = self.spare.setdefault(slot.key, [])
        if len(spares) < self.SPARE:
            spares.append(slot)


def check_indices(geometry: SceneGeometry) -> None:
    """Raises ValueError where the TREE or the bins of the compact tree do not fit int32."""
    tree_size, half = geometry.tree.size, geometry.config.front_bins
    if tree_size * half > INT32_LIMIT:
        raise ValueError(f"TREE of {tree_size} nodes x {half} front bins = {tree_size * half} "
                         f"bins exceeds the int32 indices of the warp backend ({INT32_LIMIT})")


def upload(geometry: SceneGeometry, device: str, pool: UploadPool | None = None) -> WarpScene:
    """Uploads faces, lights, materials, the TREE layout and the bin table to ``device``
    (float32 / int32, and the faces' float64 frames) into a slot of ``pool``, which gets it
    back when the scene is freed.

    Raises:
        ValueError: the TREE or the bins of the compact tree do not fit int32 indices.
    """
    check_indices(geometry)
    pool = pool or UploadPool()
    slot = pool.take(geometry, device)
    slot.fill(geometry)
    arrays = slot.arrays
    scene = WarpScene(geometry=geometry, data=slot.data, device=device,
                      tree_size=geometry.tree.size,
                      albedo=arrays["albedo"], emission=arrays["emission"],
                      lights=arrays["lights"])
    weakref.finalize(scene, pool.give_back, slot)
    return scene
