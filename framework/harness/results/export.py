"""The ``.npz`` export of one configuration's link creation, for other tools.

Arrays (NL_final = final links, NL = recoded links after IV reduction, NP = compact patches):
    sender, receiver                 (NL_final,) int64   global TREE index of each final link
    sender_face/level/i/j,
    receiver_face/level/i/j          (NL_final,) int64   the same patches as (f, l, i, j)
    tree_key                         (NP,) int64         global TREE index of each compact patch
    tree_level, tree_parent,
    tree_first_child                 (NP,) int64         -1: root (parent) / leaf (first child)
    recoded_src, recoded_dst         (NL,) int64         bins: patch * n/2 + front bin
    recoded_kind                     (NL,) int8          0 radiance, 1 antiradiance
    recoded_weight, recoded_dist     (NL,) float64
    tree_offset                      (F + 1,) int64      first TREE index per face
    face_names                       (F,) str
    NP, NL, NL_final, bins, push_down, rounds (int64 scalars), a_min, MB (float64), method (str)
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from framework.core.geometry import SceneGeometry
from framework.core.outputs import LinkCounts
from framework.core.treeindex import decode
from framework.harness.gate.conformance import HostLinkCreation
from framework.harness.results.directory import write_atomic


def link_arrays(geometry: SceneGeometry, host: HostLinkCreation, counts: LinkCounts) -> dict:
    """The export's arrays (see the module docstring)."""
    links, tree, recoded = host.links.sorted(), host.tree, host.recoded
    arrays = {"sender": links.sender, "receiver": links.receiver}
    for side in ("sender", "receiver"):
        for name, values in zip(("face", "level", "i", "j"), decode(geometry.tree, arrays[side])):
            arrays[f"{side}_{name}"] = values
    order = recoded.order()
    config = geometry.config
    arrays.update({
        "tree_key": tree.key, "tree_level": tree.level, "tree_parent": tree.parent,
        "tree_first_child": tree.first_child, "recoded_src": recoded.src[order],
        "recoded_dst": recoded.dst[order], "recoded_kind": recoded.kind[order],
        "recoded_weight": recoded.weight[order], "recoded_dist": recoded.dist[order],
        "tree_offset": geometry.tree.offset,
        "face_names": np.array([f.name for f in geometry.scene.faces]),
        "NP": np.int64(counts.num_patches), "NL": np.int64(counts.num_links),
        "NL_final": np.int64(len(links)), "bins": np.int64(config.bins),
        "push_down": np.int64(config.push_down), "rounds": np.int64(counts.rounds),
        "a_min": np.float64(config.a_min), "MB": np.float64(counts.megabytes),
        "method": np.array(config.method)})
    return arrays


def write_npz(path: Path, arrays: dict, overwrite: bool = False) -> None:
    """Writes a compressed .npz atomically.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is False.
    """
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    write_atomic(Path(path), buffer.getvalue(), overwrite=overwrite)
