"""Device posing (``Backend.upload_posed``): a frame of a moving scene uploaded as its groups'
poses, every posed table computed on the device.

The host's frame (``framework.dynamic.frames.pose``: the posed scene and every table of its
geometry, about 1.3 ms of Python a frame of the dynamic box) and the packing of its tables
become one copy of the poses (15 float64 a group) and the posing below. The rest scene's float64
corners and edges, materials, radiance and the group of every face and light are copied to the
device once per rest geometry and pose-table layout (``RestScene``).

Every posed table is the host's bit for bit: each value is the host's float64 operation in the
host's order (``framework.dynamic.rigid``, ``framework.core.geometry``, ``scene_upload``), as
separate elementwise tensor operations (no operation fuses a multiply and an add), rounded once
to its table's dtype; ``tests/test_device_posing.py`` compares the posed buffers byte for byte.
On CUDA the posing and the tables derived from it (``scene_upload.derive``) replay from one CUDA
graph per posed buffer, so a frame's upload is the copy of its poses and one graph launch.
"""

from __future__ import annotations

import functools
import itertools
from types import SimpleNamespace

import numpy as np
import torch

from backends.torch import device_graphs, kernels
from backends.torch.device_graphs import Graphs
from backends.torch.patch import dot
from backends.torch.scene import GEOMETRY, INDEX, TorchScene
from backends.torch.scene_upload import Uploads, derive, face_entries
from framework.toolkit import SAMPLES_PER_SIDE, POSE_STRIDE, PerRest, PoseTable, SceneGeometry


_SERIAL = itertools.count()


class RestScene:
    """The rest scene on one device, as float64 tensors, and the poses' device array.

    Args:
        rest: the rest scene's geometry.
        poses: a pose table of the animation (its members and group count are kept).
        device: the torch device.

    Attributes:
        faces, lights: (origin, u, v), each (F, 3) / (L, 3) GEOMETRY at rest.
        albedo, emission, radiance: (F, 3), (F, 3), (L, 3) GEOMETRY.
        face_group, light_group: (F,), (L,) int64 group of each item, -1 at rest.
        poses: (max(G, 1) * POSE_STRIDE,) GEOMETRY, the rows of ``PoseTable.rows``.
        serial: this rest scene's number among those made (a graph reading its tensors is
            keyed by it, never by an address a freed rest scene may hand on).
    """

    def __init__(self, rest: SceneGeometry, poses: PoseTable, device: torch.device):
        self.device, self.serial = device, next(_SERIAL)
        faces, lights = rest.faces, rest.lights

        def put(array: np.ndarray, dtype: torch.dtype = GEOMETRY) -> torch.Tensor:
            return torch.tensor(np.ascontiguousarray(array), dtype=dtype, device=device)
        self.faces = tuple(put(getattr(faces, n)) for n in ("origin", "u", "v"))
        self.albedo, self.emission = put(faces.albedo), put(faces.emission)
        self.lights = tuple(put(getattr(lights, n).reshape(-1, 3)) for n in ("origin", "u", "v"))
        self.radiance = put(lights.radiance.reshape(-1, 3))
        self.face_group = put(poses.face_group, INDEX)
        self.light_group = put(poses.light_group, INDEX)
        self.groups = int(poses.rotation.shape[0])
        self.poses = torch.zeros(max(self.groups, 1) * POSE_STRIDE, dtype=GEOMETRY, device=device)

    def send(self, poses: PoseTable) -> None:
        """Writes ``poses``' rows into ``self.poses``: on CUDA from pinned staging, in a copy
        the host does not wait for (torch's pinned allocator hands the staging out again only
        once the copy has run)."""
        if self.groups == 0:
            return
        if self.device.type != "cuda":
            poses.rows(self.poses.numpy())
            return
        staging = torch.empty(self.poses.shape, dtype=GEOMETRY, pin_memory=True)
        poses.rows(staging.numpy())
        self.poses.copy_(staging, non_blocking=True)


