"""The reference's outputs recomputed on a traced link set (accepted near-ties flipped).

When a backend's final links differ from the reference's only by near-tie decisions
(``harness.gate.decision_trace``), the rest of its outputs are compared with what the reference
makes of those same refinement links: the compact tree (exactly), push-down, bin search,
recode and the IV reduction (within the usual tolerances), and the light. So a near-tie's
downstream effects (patches it adds to the tree, compact indices it shifts, the link an IV
bin keeps) are expected rather than excused. The stages are ``flow.pipeline``'s own
(``finish_link_creation``).
"""

from __future__ import annotations

import dataclasses
import weakref
from dataclasses import dataclass

import numpy as np

from framework.core.geometry import SceneGeometry
from framework.core.outputs import LightField, LinkCounts, bins_megabytes
from framework.core.registry import create_backend
from framework.core.stages import Backend
from framework.flow.pipeline import LinkCreation, finish_link_creation, untimed
from framework.flow.transport import transport
from framework.harness.gate.comparison import HostLinkCreation, arrays_digest


@dataclass(frozen=True)
class Retraced:
    """The reference's link creation from a traced link set: host copies and native result."""

    backend: Backend
    creation: LinkCreation
    host: HostLinkCreation

    def light(self, bounces: int) -> LightField:
        """The reference's light after ``bounces`` bounces on these links (host, float64)."""
        light = transport(self.backend, self.creation.scene, self.creation.tree,
                          self.creation.recoded, bounces, untimed(self.backend), "staged")
        return self.backend.light_to_host(light.light, light.direct)


#: The last retrace, (geometry, digest of its links, weak reference to the result): the modes
#: of one point that made the same links (``decision_trace`` sorts them) share one retrace
#: while the first one's comparison holds it (the reference's recode of the building floor's
#: 10.9 M AR links takes a minute).
_LAST: list[tuple[SceneGeometry, str, weakref.ref]] = []


def retrace(geometry: SceneGeometry, sender: np.ndarray, receiver: np.ndarray) -> Retraced:
    """The reference's stages after refinement, on refinement links ``sender -> receiver``
    ((NL,) int64 global TREE indices each, before push-down), with the dense light storage:
    a backend's light of either storage is gated against the paper's dense bins. The same
    geometry object and links as the last call give the last call's result while it lives."""
    digest = arrays_digest(sender, receiver)
    if _LAST and _LAST[0][0] is geometry and _LAST[0][1] == digest:
        last = _LAST[0][2]()
        if last is not None:
            return last
    result = _retrace(geometry, sender, receiver)
    _LAST[:] = [(geometry, digest, weakref.ref(result))]
    return result


def _retrace(geometry: SceneGeometry, sender: np.ndarray, receiver: np.ndarray) -> Retraced:
    geometry = dataclasses.replace(geometry, config=geometry.config.dense())
    backend = create_backend("reference", "cpu")
    scene = backend.upload(geometry)
    links = type(backend.root_links(scene, 0, 0))(sender, receiver)
    links, tree, recoded, before = finish_link_creation(backend, scene, geometry.config, links,
                                                        untimed(backend))
    num_patches, num_links = backend.num_patches(tree), backend.num_links(recoded)
    counts = LinkCounts(num_patches=num_patches, num_links=num_links,
                        megabytes=bins_megabytes(num_patches, geometry.config.bins), rounds=0,
                        num_links_before_reduction=before if before >= 0 else num_links)
    creation = LinkCreation(scene=scene, links=links, tree=tree, recoded=recoded, counts=counts)
    host = HostLinkCreation(links=backend.links_to_host(links), tree=backend.tree_to_host(tree),
                            recoded=backend.recoded_to_host(recoded))
    return Retraced(backend, creation, host)
