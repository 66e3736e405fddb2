"""Warp's lowering of the framework's link-creation schedule (``framework.flow.schedule``):
the refinement's steps (``fast_plan.WarpRefinement``), then mark, topology, push-down, and AR's
recode or IV's reduction before the recode of the kept links alone."""

from __future__ import annotations

import warp as wp

from backends.warp.fast_memory import Part
from backends.warp.fast_plan import WarpRefinement, gather_form
from backends.warp.kernels import recode as kr
from backends.warp.kernels import reduce as kv
from backends.warp.kernels import tree as kt
from backends.warp.scene import WarpLinks, WarpRecoded, WarpScene, WarpTree, empty_links
from framework.toolkit import ReplayStatus, Schedule, Step


class WarpLinkCreation(WarpRefinement):
    """The link-creation schedule: the refinement, mark, topology, push-down, then AR's bin
    search and recode, or IV's bin search with the minimum per bin, the kept links' list and
    the recode of those alone.

    Args:
        schedule: its ``capacities`` as for ``WarpRefinement``, and ``pushed``, the link slots
            after each push-down round; ``patches``, the NP bound for the IV minimum array (at
            most T); ``kept``, IV: the slots of the reduced links (more raise the overflow
            flag).
    """

    def __init__(self, scene: WarpScene, schedule: Schedule):
        device, capacities = scene.device, schedule.capacities
        self.tree_size = scene.tree_size
        self.half = scene.data.half
        self.iv = scene.geometry.config.method == "iv"
        self.patch_capacity = capacities.patches
        self.occupied = wp.zeros(self.tree_size, dtype=wp.int32, device=device)
        self.tree = WarpTree(*(wp.empty(self.tree_size, dtype=wp.int32, device=device)
                               for _ in range(5)), count=wp.zeros(1, dtype=wp.int32,
                                                                  device=device))
        self.pushed = [empty_links(c, device) for c in capacities.pushed]
        final = max((capacities.links, *capacities.pushed))
        self.final_slots = final
        # IV recodes only the links its reduction keeps (``record_reduce``)
        self.recoded = None if self.iv else _recoded_buffers(final, device)
        self.reduced = _recoded_buffers(capacities.kept, device) if self.iv else None
        bins = self.patch_capacity * self.half
        self.segmented = not self.iv and gather_form(device) == "segmented"
        self.bin_counts = wp.empty(bins if self.segmented else 0, dtype=wp.int32, device=device)
        self.bin_ends = wp.empty(bins if self.segmented else 0, dtype=wp.int32, device=device)
        super().__init__(scene, schedule)

    def after_refinement(self) -> list[list[Part]]:
        """Over the refinement's memory: the topology's marks and their scan (T each); the
        scratch pair of the push-down rounds, a segmented recode and the IV reduction (each
        link's dst bin and sender bin); for IV, in the same phase, the minimum per bin, the
        kept links' indices and in three-pass form the kept flags and their offsets. At 256
        bins, A_min 1/1024, without push-down and with the atomic gather, AR has no scratch."""
        uses = bool(self.pushed) or self.segmented or self.iv
        slots = self.final_slots if uses else 0
        tree = [("marks", self.tree_size, wp.int32), ("scanned", self.tree_size, wp.int32)]
        scratch = [("scratch", slots, wp.int32), ("scratch_offsets", slots, wp.int32)]
        if not self.iv:
            return [tree, scratch]
        flags = [] if self.one_pass else [("keep", slots, wp.int32),
                                          ("keep_offsets", slots, wp.int32)]
        minimum = ("minimum", self.patch_capacity * self.half, wp.uint64)
        kept = ("kept_links", self.reduced.capacity, wp.int32)
        return [tree, [*scratch, minimum, kept, *flags]]

    def start(self, step: Step) -> None:
        super().start(step)
        self.occupied.zero_()

    def occupancy(self) -> tuple[int, wp.array]:
        """The one-pass rounds flag the final links' subtrees as they write them."""
        return 1, self.occupied

    def mark(self, step: Step) -> None:
        """Three-pass: each final link flags its patches' subtrees; then the flags closed
        over the ancestors into the marks."""
        if not self.one_pass:
            self._launch(kt.occupy_kernel, self.links.capacity,
                         [self.data, self.links.sender, self.links.receiver, self.links.count,
                          self.occupied])
        self._launch(kt.close_marks_kernel, self.tree_size, [self.data, self.occupied, self.marks])

    def topology(self, step: Step) -> None:
        """The marks' scan, NP (past the patch capacity: overflow, since IV's minimum array and
        a pending tree's bound are sized by it), and the compact tree."""
        tree = self.tree
        wp.utils.array_scan(self.marks, self.scanned, inclusive=False)
        self._launch(kt.planned_patch_count_kernel, 1,
                     [self.marks, self.scanned, self.patch_capacity, tree.count, self.overflow])
        self._launch(kt.topology_kernel, self.tree_size,
                     [self.data, self.marks, self.scanned, tree.compact, tree.key, tree.level,
                      tree.parent, tree.first_child])

    def push_down(self, step: Step) -> None:
        out = self.pushed[step.index]
        self.record_push_down(self.final_links, out)
        self.final_links = out

    def recode(self, step: Step) -> None:
        self.record_recode(self.final_links)

    def write_minimum(self, step: Step) -> None:
        """IV: the bin search of the final links writes the minimum per bin and keeps each
        link's dst bin and sender bin (in the scratch pair)."""
        links, compact = self.final_links, self.tree.compact
        self._launch(kv.clear_minimum_kernel, self.minimum.shape[0],
                     [self.minimum, self.tree.count, self.half])
        self._launch(kv.bin_search_minimum_kernel, links.capacity,
                     [self.data, links.sender, links.receiver, links.count, compact,
                      self.scratch, self.scratch_offsets, self.minimum])

    def keep_shortest(self, step: Step) -> None:
        self.record_kept_list(self.final_links, self.scratch)

    def recode_kept(self, step: Step) -> None:
        """IV: one thread per kept link recodes it from its kept bins (``kernels.reduce``: the
        dropped links are never recoded)."""
        links, out = self.final_links, self.reduced
        self._launch(kv.recode_kept_kernel, out.capacity,
                     [self.data, links.sender, links.receiver, self.tree.compact, self.scratch,
                      self.scratch_offsets, self.kept_links, out.count, out.kind, out.src,
                      out.dst, out.weight, out.dist, out.sender])

    def status(self, step: Step) -> None:
        result = self.reduced if self.iv else self.recoded
        self._write_status(self.tree.count, result.count, self.final_links.count)

    def record_push_down(self, links: WarpLinks, out: WarpLinks) -> None:
        dim, tree = links.capacity, self.tree
        pushed, offsets = self.scratch[:dim], self.scratch_offsets[:dim]
        self._launch(kt.push_down_count_kernel, dim,
                     [links.receiver, links.count, tree.compact, tree.first_child, pushed])
        wp.utils.array_scan(pushed, offsets, inclusive=False)
        self._launch(kt.scan_total_kernel, 1,
                     [pushed, offsets, dim, out.capacity, out.count, self.overflow])
        self._launch(kt.push_down_kernel, dim,
                     [links.sender, links.receiver, links.count, tree.compact, tree.first_child,
                      tree.key, offsets, out.sender, out.receiver])

    def record_recode(self, links: WarpLinks) -> None:
        dim, out = links.capacity, self.recoded
        if self.segmented:
            self.record_recode_by_bin(links)
        else:
            self._launch(kr.bin_search_recode_kernel, dim,
                         [self.data, links.sender, links.receiver, links.count,
                          self.tree.compact, out.kind, out.src, out.dst, out.weight, out.dist,
                          out.sender])
        wp.copy(out.count, links.count)

    def record_recode_by_bin(self, links: WarpLinks) -> None:
        """Recodes the links sorted by receiver bin (the segmented gather's order): each link's
        bins (kept in the push-down scratch arrays) and a count per receiver bin, their scan,
        then each link claims a slot of its bin and writes its record there."""
        dim, out, compact = links.capacity, self.recoded, self.tree.compact
        dst, sender_bin = self.scratch[:dim], self.scratch_offsets[:dim]
        self.bin_counts.zero_()
        self._launch(kr.bin_count_kernel, dim,
                     [self.data, links.sender, links.receiver, links.count, compact, dst,
                      sender_bin, self.bin_counts, self.overflow])
        wp.utils.array_scan(self.bin_counts, self.bin_ends, inclusive=False)
        self._launch(kr.recode_at_slot_kernel, dim,
                     [self.data, links.sender, links.receiver, links.count, compact, dst,
                      sender_bin, self.bin_ends, out.kind, out.src, out.dst, out.weight,
                      out.dist, out.sender])

    def record_kept_list(self, links: WarpLinks, link_dst: wp.array) -> None:
        """Mark longer links and compact: the indices of the links that hold their bin's
        minimum in ``kept_links`` and their number in the reduced links' count. One block pass
        and a check against the capacity in one-pass form; flags, their scan and total, and a
        compaction in three-pass form."""
        dim, out, compact = links.capacity, self.reduced, self.tree.compact
        kept_links = self.kept_links
        if self.one_pass:
            out.count.zero_()
            blocks = -(-dim // kv.REDUCE_BLOCK)
            wp.launch(kv.keep_shortest_kernel, dim=blocks * kv.REDUCE_BLOCK,
                      block_dim=kv.REDUCE_BLOCK, device=self.device,
                      inputs=[link_dst, links.sender, links.count, compact, self.minimum,
                              kept_links, out.count])
            self._launch(kt.check_capacity_kernel, 1, [out.count, out.capacity, self.overflow])
            return
        keep, offsets = self.keep[:dim], self.keep_offsets[:dim]
        self._launch(kv.mark_shortest_kernel, dim,
                     [link_dst, links.sender, links.count, compact, self.minimum, keep])
        wp.utils.array_scan(keep, offsets, inclusive=False)
        self._launch(kt.scan_total_kernel, 1,
                     [keep, offsets, dim, out.capacity, out.count, self.overflow])
        self._launch(kv.compact_kept_kernel, dim, [keep, offsets, links.count, kept_links])

    def result(self, status: ReplayStatus) -> tuple[WarpLinks, WarpTree, WarpRecoded, int]:
        """(links, tree, recoded, rounds) of the replay that reported ``status``, in the plan's
        buffers."""
        return (self.links_result(status), self.tree_result(status),
                self.recoded_result(status), status.rounds)

    def pending(self) -> tuple[WarpLinks, WarpTree, WarpRecoded]:
        """(links, tree, recoded) of the last ``issue`` before its status is read: lengths on
        the device only (``size`` None), the tree's NP at most its ``bound``, the plan's patch
        capacity (``topology`` raises the overflow flag past it)."""
        unread = ReplayStatus(False, None, None, None, None)
        return self.links_result(unread), self.tree_result(unread), self.recoded_result(unread)

    def tree_result(self, status: ReplayStatus) -> WarpTree:
        tree = self.tree
        return WarpTree(tree.compact, tree.key, tree.level, tree.parent, tree.first_child,
                        tree.count, status.patches, bound=self.patch_capacity)

    def recoded_result(self, status: ReplayStatus) -> WarpRecoded:
        out = self.reduced if self.iv else self.recoded
        return WarpRecoded(out.src, out.dst, out.kind, out.weight, out.dist, out.sender,
                           out.count, status.recoded, self.bin_ends if self.segmented else None)


def _recoded_buffers(capacity: int, device: str) -> WarpRecoded:
    ints = [wp.empty(capacity, dtype=wp.int32, device=device) for _ in range(4)]
    floats = [wp.empty(capacity, dtype=wp.float32, device=device) for _ in range(2)]
    return WarpRecoded(ints[0], ints[1], ints[2], floats[0], floats[1], ints[3],
                       wp.zeros(1, dtype=wp.int32, device=device))