def rotate(rotation: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``R x`` per row, as ``rigid.rotate``: ``(R[:, 0] x0 + R[:, 1] x1) + R[:, 2] x2``.
    ``rotation`` (N, 3, 3), ``x`` (N, 3), GEOMETRY."""
    return ((rotation[:, :, 0] * x[:, 0:1] + rotation[:, :, 1] * x[:, 1:2])
            + rotation[:, :, 2] * x[:, 2:3])


def posed_items(items: tuple[torch.Tensor, ...], group: torch.Tensor, poses: torch.Tensor,
                groups: int) -> tuple[torch.Tensor, ...]:
    """(origin, u, v) of every face or light (``items``: the rest ones, (N, 3) GEOMETRY) in its
    group's pose (``group`` (N,) int64, -1 at rest): ``(pivot + translation) + R (o - pivot)``
    and ``R u``, ``R v`` (``rigid.Pose.point``, ``Pose.vector``)."""
    origin, u, v = items
    if groups == 0 or origin.shape[0] == 0:
        return origin, u, v
    rows = poses.view(-1, POSE_STRIDE)[group.clamp(min=0)]
    rotation, pivot, shift = rows[:, :9].reshape(-1, 3, 3), rows[:, 9:12], rows[:, 12:]
    moving = (group >= 0).unsqueeze(1)
    point = (pivot + shift) + rotate(rotation, origin - pivot)
    return (torch.where(moving, point, origin), torch.where(moving, rotate(rotation, u), u),
            torch.where(moving, rotate(rotation, v), v))


def cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``np.cross`` of (N, 3) rows, in its order (``a1 b2 - a2 b1``, ...)."""
    return torch.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                        a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                        a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], dim=1)


def norm(x: torch.Tensor) -> torch.Tensor:
    """``np.linalg.norm(x, axis=1)`` of (N, 3) rows: ``sqrt((x0^2 + x1^2) + x2^2)``."""
    return torch.sqrt(dot(x, x))


def fold(corners: list[torch.Tensor], smaller: bool) -> torch.Tensor:
    """``np.stack(corners).min(axis=0)`` (``smaller``) or ``.max``: each step keeps the
    running value where strictly smaller (larger), else the next corner."""
    value = corners[0]
    for corner in corners[1:]:
        keep = value < corner if smaller else value > corner
        value = torch.where(keep, value, corner)
    return value


def face_tables(origin: torch.Tensor, u: torch.Tensor, v: torch.Tensor,
                rest: RestScene) -> dict[str, torch.Tensor]:
    """The posed faces' float64 tables as ``geometry.face_arrays`` builds them, named and with
    the plane as the host upload has them (``scene_upload.face_entries``)."""
    c = cross(u, v)
    area = norm(c)
    normal = c / area.unsqueeze(1)
    tangent = u / norm(u).unsqueeze(1)
    bitangent = cross(normal, tangent)
    corners = [origin, origin + u, origin + v, (origin + u) + v]
    return face_entries(SimpleNamespace(
        origin=origin, u=u, v=v, normal=normal, tangent=tangent, bitangent=bitangent, area=area,
        albedo=rest.albedo, emission=rest.emission, box_min=fold(corners, True),
        box_max=fold(corners, False)))


def light_tables(faces: tuple[torch.Tensor, ...], lights: tuple[torch.Tensor, ...],
                 rest: RestScene) -> dict[str, torch.Tensor]:
    """LightTable's posed tables (``posed_arrays``' ``lights.*``): the samples of
    ``geometry.light_samples``, the faces' planes of ``light_direct.plane_arrays`` and the
    targets of ``render.target_arrays``, float64."""
    origin, u, v = lights
    c = cross(u, v)
    area = norm(c)
    normal = c / torch.where(area > 0, area, torch.ones_like(area)).unsqueeze(1)
    centre = (torch.arange(SAMPLES_PER_SIDE, dtype=GEOMETRY, device=origin.device) + 0.5) \
        / SAMPLES_PER_SIDE
    a = centre.repeat_interleave(SAMPLES_PER_SIDE).view(1, -1, 1)
    b = centre.repeat(SAMPLES_PER_SIDE).view(1, -1, 1)
    point = ((origin.unsqueeze(1) + a * u.unsqueeze(1)) + b * v.unsqueeze(1)).reshape(-1, 3)
    per_light = SAMPLES_PER_SIDE ** 2
    face_origin, face_u, face_v = faces
    face_normal = cross(face_u, face_v)
    norm2 = dot(face_normal, face_normal).unsqueeze(1)
    columns = torch.cat([face_normal, cross(face_v, face_normal) / norm2,
                         cross(face_normal, face_u) / norm2])
    return {"lights.sample_point": point,
            "lights.sample_normal": normal.repeat_interleave(per_light, dim=0),
            "lights.sample_radiance": rest.radiance.repeat_interleave(per_light, dim=0),
            "lights.sample_area": (area / per_light).repeat_interleave(per_light),
            "lights.sample_point64": point, "lights.face_planes": columns,
            "lights.face_offsets": dot(face_origin.repeat(3, 1), columns),
            "lights.target_origin": torch.cat([face_origin, origin]),
            "lights.target_u": torch.cat([face_u, u]), "lights.target_v": torch.cat([face_v, v]),
            "lights.light_radiance": rest.radiance}


