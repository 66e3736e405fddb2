"""A memory estimate for one configuration, checked before anything is allocated.

The estimate bounds the bins by the perfect tree (every node used) and the links by one per
front bin of every node (exact for IV after reduction, generous for AR on the scenes we know):

    bytes = T * n * 16  +  T * (n / 2) * 32

with T the perfect tree's node count, n the bins, 16 B per float4 bin (incident and exitant, as the
paper counts) and 32 B per link (final link, recoded link and queue share).
"""

from __future__ import annotations

from framework.core.config import LinkConfig
from framework.core.errors import ConfigError
from framework.core.geometry import PerfectTree, face_arrays
from framework.core.scene import Scene

BYTES_PER_BIN = 16
BYTES_PER_LINK = 32


def estimate_bytes(scene: Scene, config: LinkConfig) -> int:
    """The estimate above, in bytes, for ``scene`` under ``config``."""
    nodes = PerfectTree.build(face_arrays(scene).area, config.a_min).size
    return nodes * config.bins * BYTES_PER_BIN + nodes * config.front_bins * BYTES_PER_LINK


def check_memory(scene: Scene, config: LinkConfig, limit_gb: float, source: str,
                 key: str = "memory_limit_gb") -> int:
    """Returns the estimate, or raises ConfigError when it is above ``limit_gb`` GiB.

    Raises:
        ConfigError: naming the configuration, the estimate and the limit.
    """
    estimate = estimate_bytes(scene, config)
    if estimate > limit_gb * 2 ** 30:
        raise ConfigError(source, key, f"{config.label()} needs an estimated "
                          f"{estimate / 2 ** 30:.2f} GiB",
                          f"at most {limit_gb:g} GiB (raise {key} or A_min)")
    return estimate
