"""The fused bounce of Torch: the framework's bounce steps (``BOUNCE_STEPS``) lowered on the
light stages of ``light``, gathering into a buffer the state does not read, so that a bounce
allocates nothing (and, over a plan's slots, reads the same tensors from frame to frame)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch

from backends.torch.light import LightState, gather_into, local, pull, push
from backends.torch.scene import PlannedSlots, Recoded, TorchScene, Tree, slots_below
from framework.toolkit import run_bounce


def valid_slots(slots: PlannedSlots) -> Recoded:
    """IV: every slot of a plan's recoded links, those past its count made harmless: the
    gather writes, so they repeat slot 0 (a real link when there is one; with none, weight 0
    and distance +inf, what an unlinked bin holds). Device ops only. (AR's gather takes the
    count itself, ``gather_into``.)"""
    links = slots.recoded
    valid = slots_below(links.weight.shape[0], slots.count, links.weight.device)
    pick = torch.where(valid, torch.arange(valid.shape[0], device=valid.device), 0)
    some = slots.count > 0
    picked = links.take(pick)
    return replace(picked, weight=torch.where(some, picked.weight, 0.0),
                   dist=torch.where(some, picked.dist, math.inf))


def bounce_into(scene: TorchScene, tree: Tree, recoded: Recoded, state: LightState,
                incident: torch.Tensor, slots: PlannedSlots | None = None) -> LightState:
    """One bounce that allocates no light arrays: gather into ``incident`` (not the state's
    Lin_prev; IV's dmin in place), then push, local and pull in place (the fused bounce).
    Given the ``slots`` ``recoded`` was cut from, it gathers over every slot (``valid_slots``)
    with the plan's scene, so that the tensors it reads are the same from frame to frame."""
    count = None
    if slots is not None and scene.method == "ar":
        scene, recoded, count = slots.scene, slots.recoded, slots.count
    elif slots is not None:
        scene, recoded = slots.scene, valid_slots(slots)
    return run_bounce(TorchBounce(scene, tree, recoded, incident, count), state)


@dataclass(frozen=True)
class TorchBounce:
    """The bounce steps on one scene, tree and recoded links: the gather into ``incident``
    (``count``: AR's planned count, or None), then push, local and pull in place."""

    scene: TorchScene
    tree: Tree
    recoded: Recoded
    incident: torch.Tensor
    count: torch.Tensor | None

    def gather(self, state: LightState) -> LightState:
        return gather_into(self.scene, self.recoded, state, self.incident, state.dmin, self.count)

    def push(self, state: LightState) -> LightState:
        return push(self.scene, self.tree, state)

    def local(self, state: LightState) -> LightState:
        return local(self.scene, self.tree, state, state.direct)

    def pull(self, state: LightState) -> LightState:
        return pull(self.scene, self.tree, state)
