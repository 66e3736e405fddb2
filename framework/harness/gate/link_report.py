"""One differing link in words, with both sides' values, for the gates' messages."""

from __future__ import annotations

import numpy as np

from framework.core.geometry import SceneGeometry
from framework.core.treeindex import decode
from framework.harness.gate.comparison import HostLinkCreation


def patch_label(geometry: SceneGeometry | None, key: int) -> str:
    """``123 (face 4 back, level 3, i 2, j 5)``; the key alone without geometry."""
    if geometry is None:
        return str(key)
    face, level, i, j = (int(x[0]) for x in decode(geometry.tree, np.array([key])))
    name = geometry.scene.faces[face].name
    return f"{key} (face {face} {name}, level {level}, i {i}, j {j})"


def link_values(host: HostLinkCreation, sender: int, receiver: int, half: int | None) -> str:
    """What one side holds for link ``sender -> receiver``: absent, or present with its
    recoded sender and receiver bins and weight (where ``half``, n/2, is known)."""
    links = host.links
    present = bool(np.any((links.sender == sender) & (links.receiver == receiver)))
    if not present:
        return "absent"
    if half is None:
        return "present"
    key = host.tree.key
    index = np.searchsorted(key, [sender, receiver])
    if np.any(index >= key.shape[0]) or np.any(key[np.minimum(index, key.shape[0] - 1)]
                                               != [sender, receiver]):
        return "present, a patch missing from its compact tree"
    recoded = host.recoded
    row = np.flatnonzero((recoded.src // half == index[0]) & (recoded.dst // half == index[1]))
    if row.size == 0:
        return "present, removed by the IV reduction"
    r = int(row[0])
    return (f"present, sender bin {recoded.src[r] % half}, receiver bin {recoded.dst[r] % half}, "
            f"weight {recoded.weight[r]:.6g}")


def describe_link(geometry: SceneGeometry | None, got: HostLinkCreation,
                  want: HostLinkCreation, link: tuple[int, int], half: int | None) -> str:
    """``link S -> R: backend ..., reference ...``."""
    sender, receiver = link
    return (f"link {patch_label(geometry, sender)} -> {patch_label(geometry, receiver)}: "
            f"backend {link_values(got, sender, receiver, half)}; "
            f"reference {link_values(want, sender, receiver, half)}")
