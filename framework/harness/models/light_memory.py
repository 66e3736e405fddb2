"""Where the light's memory goes: the bins of each transport stage, per tree level, in the dense
storage (ALGORITHM.md section 5) and in the sparse one (docs/spec-choices.md, "Sparse light
storage").

Dense keeps three arrays of ``NP x n/2`` bins: Lin and Lout (the paper's memory column) and AR's
Lin_prev or IV's dmin. Which of those bins a stage makes non-zero tells how much of it a storage
that keeps only the needed bins could drop:

- ``received``: bins that gather writes (a link's receiver bin, ``dst``);
- ``antiradiance senders``: bins an ANTIRADIANCE link reads Lin_prev from (AR ``src``);
- ``pushed``: bins non-zero after push (a bin received at the patch or at an ancestor);
- ``pulled``: bins that pull writes (every bin of an inner patch; Lout is the same in every bin,
  so it is one value a patch).

The sparse storage keeps, with the same ``value_bytes`` per RGB value:

- AR: Lout and the irradiance E as one value a patch, Lin at the received bins (``G``) and
  Lin_prev at the antiradiance senders, each with its int32 key (patch x n/2 + bin), per link
  its two int32 slots in them, and the pull's relay (two int32 slots and a float32 factor a
  triple, ``framework.flow.sparse_layout``);
- IV: Lout and E as one value a patch, and per recoded link the int32 index of the link it
  replaces in its bin (the push's consistency rule resolved once per link set); no bins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from framework.core.config import LinkConfig
from framework.core.outputs import ANTIRADIANCE, CompactTree, RecodedLinks
from framework.flow.sparse_layout import sparse_layout

VALUE_BYTES = 16   # one RGB value as a float4, as the paper counts its bins
SCALAR_BYTES = 4   # a float32 distance or an int32 key or index
MIB = 2 ** 20


@dataclass(frozen=True)
class LevelMemory:
    """The bins and bytes of one tree level.

    Attributes:
        level: tree level l.
        patches: compact patches at level l.
        bins: patches x n/2.
        received, antiradiance_senders, pushed, pulled: bins of each kind (module docstring).
        dense: array name -> bytes in the dense storage.
        sparse: array name -> bytes in the sparse storage.
    """

    level: int
    patches: int
    bins: int
    received: int
    antiradiance_senders: int
    pushed: int
    pulled: int
    dense: dict[str, int]
    sparse: dict[str, int]


def _occupied(num_patches: int, half: int, index: np.ndarray) -> np.ndarray:
    """(NP, n/2) bool, True at the flat bin indices ``index`` ((M,) int)."""
    flags = np.zeros(num_patches * half, dtype=bool)
    flags[index] = True
    return flags.reshape(num_patches, half)


def pushed_bins(tree: CompactTree, received: np.ndarray) -> np.ndarray:
    """(NP, n/2) bool: a bin is non-zero after push where it or the same bin of an ancestor was
    received (the patches in TREE order put every parent before its children)."""
    pushed = received.copy()
    for level in range(1, int(tree.level.max(initial=0)) + 1):
        at = np.flatnonzero(tree.level == level)
        pushed[at] |= pushed[tree.parent[at]]
    return pushed


def _dense_bytes(patches: int, bins: int, method: str, value_bytes: int) -> dict[str, int]:
    third = ("antiradiance", bins * value_bytes) if method == "ar" else ("dmin", bins * SCALAR_BYTES)
    return {"incident": bins * value_bytes, "exitant": bins * value_bytes, third[0]: third[1]}


def _sparse_bytes(patches: int, received: int, senders: int, links: int, relay: int,
                  method: str, value_bytes: int) -> dict[str, int]:
    scalars = {"exitant": patches * value_bytes, "irradiance": patches * value_bytes}
    if method == "iv":
        return {**scalars, "replaced link": links * SCALAR_BYTES}
    return {**scalars, "incident": received * (value_bytes + SCALAR_BYTES),
            "antiradiance": senders * (value_bytes + SCALAR_BYTES),
            "link slots": links * 2 * SCALAR_BYTES, "relay": relay * 3 * SCALAR_BYTES}


def level_memory(tree: CompactTree, recoded: RecodedLinks, config: LinkConfig,
                 value_bytes: int = VALUE_BYTES) -> list[LevelMemory]:
    """The bins and bytes of every level of one link-creation result.

    Args:
        tree: the host compact tree (NP patches).
        recoded: the host recoded links (IV: after the reduction, one link a receiver bin).
        config: the configuration the links were made with (n, method).
        value_bytes: bytes of one RGB value (16: the paper's float4; 12: three float32).
    Returns:
        one LevelMemory per level 0..max, in order.
    """
    half, num = config.front_bins, tree.num_patches
    received = _occupied(num, half, recoded.dst)
    anti = recoded.kind == ANTIRADIANCE if config.method == "ar" else np.zeros(len(recoded.src), bool)
    senders = _occupied(num, half, recoded.src[anti])
    pushed = pushed_bins(tree, received)
    inner = tree.first_child >= 0
    link_level = tree.level[recoded.dst // half]
    layout = sparse_layout(tree, recoded, half, config.method)
    relay_level = tree.level[layout.senders[layout.relay_sender] // half]
    rows = []
    for level in range(int(tree.level.max(initial=0)) + 1):
        at = tree.level == level
        patches, bins = int(at.sum()), int(at.sum()) * half
        got, sent = int(received[at].sum()), int(senders[at].sum())
        rows.append(LevelMemory(
            level=level, patches=patches, bins=bins, received=got, antiradiance_senders=sent,
            pushed=int(pushed[at].sum()), pulled=int((at & inner).sum()) * half,
            dense=_dense_bytes(patches, bins, config.method, value_bytes),
            sparse=_sparse_bytes(patches, got, sent, int((link_level == level).sum()),
                                 int((relay_level == level).sum()), config.method, value_bytes)))
    return rows


def totals(rows: list[LevelMemory]) -> LevelMemory:
    """The sum of ``rows`` over the levels (level -1)."""
    def add(name: str) -> dict[str, int]:
        out: dict[str, int] = {}
        for row in rows:
            for key, value in getattr(row, name).items():
                out[key] = out.get(key, 0) + value
        return out
    counts = {name: sum(getattr(row, name) for row in rows)
              for name in ("patches", "bins", "received", "antiradiance_senders", "pushed",
                           "pulled")}
    return LevelMemory(level=-1, dense=add("dense"), sparse=add("sparse"), **counts)


def light_megabytes(tree: CompactTree, recoded: RecodedLinks, config: LinkConfig,
                    value_bytes: int = VALUE_BYTES) -> dict[str, float]:
    """The light state's MiB in each storage: ``{"dense": MB, "sparse": MB}``."""
    total = totals(level_memory(tree, recoded, config, value_bytes))
    return {"dense": sum(total.dense.values()) / MIB, "sparse": sum(total.sparse.values()) / MIB}


def _percent(part: int, whole: int) -> str:
    return f"{100 * part / whole:.1f}" if whole else "-"


def markdown_rows(label: str, rows: list[LevelMemory]) -> list[str]:
    """One Markdown table row per level and one for the sum: counts as % of the level's bins,
    the dense and sparse MiB of every array."""
    lines = []
    for row in [*rows, totals(rows)]:
        name = "all" if row.level < 0 else str(row.level)
        dense = " ".join(f"{k} {v / MIB:.2f}" for k, v in row.dense.items())
        sparse = " ".join(f"{k} {v / MIB:.2f}" for k, v in row.sparse.items())
        ratio = sum(row.sparse.values()) / max(sum(row.dense.values()), 1)
        lines.append(f"| {label} | {name} | {row.patches} | {row.bins} | "
                     f"{_percent(row.received, row.bins)} | "
                     f"{_percent(row.antiradiance_senders, row.bins)} | "
                     f"{_percent(row.pushed, row.bins)} | {_percent(row.pulled, row.bins)} | "
                     f"{dense} | {sparse} | {ratio:.3f} |")
    return lines


MARKDOWN_HEADER = ("| configuration | level | NP | bins | received % | AR senders % | pushed % | "
                   "pulled % | dense MiB | sparse MiB | sparse / dense |\n"
                   "|---|---|---|---|---|---|---|---|---|---|---|")
