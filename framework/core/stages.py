"""The stage contract every backend implements, on its own arrays.

The framework owns the flow (``framework.flow.pipeline``): the breadth-first refinement loop, the order
of the stages, and their timing. A backend fills in the stages below; each returns opaque
backend-native objects (NumPy arrays, Warp arrays, torch tensors, OpenCL buffers) that are only
ever passed back to the same backend. Host results come from the ``*_to_host`` methods.

Naming follows the paper: sender s, receiver r, patch, link, bin, oracle, push/pull.
"""

from __future__ import annotations

import abc
import contextlib
import enum
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar

import numpy as np

from framework.core.geometry import SceneGeometry
from framework.core.image import pixels_into, tone_map
from framework.core.outputs import CompactTree, LightField, LinkCounts, LinkSet, RecodedLinks
from framework.core.poses import PoseTable
from framework.core.scene import Camera
from framework.core.timing import Clock, HostClock


class Stage(str, enum.Enum):
    """Stage names, as in Table 2 and ALGORITHM.md; the timing rows of results use them."""

    UPLOAD = "upload"
    BUILD = "build"
    ORACLE = "oracle"
    SCAN = "scan"
    REFINE = "refine"
    MARK = "mark_used_patches"
    TOPOLOGY = "compute_topology"
    PUSH_DOWN = "push_down"
    BIN_SEARCH = "bin_search"
    RECODE = "recode_links"
    WRITE_MINIMUM = "write_minimum"
    MARK_LONGER = "mark_longer_links"
    COMPACT = "compact_links"
    DIRECT_LIGHT = "direct_light"
    INIT_LIGHT = "init_light"
    GATHER = "gather"
    PUSH = "push"
    LOCAL = "local"
    PULL = "pull"
    RENDER = "render"

    def __str__(self) -> str:
        return self.value


class StageGroup(str, enum.Enum):
    """Groups of stages a backend may replace by one fused call (``Backend.fused``)."""

    LINK_REFINEMENT = "link_refinement"   # oracle -> scan -> refine, all rounds
    LINK_CREATION = "link_creation"       # refinement, mark, topology, push-down, recode, reduce
    BOUNCE = "bounce"                     # gather -> push -> local -> pull, one bounce

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class DeviceInfo:
    """One device a backend can run on. ``name`` is what users pass (``cpu``, ``cuda:0``,
    ``opencl:pocl``); ``kind`` is ``cpu`` or ``gpu``."""

    name: str
    kind: str
    description: str = ""


def target_label(backend: str, device: str) -> str:
    """The one label of a backend on a device, ``backend:device``: ``warp:cuda:0``,
    ``reference:cpu``, and ``opencl:pocl`` (an OpenCL device's name already starts with its
    backend's)."""
    return device if device.startswith(f"{backend}:") else f"{backend}:{device}"


def key_label(key: str) -> str:
    """The ``target_label`` of a key written ``backend:device`` (``@host`` after it where a
    cluster run names hosts): ``opencl:opencl:pocl`` -> ``opencl:pocl``."""
    backend, _, device = key.partition(":")
    return target_label(backend, device) if device else key


@dataclass(frozen=True)
class Capabilities:
    """What a backend declares; tests and sweeps filter on these, never on names."""

    float64: bool = False
    atomics: bool = True
    fused: frozenset[StageGroup] = field(default_factory=frozenset)
    transport: bool = True
    #: ``upload_posed``: the frames of a moving scene posed on the device.
    device_posing: bool = False
    storages: frozenset[str] = frozenset({"dense"})  # LinkConfig.storage kept; others refused


@dataclass(frozen=True)
class ScanResult:
    """Output of the scan stage: exclusive offsets of the oracle's child counts and of its FINAL
    flags (backend-native), and the two totals, read to the host once per round."""

    offsets: Any
    num_children: int
    num_final: int


@dataclass(frozen=True)
class RenderOptions:
    """What to draw: smoothing of leaf values (the backend's ``render``) and optional patch
    outlines (drawn by the framework from the host CompactTree, ``framework.core.image``; backends
    ignore ``outlines``)."""

    smooth: bool = False
    outlines: bool = False


