"""Every backend's frames of a moving scene against the reference's, in fast mode.

A frame rebuilds everything, and the fast paths keep buffers from frame to frame (plans, light
states, walks, captured graphs): a frame that read what an earlier one left would differ from
the reference's frame at the same time. So each frame of ``scenarios/dynamic.yaml`` (small
configuration, two bounces so that a frame's light ends in the buffer it started in, and an
odd number for IV) must have the reference's counts and nearly its pixels: the tone-mapped
images may differ by a level of rounding, and where a float32 ray lands on the other side of a
patch edge.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from framework.core.config import LinkConfig
from framework.core.registry import create_backend
from framework.dynamic.frames import frame_camera, run_frames
from framework.harness.sweep.animation_file import load_animated_scenario
from tests.conftest import ROOT

FRAMES = 4
CASES = [(LinkConfig(16, 1 / 64, "ar"), 2), (LinkConfig(16, 1 / 64, "iv"), 3)]
LEVELS = 2                  # of 255: a pixel may differ by this much anywhere
PIXEL_MISMATCH_FRACTION = 0.02


def _scenario(config: LinkConfig, bounces: int):
    loaded = load_animated_scenario(ROOT / "scenarios" / "dynamic.yaml", frames=FRAMES)
    return dataclasses.replace(loaded, bounces=bounces, config=config,
                               render=dataclasses.replace(loaded.render, width=40, height=30))


def _frames(name: str, device: str, config: LinkConfig, bounces: int, mode: str) -> list:
    scenario = _scenario(config, bounces)
    return run_frames(create_backend(name, device), scenario, FRAMES, frame_camera(scenario),
                      mode, warmup=1)


@functools.cache
def reference(config: LinkConfig, bounces: int) -> tuple:
    return tuple(_frames("reference", "cpu", config, bounces, "staged"))


@pytest.mark.parametrize("config, bounces", CASES,
                         ids=[f"{c.method}-{b}bounces" for c, b in CASES])
def test_fast_frames_of_a_moving_scene_match_the_reference(other_backend_device, config,
                                                           bounces):
    got = _frames(*other_backend_device, config, bounces, "fast")
    want = reference(config, bounces)
    assert len({f.counts.num_patches for f in want}) > 1, "NP should vary over the frames"
    for frame, ref in zip(got, want, strict=True):
        assert frame.t == ref.t
        counts = dataclasses.replace(frame.counts, queue_lengths=ref.counts.queue_lengths)
        assert counts == ref.counts, f"frame {frame.index}"  # fast mode sees no queues
        differ = np.abs(frame.pixels.astype(np.int16) - ref.pixels).max(axis=-1) > LEVELS
        assert differ.mean() <= PIXEL_MISMATCH_FRACTION, (
            f"frame {frame.index}: {differ.mean():.2%} of pixels differ by more than {LEVELS}")
