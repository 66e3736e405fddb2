"""PyTorch backend (float32): link creation and light transport on the CPU or a CUDA device."""

from backends.torch.backend import TorchBackend

__all__ = ["TorchBackend"]
