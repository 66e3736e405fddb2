"""An animated scenario as the dynamic-scene flow uses it: the motion, one configuration, the
number of bounces and how frames are rendered. ``framework.harness.sweep.animation_file`` reads it from
YAML; ``framework.dynamic.figure7`` builds one in code."""

from __future__ import annotations

from dataclasses import dataclass

from framework.core.config import LinkConfig
from framework.core.scene import Scene
from framework.dynamic.animation import Animation


@dataclass(frozen=True)
class RenderSettings:
    """Image size, exposure of the tone mapping and bilinear smoothing of leaf values."""

    width: int = 512
    height: int = 512
    exposure: float = 1.0
    smooth: bool = False


@dataclass(frozen=True)
class AnimatedScenario:
    """A parsed, validated animated scenario file."""

    name: str
    source: str
    animation: Animation
    config: LinkConfig
    bounces: int = 3
    frames: int = 24
    playback_fps: float = 12.0
    render: RenderSettings = RenderSettings()
    description: str = ""

    @property
    def scene(self) -> Scene:
        """The rest scene (t = 0 before any motion)."""
        return self.animation.scene