class Backend(abc.ABC):
    """A backend bound to one device.

    Subclasses set ``name`` and ``capabilities``, implement ``devices`` and every abstract
    stage (``framework.core.delegate.delegate_stages`` writes the stages that only call a module's
    function of the same name). ``capabilities`` may be narrowed per instance where it depends on
    the device (e.g. a fused path only on CUDA); the framework always reads it from the instance.
    Array arguments named ``scene``, ``queue``, ``links``, ``tree``, ``recoded``, ``light`` are
    the backend's own objects, made by its earlier stages.
    """

    name: ClassVar[str]
    capabilities: ClassVar[Capabilities] = Capabilities()
    # Bytes of one bin's light in the backend's layout (12: three float32, 16: a float4). With
    # it the harness models a bounce's traffic (``framework.harness.models.traffic``) where ``bytes_moved``
    # gives none; None: no model.
    light_bin_bytes: ClassVar[int | None] = None

    def __init__(self, device: str):
        self.device = device

    # ----- devices, synchronisation, timing, memory -------------------------------------------
    @classmethod
    @abc.abstractmethod
    def devices(cls) -> list[DeviceInfo]:
        """Devices present on this machine (may be empty)."""

    @classmethod
    def absent_devices(cls) -> list[str]:
        """One short line for each kind of device the backend supports but does not find here
        (``no CUDA device: no NVIDIA driver``), for ``linkbench backends``. Default: none."""
        return []

    @classmethod
    def probe(cls, device: str) -> None:
        """Proves that ``device`` (a name ``devices()`` lists) can work: compiles and runs the
        smallest kernel the backend has on a few elements, and checks what it wrote. A device
        can be present and still unusable (a compiler that does not know the CPU, a broken or
        busy driver). The framework calls it once per process and device
        (``framework.core.probe``), before it lists the device ``ok``, puts it in a sweep or in
        the test matrix; keep it to well under a second. Default: nothing to prove.

        Raises:
            DeviceUnusableError: one line that says why, in the compiler's or driver's words.
        """

    def synchronize(self) -> None:
        """Waits until all work queued on the device is done (no-op for synchronous backends)."""

    def clock(self) -> Clock:
        """How the harness times stages on this device; the default is a host clock that
        synchronises first. GPU backends return device-event clocks."""
        return HostClock(self.synchronize)

    def peak_memory_bytes(self) -> int | None:
        """Peak device memory since the last ``reset_peak_memory``, or None if unknown."""
        return None

    def reset_peak_memory(self) -> None:
        """Starts a new peak-memory window (no-op where unknown)."""

    def memory_in_use_bytes(self) -> int | None:
        """Device memory in use now, counted as ``peak_memory_bytes`` counts it, or None if
        unknown (the harness then reports no link-creation memory of its own)."""
        return None

    def kernel_times(self) -> contextlib.AbstractContextManager[list[tuple[str, float]]]:
        """``with backend.kernel_times() as times:`` fills ``times`` after the block, synchronised:
        one (kernel name, device ms) per kernel launched in it, in order, from the device's own
        profiler (``linkbench profile``). Optional. Default: empty: it cannot time its kernels."""
        return contextlib.nullcontext([])

    def prepare(self, scene: Any) -> None:
        """Compiles or loads the kernels or programs that ``scene`` needs (JIT, program build,
        module load), so that the harness times it apart as ``build``. Default: nothing."""

    def release_caches(self) -> None:
        """Drops what the backend keeps for reuse across calls (fast-path plans, captured
        graphs, pooled light states): the sweep calls it between points, so a point's peak
        memory is its own. Kernels and programs stay built. Default: nothing kept."""

    def bytes_moved(self, group: StageGroup, scene: Any, counts: LinkCounts) -> int | None:
        """Bytes of device memory this backend's kernels read plus write in one run of ``group``.

        Optional, for the roofline ratio of results (for a bounce, ``light_bin_bytes`` lets the
        harness use the framework's model instead): the harness divides it by the measured time
        and by the device's copy bandwidth (``copy_probe``). ``group`` is ``LINK_CREATION`` (all
        of link creation, for a run that produced ``counts`` on ``scene``) or ``BOUNCE`` (one
        bounce on that result). Count what the kernels' access patterns move, not allocations.
        Default: None, the backend cannot say (no roofline figure is reported).
        """
        return None

    def copy_probe(self, nbytes: int) -> Callable[[], None] | None:
        """A function that copies one ``nbytes`` device buffer into another, for the harness to
        measure this device's copy bandwidth with ``clock()`` (2 * nbytes moved per call).
        Optional; allocate both buffers here. Default: None (the harness copies host NumPy
        arrays on ``cpu`` devices and reports no bandwidth on other devices)."""
        return None

    def cache_flusher(self, nbytes: int) -> Callable[[], None] | None:
        """A function that writes ``nbytes`` of this device's memory, so that the next timed
        run starts with a cold last-level cache (``measure.cache: cold``; the harness calls it
        before every repetition, outside the timed region, then ``synchronize()``).

        Allocate the buffer here, not in the returned function, and where the backend can,
        outside the memory that ``peak_memory_bytes`` counts. Default: on a device of kind
        ``cpu``, a write of a host NumPy buffer; elsewhere None (the device's cache cannot be
        flushed by the harness, and its rows say ``warm``).
        """
        kinds = {info.name: info.kind for info in type(self).devices()}
        if kinds.get(self.device) != "cpu":
            return None
        buffer = np.empty(nbytes, dtype=np.uint8)
        return lambda: buffer.fill(1)

    def fused(self, group: StageGroup) -> Callable[..., Any] | None:
        """A fused fast path for ``group``, or None. LINK_REFINEMENT is called as
        ``f(scene) -> (links, rounds)``; LINK_CREATION as
        ``f(scene) -> (links, tree, recoded, rounds)``; BOUNCE as
        ``f(scene, tree, recoded, light) -> light`` (E_direct stays in the light state).
        Results of a fused path may live in buffers that the next call reuses."""
        return None

    def frame_graphs(self) -> Any:
        """This backend's ``framework.flow.frame_graph.FrameGraphs`` (a moving scene's frames
        posed on the device, each replayed as one graph), or None where it has none (default)."""
        return None

    # ----- link creation (ALGORITHM.md section 4) ---------------------------------------------
    @abc.abstractmethod
    def upload(self, geometry: SceneGeometry) -> Any:
        """Copies the scene's face, light, tree and bin arrays to the device."""

    def upload_posed(self, rest: SceneGeometry, poses: PoseTable) -> Any:
        """The scene ``rest`` with its moving groups in ``poses``, posed on the device: the
        same scene, bit for bit, as ``upload`` of the host's geometry of the posed scene
        (``framework.dynamic.rigid``'s float64 operations in their order, rounded once), on
        ``rest``'s TREE layout. Declared by ``capabilities.device_posing``.

        Raises:
            NotImplementedError: the backend does not declare ``device_posing``.
        """
        raise NotImplementedError(f"{self.name}: no device posing (capabilities.device_posing "
                                  "is False); upload the host's posed geometry instead")

    @abc.abstractmethod
    def initial_links(self, scene: Any) -> Any:
        """The queue of root links: all ordered pairs of distinct faces."""

    def root_links(self, scene: Any, start: int, count: int) -> Any:
        """The queue of the root links of pairs ``start .. start + count - 1`` of the F (F - 1)
        (``framework.flow.roots.root_pairs``), one chunk of the root round. Optional: a backend
        without it runs the root round as one chunk of ``initial_links`` (F^2 memory)."""
        raise NotImplementedError(f"{self.name}: no root_links; use initial_links")

    @abc.abstractmethod
    def oracle(self, scene: Any, queue: Any) -> Any:
        """Per queued link, its decision (CULL, FINAL, split s / r / both) and child count."""

    @abc.abstractmethod
    def scan(self, decisions: Any) -> ScanResult:
        """Exclusive scans of child counts and of FINAL flags, and their totals."""

    @abc.abstractmethod
    def refine(self, scene: Any, queue: Any, decisions: Any, scan: ScanResult,
               links: Any | None) -> tuple[Any, Any]:
        """Writes the children at their offsets (the next queue) and appends FINAL links to
        ``links`` (None in the first round). Returns (next queue, links)."""

    @abc.abstractmethod
    def mark_used_patches(self, scene: Any, links: Any) -> Any:
        """TREE marks: patches named by a final link, closed over ancestors and siblings."""

    @abc.abstractmethod
    def compute_topology(self, scene: Any, marks: Any) -> Any:
        """The compact tree from the marks: compact index, key, level, parent, first child."""

    @abc.abstractmethod
    def push_down(self, scene: Any, tree: Any, links: Any) -> Any:
        """One round of push-down: links whose receiver has children become 4 links."""

    @abc.abstractmethod
    def bin_search(self, scene: Any, links: Any) -> Any:
        """Per final link: receiver front bin fb_r, sender front bin fb_s and kind."""

    @abc.abstractmethod
    def recode_links(self, scene: Any, tree: Any, links: Any, bins: Any) -> Any:
        """Recoded links: src, dst bins, kind, weight (form factor) and dist."""

    @abc.abstractmethod
    def write_minimum(self, scene: Any, tree: Any, recoded: Any) -> Any:
        """IV: per receiver bin, the smallest dist (ties: smallest sender compact index)."""

    @abc.abstractmethod
    def mark_longer_links(self, recoded: Any, minimum: Any) -> Any:
        """IV: per link, whether it is the one kept for its receiver bin."""

    @abc.abstractmethod
    def compact_links(self, recoded: Any, keep: Any) -> Any:
        """IV: the recoded links that are kept."""

    @abc.abstractmethod
    def num_links(self, links: Any) -> int:
        """Length of a link list or recoded link list (host int; may synchronise)."""

    @abc.abstractmethod
    def num_patches(self, tree: Any) -> int:
        """NP of a compact tree (host int)."""

    @abc.abstractmethod
    def links_to_host(self, links: Any) -> LinkSet:
        """Final links as global TREE indices (host)."""

    @abc.abstractmethod
    def tree_to_host(self, tree: Any) -> CompactTree:
        """The compact tree (host)."""

    @abc.abstractmethod
    def recoded_to_host(self, recoded: Any) -> RecodedLinks:
        """Recoded links (host)."""

    # ----- light (ALGORITHM.md sections 5-7) --------------------------------------------------
    @abc.abstractmethod
    def direct_light(self, scene: Any, tree: Any) -> Any:
        """E_direct per compact patch, (NP, 3); zero at inner patches."""

    @abc.abstractmethod
    def init_light(self, scene: Any, tree: Any, direct: Any) -> Any:
        """Start of a frame: Lout at leaves from emission and direct light, pulled to parents;
        Lin = Lin_prev = 0; IV dmin = +inf."""

    @abc.abstractmethod
    def gather(self, scene: Any, recoded: Any, light: Any) -> Any:
        """AR: Lin = sum of w Lout[src] (RADIANCE) and -w Lin_prev[src] (ANTIRADIANCE).
        IV: Lin[dst] = w Lout[src], dmin[dst] = dist."""

    @abc.abstractmethod
    def push(self, scene: Any, tree: Any, light: Any) -> Any:
        """Incident light from parents to children, roots down (IV: minimum-distance rule)."""

    @abc.abstractmethod
    def local(self, scene: Any, tree: Any, light: Any, direct: Any) -> Any:
        """At leaves: Lout = Le + rho (E_direct + sum_b C_b Lin) / pi in every bin."""

    @abc.abstractmethod
    def pull(self, scene: Any, tree: Any, light: Any) -> Any:
        """Leaves up: Lout (and AR Lin) of a parent is the mean of its children; AR then keeps
        Lin as Lin_prev for the next bounce."""

    @abc.abstractmethod
    def light_to_host(self, light: Any, direct: Any) -> LightField:
        """Incident, exitant and direct light (host)."""

    @abc.abstractmethod
    def render(self, scene: Any, tree: Any, light: Any, camera: Camera,
               options: RenderOptions) -> np.ndarray:
        """Linear RGB radiance image, (height, width, 3) float32 on the host. Rays may come
        from ``framework.core.image.camera_rays(camera)``; outlines are not drawn here."""

    def render_display(self, scene: Any, tree: Any, light: Any, camera: Camera,
                       options: RenderOptions, exposure: float = 1.0) -> np.ndarray:
        """The displayed image, (height, width, 3) uint8 sRGB on the host: by default
        ``framework.core.image.tone_map`` of ``render``. Optional: a backend may tone-map on its
        device (a quarter of the bytes read back), within one level of ``tone_map``."""
        return tone_map(self.render(scene, tree, light, camera, options), exposure)

    def issue_display(self, scene: Any, tree: Any, light: Any, camera: Camera,
                      options: RenderOptions, exposure: float = 1.0) -> Callable[..., np.ndarray]:
        """``render_display`` issued without waiting: returns ``read(out=None)``, which waits
        for the (height, width, 3) uint8 host pixels and returns them, in ``out`` (such an array
        made before the frames: no new host pages) where given. A backend with ``frame_graphs``
        issues the render and its copy to host memory here; by default it renders at once."""
        pixels = self.render_display(scene, tree, light, camera, options, exposure)
        return lambda out=None: pixels_into(out, pixels)
