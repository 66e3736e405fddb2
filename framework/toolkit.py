"""Everything a backend may import from the framework, in one public module.

A backend (first-party or a plugin) imports from ``framework`` (the facade) or from here, and
from nowhere else in the framework: ``tests/test_architecture.py`` refuses any other import, so
what is listed here is the whole contract, documented in ``docs/writing-a-backend.md``.

The groups:

- **The contract**: ``Backend`` and its records (``Capabilities``, ``DeviceInfo``,
  ``RenderOptions``, ``ScanResult``, ``StageGroup``), ``delegate_stages``, the clocks, the
  errors a backend raises (``BackendUnavailableError`` where its library or device cannot
  work, ``DeviceUnusableError`` where a present device fails its probe, with ``first_line``
  of the cause, ``ConfigError`` for a bad value), the host records the ``*_to_host`` stages
  return.
- **The data model**: ``SceneGeometry`` and what it holds (``FaceArrays``, ``PerfectTree``,
  ``level_start``, ``EPS_RELATIVE_TO_DIAGONAL``), ``Camera``, the TREE index (``decode``,
  ``level_of``), the kinds of a recoded link (``RADIANCE``, ``ANTIRADIANCE``).
- **Shared definitions a backend must match bit for bit**: the light samples of the direct
  light (``light_samples``, on a ``SAMPLES_PER_SIDE`` grid), the camera rays and the
  ray-parallelogram hit of rendering
  (``camera_rays``, ``ray_parallelogram``, ``first_hits``, ``deepest_patches``, ``RAY_CHUNK``,
  ``GAMMA``; ``pixels_into`` writes displayed pixels into the frames' own array where
  ``Backend.issue_display`` is given one), the posing table of a moving scene (``PoseTable``,
  ``POSE_STRIDE``).
- **Fast paths**: the capacity plans (``PlannedRefinement``, ``PlannedLinkCreation``,
  ``CapacityPlan``, ``ReplayStatus``, ``STATUS_WORDS``, ``GROWTH``), the fused schedules and
  their lowering (``Lowering``, ``Schedule``, ``Step``, ``refinement_build``,
  ``link_creation_build``; the fused bounce's ``BOUNCE_STEPS``, ``BounceLowering`` and
  ``run_bounce``), device-graph capture (``collector_paused``, ``SecondUse``), a
  moving scene's frame graph (``frame_graph``, ``FrameGraphs``), the caches of pooled device
  objects (``Recent``, ``PerRest``, ``Room``) and the environment switches between two forms
  of a kernel (``Switch``), the root round's pair index (``root_pairs``, ``root_faces``:
  pair p is sender face p // (F - 1), receiver face p % (F - 1), plus one from the sender on;
  ``num_root_pairs``, F (F - 1)).
"""

from framework.core.delegate import delegate_stages
from framework.core.errors import (BackendUnavailableError, ConfigError, DeviceUnusableError,
                                   LinkbenchError)
from framework.core.probe import first_line
from framework.core.geometry import (EPS_RELATIVE_TO_DIAGONAL, FaceArrays, PerfectTree,
                                     SAMPLES_PER_SIDE, SceneGeometry, level_start,
                                     light_samples)
from framework.core.image import (GAMMA, RAY_CHUNK, camera_rays, deepest_patches, first_hits,
                                  pixels_into, ray_parallelogram)
from framework.core.outputs import (ANTIRADIANCE, RADIANCE, CompactTree, LightField, LinkCounts,
                                    LinkSet, RecodedLinks)
from framework.core.poses import POSE_STRIDE, PoseTable
from framework.core.scene import Camera
from framework.core.stages import (Backend, Capabilities, DeviceInfo, RenderOptions, ScanResult,
                                   Stage, StageGroup)
from framework.core.switches import Switch
from framework.core.timing import Clock, HostClock
from framework.core.treeindex import decode, level_of
from framework.flow import frame_graph
from framework.flow.capacity import (GROWTH, STATUS_WORDS, CapacityPlan, PlannedLinkCreation,
                                     PlannedRefinement, ReplayStatus)
from framework.flow.capture import SecondUse, collector_paused
from framework.flow.frame_graph import FrameGraphs
from framework.flow.lru_cache import PerRest, Recent
from framework.flow.pool_capacity import Room
from framework.flow.roots import num_root_pairs, root_faces, root_pairs
from framework.flow.light_storage import StorageStages
from framework.flow.sparse_layout import (LOSER, SparseLayout, dense_incident, find_keys,
                                          sparse_layout)
from framework.flow.schedule import (BOUNCE_STEPS, BounceLowering, Lowering, Schedule, Step,
                                     link_creation_build, refinement_build, run_bounce)

__all__ = [
    # the contract
    "Backend", "Capabilities", "DeviceInfo", "RenderOptions", "ScanResult", "Stage", "StageGroup",
    "delegate_stages", "Clock", "HostClock", "BackendUnavailableError", "ConfigError",
    "DeviceUnusableError", "first_line", "LinkbenchError", "CompactTree", "LightField",
    "LinkCounts", "LinkSet", "RecodedLinks",
    # the data model
    "SceneGeometry", "FaceArrays", "PerfectTree", "level_start", "EPS_RELATIVE_TO_DIAGONAL",
    "Camera", "decode", "level_of", "RADIANCE", "ANTIRADIANCE",
    # shared definitions
    "light_samples", "SAMPLES_PER_SIDE", "camera_rays", "ray_parallelogram", "first_hits",
    "deepest_patches", "RAY_CHUNK", "GAMMA", "pixels_into", "PoseTable", "POSE_STRIDE",
    # fast paths
    "PlannedRefinement", "PlannedLinkCreation", "CapacityPlan", "ReplayStatus", "STATUS_WORDS",
    "GROWTH", "Lowering", "Schedule", "Step", "refinement_build", "link_creation_build",
    "BOUNCE_STEPS", "BounceLowering", "run_bounce",
    # the sparse light storage
    "StorageStages", "SparseLayout", "sparse_layout", "find_keys", "LOSER", "dense_incident",
    "collector_paused", "SecondUse", "frame_graph", "FrameGraphs", "Recent", "PerRest", "Room",
    "Switch", "num_root_pairs", "root_faces", "root_pairs",
]
