"""OpenCL backend (PyOpenCL, float32 kernels); devices ``opencl:<platform>[:<index>]``."""

from backends.opencl.backend import OpenCLBackend

__all__ = ["OpenCLBackend"]
