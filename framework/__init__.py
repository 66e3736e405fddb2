"""linkbench's framework: the stage contract, the flow, the harness, the reports, the CLI.

The layers, from the top down (``docs/architecture.md``); a module imports only from its own
layer or a lower one:

- ``framework.cli``: the ``linkbench`` command line.
- ``framework.report``: tables, plots and comparisons read from run directories.
- ``framework.harness``: scenarios, the sweep, measurement, the correctness gate, results,
  environment, and the traffic and memory models.
- ``framework.dynamic``: animated scenes, per-frame flow, movies, Figure 7.
- ``framework.flow``: the algorithm's order of stages (link creation, light transport) and the
  capacity planning of fast paths.
- ``framework.core``: the contract (``Backend``, capabilities, stage names) and the data model
  (scene, configuration, geometry, outputs, TREE index, clocks, errors, the backend registry).

What a backend author needs is re-exported here::

    from framework import Backend, Capabilities, DeviceInfo, delegate_stages
"""

from framework.core.delegate import delegate_stages
from framework.core.geometry import SceneGeometry
from framework.core.outputs import CompactTree, LightField, LinkCounts, LinkSet, RecodedLinks
from framework.core.stages import (
    Backend,
    Capabilities,
    DeviceInfo,
    RenderOptions,
    ScanResult,
    Stage,
    StageGroup,
)
from framework.core.timing import Clock, HostClock

__all__ = ["Backend", "Capabilities", "Clock", "CompactTree", "DeviceInfo", "HostClock",
           "LightField", "LinkCounts", "LinkSet", "RecodedLinks", "RenderOptions", "ScanResult",
           "SceneGeometry", "Stage", "StageGroup", "delegate_stages"]
