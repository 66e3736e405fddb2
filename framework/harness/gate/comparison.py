"""The records of the gates (``harness.gate.conformance``): host results and a comparison's outcome."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from framework.core.outputs import CompactTree, LinkSet, RecodedLinks


@dataclass(frozen=True)
class HostLinkCreation:
    """Host copies of one configuration's link creation."""

    links: LinkSet
    tree: CompactTree
    recoded: RecodedLinks

    def digest(self) -> str:
        """A digest of every array's dtype, shape and bytes: equal results, equal digests (two
        modes of a point that made the same result are gated once)."""
        return arrays_digest(*(value for part in (self.links, self.tree, self.recoded)
                               for _, value in sorted(vars(part).items())
                               if hasattr(value, "dtype")))


def arrays_digest(*arrays: np.ndarray) -> str:
    """SHA-256 of the arrays' dtypes, shapes and bytes, in order."""
    found = hashlib.sha256()
    for array in arrays:
        found.update(f"{array.dtype} {array.shape}".encode())
        found.update(np.ascontiguousarray(array).tobytes())
    return found.hexdigest()


@dataclass
class Comparison:
    """Outcome of a comparison: ``ok`` and the observations, one line each.

    Attributes:
        mismatched_links: final links that differ from the reference's and that no accepted
            near-tie explains.
        near_tie_links: final links that differ because of accepted near-tie decisions.
        retraced: where near-ties were accepted, the reference's results on the backend's
            link set (``harness.gate.retrace.Retraced``), which the light gate compares with.
    """

    ok: bool = True
    notes: list[str] = field(default_factory=list)
    mismatched_links: int = 0
    near_tie_links: int = 0
    retraced: Any = None

    def fail(self, note: str) -> None:
        self.ok = False
        self.notes.append(note)

    def __str__(self) -> str:
        return ("ok" if self.ok else "FAILED") + "".join(f"\n  {n}" for n in self.notes)
