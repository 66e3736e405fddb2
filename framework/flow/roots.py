"""The root round in chunks: the F (F - 1) ordered face pairs, streamed (ALGORITHM.md section 4).

Link creation starts from every ordered pair of distinct faces. Materialised at once, the root
round holds F (F - 1) links (9 million at 3,000 faces: 72 MB of int32 pairs and as much again in
per-link decisions, counts and offsets; 9 GB of the reference's float64 working set), most of
which the root oracle culls. The framework therefore runs the root round in chunks of
``ROOT_CHUNK`` pairs: each chunk's root links are made by the backend
(``Backend.root_links(scene, start, count)``), refined breadth-first to an empty queue, and only
its FINAL links are kept, so memory follows the links that survive and the largest chunk, not
F^2.

The face-level cull: for a root link the patches are the faces, so the root oracle's two CULL
tests (ALGORITHM.md 4, Oracle 1-2: the sender on or behind the receiver's plane; the receiver in
(AR) or behind (IV) the sender's, against the pair's ``eps``) decide the face pair alone. A
backend's ``root_links`` evaluates them, with its oracle's own code and float arithmetic, on
every pair of the chunk and materialises only the pairs that pass, in pair order (flags, an
exclusive scan, the writes: no atomic append), so a pair the oracle would CULL is never a root
link and every result is the same as refining all of them (on the shipped building floor 23.9 %
of the pairs survive under IV, 48.6 % under AR; the furnished room 23.3 % / 47.6 %). The
fast paths do the same in their ``root`` step into round 0's slots, which the plan sizes from
the root links the staged run made (more raise the overflow flag). The queue lengths a run
reports still count a chunk's root pairs in round 0: every pair the root round decides.

The pair index is defined here once: pair ``p`` of ``0 .. F (F - 1) - 1`` is sender face
``s = p // (F - 1)`` and receiver face ``r = p % (F - 1)``, plus one where ``r >= s``: the
sender-major order of ``SceneGeometry.initial_links``. A backend's root kernel computes the same
two lines for ``p = start + thread``.
"""

from __future__ import annotations

import numpy as np

from framework.core.switches import Switch

#: Root pairs per chunk: a power of two from 1 to 2^30. 2^20 (1,048,576 pairs) keeps a chunk's
#: working set at about 1 GiB on the reference (the hungriest backend, about 930 B a queued
#: link) and 40 MB on Warp, fills a GPU many times over (an H100 holds about 270,000 resident
#: threads), and leaves scenes up to 1,024 faces in one chunk, as before.
ROOT_CHUNK = Switch("LINKBENCH_ROOT_CHUNK", tuple(str(1 << k) for k in range(31)),
                    {"*": str(1 << 20)})


def root_chunk() -> int:
    """Root pairs per chunk (``ROOT_CHUNK``).

    Raises:
        ConfigError: the variable holds a value that is not a power of two up to 2^30.
    """
    return int(ROOT_CHUNK.value())


def num_root_pairs(num_faces: int) -> int:
    """F (F - 1): the ordered pairs of distinct faces."""
    return num_faces * (num_faces - 1)


def root_chunks(num_faces: int, chunk: int | None = None) -> tuple[tuple[int, int], ...]:
    """The (start, count) of every chunk of the F (F - 1) pairs, ``chunk`` pairs each (the
    last shorter; ``root_chunk()`` where None). A scene of one face has no pair and one empty
    chunk, (0, 0), so that every flow has a root round.

    Raises:
        ValueError: ``chunk`` is below 1.
    """
    chunk = root_chunk() if chunk is None else int(chunk)
    if chunk < 1:
        raise ValueError(f"a root chunk holds at least 1 pair, got {chunk}")
    total = num_root_pairs(num_faces)
    return tuple((start, min(chunk, total - start)) for start in range(0, total, chunk)) or ((0, 0),)


def root_faces(num_faces: int, start: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Sender and receiver faces of pairs ``start .. start + count - 1``, (count,) int64 each.

    Raises:
        ValueError: the range is not within the F (F - 1) pairs.
    """
    total = num_root_pairs(num_faces)
    if start < 0 or count < 0 or start + count > total:
        raise ValueError(f"root pairs {start} .. {start + count - 1} are not within the "
                         f"{total} pairs of {num_faces} faces")
    pair = np.arange(start, start + count, dtype=np.int64)
    sender = pair // max(num_faces - 1, 1)
    receiver = pair % max(num_faces - 1, 1)
    return sender, receiver + (receiver >= sender)


def root_pairs(offset: np.ndarray, start: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The root links of pairs ``start .. start + count - 1``: (sender, receiver) global TREE
    indices, (count,) int64 each, from the faces' first TREE indices ``offset`` (F + 1,)."""
    sender, receiver = root_faces(len(offset) - 1, start, count)
    roots = np.asarray(offset[:-1], dtype=np.int64)
    return roots[sender], roots[receiver]
