"""Light transport on NumPy (ALGORITHM.md sections 5-7). Placeholder until implemented."""

from __future__ import annotations


def _missing(*_args, **_kwargs):
    raise NotImplementedError("reference light transport is not implemented yet")


direct_light = init_light = gather = push = local = pull = to_host = render = _missing