def pose_into(scene: TorchScene, rest: RestScene) -> None:
    """Poses ``rest`` by its pose array into ``scene``'s posed tables (the host's part of
    ``Layout.posed``, each rounded once to its dtype): by ``kernels.pose``' two kernels where
    ``kernels.enabled``, else by the tensor operations here; then derives the rest
    (``scene_upload.derive``)."""
    views = scene.layout.posed.views(scene.posed)
    if kernels.enabled(scene.device):
        pose_by_kernel(views, rest)
    else:
        faces = posed_items(rest.faces, rest.face_group, rest.poses, rest.groups)
        lights = posed_items(rest.lights, rest.light_group, rest.poses, rest.groups)
        tables = {**face_tables(*faces, rest), **light_tables(faces, lights, rest)}
        for name, value in tables.items():
            views[name].copy_(value.view(views[name].shape))
    derive(scene.layout, views)


def pose_by_kernel(views: dict[str, torch.Tensor], rest: RestScene) -> None:
    """``pose_into``'s posed tables into ``views`` (``Layout.posed``'s, by name) in one launch
    of ``kernels.pose``' ``pose_faces_kernel`` and one of ``pose_lights_kernel`` (compiled on
    CUDA, interpreted on CPU tensors)."""
    from backends.torch.kernels.pose import pose_faces_kernel, pose_lights_kernel

    faces = [f"faces.{name}" for name in ("origin", "u", "v", "normal", "tangent", "bitangent",
                                          "plane", "albedo", "emission", "box_min", "box_max",
                                          "normal64", "tangent64", "bitangent64")]
    frame = [f"frame.{name}" for name in ("origin", "u", "v", "area")]
    targets = [views[f"lights.target_{name}"] for name in ("origin", "u", "v")]
    count = rest.faces[0].shape[0]
    kernels.launch(pose_faces_kernel, count, *rest.faces, rest.albedo, rest.emission,
                   rest.face_group, rest.poses, count, *(views[n] for n in faces + frame),
                   views["lights.face_planes"], views["lights.face_offsets"], *targets)
    samples = [views[f"lights.{name}"] for name in ("sample_point", "sample_point64",
                                                    "sample_normal", "sample_radiance",
                                                    "sample_area", "light_radiance")]
    kernels.launch(pose_lights_kernel, rest.lights[0].shape[0], *rest.lights, rest.radiance,
                   rest.light_group, rest.poses, rest.lights[0].shape[0], count, *samples,
                   *targets, SIDE=SAMPLES_PER_SIDE)


class Posing:
    """Per backend: the rest scene on the device (``PerRest``) and, on CUDA, the posing's
    graphs (``device_graphs.Graphs``, keyed by the posed buffer and the rest scene)."""

    def __init__(self):
        self.rests: PerRest[RestScene] = PerRest()
        self.graphs = Graphs()

    def upload_posed(self, uploads: Uploads, device: torch.device, rest: SceneGeometry,
                     poses: PoseTable) -> TorchScene:
        """The TorchScene of ``rest`` posed by ``poses`` on ``device``, its posed tables in a
        buffer of ``uploads``: those ``upload`` of the host's posed geometry writes, bit for bit.

        Raises:
            ValueError: the pose table does not fit the rest scene (``PoseTable.check_members``).
        """
        poses.check_members(rest.faces.count, rest.lights.count)
        scene = uploads.take(rest, device)
        scene_rest = self.rests.take(rest, poses.layout(), lambda: RestScene(rest, poses, device))
        scene_rest.send(poses)
        run = functools.partial(pose_into, scene, scene_rest)
        if not device_graphs.captures_on(device):
            run()
        else:
            self.graphs.run(("pose", scene.posed.data_ptr(), scene_rest.serial), device, run)
        return scene
