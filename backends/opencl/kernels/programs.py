"""OpenCL programs of the backend: sources from this folder's ``*.cl``, built once per context
and build options, and cached for the process.

Two programs hold the kernels (``links``: link creation, ``light``: light and render), three
the scan variants and one device posing (``pose``, with cl_khr_fp64); each is its files
concatenated in order, the shared ones first. The programs of ``EXACT_PROGRAMS`` are built
without the options that let the compiler contract or reorder floating-point operations
(``exact_options``).

Build time is kept apart from run time: ``Programs.build`` compiles everything a run needs and
returns the seconds each program took, so a harness can report it separately.

Every kernel's by-value parameters are declared to PyOpenCL from the kernel's own argument
information (``declare_scalars``; the programs keep it, ``-cl-kernel-arg-info``), so that a
launch packs Python ints and floats straight into them: setting six arguments then costs
about 0.5 us on the host instead of 24 us through NumPy scalars.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from importlib import resources

import numpy as np
import pyopencl as cl

from backends.opencl.kernels.build_log import compiler_cause
from framework.toolkit import DeviceUnusableError

#: Program name -> kernel source files, concatenated in order.
PROGRAM_SOURCES: dict[str, tuple[str, ...]] = {
    "links": ("common.cl", "patch.cl", "refine.cl", "tree.cl", "recode.cl", "reduce.cl",
              "fast.cl"),
    "light": ("common.cl", "patch.cl", "atomics.cl", "ray.cl", "light.cl", "sparse.cl",
              "render.cl"),
    "scan_decision": ("scan.cl",),
    "scan_flag": ("scan.cl",),
    "scan_count": ("scan.cl",),
    "pose": ("common.cl", "pose.cl"),
}
#: Programs whose float64 results must equal the host's bit for bit (``exact_options``).
EXACT_PROGRAMS = frozenset({"pose"})
#: Build options that allow fused multiply-adds or value-changing rewrites; never passed to an
#: exact program.
INEXACT_OPTIONS = frozenset({"-cl-mad-enable", "-cl-fast-relaxed-math",
                             "-cl-unsafe-math-optimizations", "-cl-no-signed-zeros",
                             "-cl-finite-math-only", "-cl-denorms-are-zero"})
#: Extra defines per program.
PROGRAM_DEFINES: dict[str, tuple[str, ...]] = {
    "scan_decision": ("-DSCAN_DECISION",),
    "scan_flag": ("-DSCAN_FLAG",),
    "scan_count": ("-DSCAN_COUNT",),
}
#: The OpenCL C types of by-value kernel parameters, as the NumPy scalars they are packed as.
SCALAR_TYPES = {"char": np.int8, "uchar": np.uint8, "short": np.int16, "ushort": np.uint16,
                "int": np.int32, "uint": np.uint32, "long": np.int64, "ulong": np.uint64,
                "float": np.float32, "double": np.float64}
#: Build option that keeps each kernel's argument information.
ARG_INFO = "-cl-kernel-arg-info"


def declare_scalars(kernel: cl.Kernel) -> cl.Kernel:
    """Declares ``kernel``'s by-value parameter types (``SCALAR_TYPES``; buffers and local
    memory None) from its argument information; returns the kernel.

    Raises:
        TypeError: a by-value parameter of a type without a NumPy scalar (a vector or struct).
    """
    dtypes = []
    for index in range(kernel.num_args):
        qualifier = kernel.get_arg_info(index, cl.kernel_arg_info.ADDRESS_QUALIFIER)
        if qualifier != cl.kernel_arg_address_qualifier.PRIVATE:
            dtypes.append(None)
            continue
        name = kernel.get_arg_info(index, cl.kernel_arg_info.TYPE_NAME).strip()
        if name not in SCALAR_TYPES:
            raise TypeError(f"kernel {kernel.function_name!r} argument {index} is a {name!r} by "
                            f"value; launches pass only {sorted(SCALAR_TYPES)}")
        dtypes.append(SCALAR_TYPES[name])
    kernel.set_scalar_arg_dtypes(dtypes)
    return kernel


def kernel_source(files: tuple[str, ...]) -> str:
    """The concatenated text of ``files`` from this package's folder."""
    folder = resources.files("backends.opencl.kernels")
    return "\n".join((folder / name).read_text() for name in files)


@dataclass(frozen=True)
class DeviceFeatures:
    """What the device offers that changes the build.

    Attributes:
        int64_atomics: cl_khr_int64_base_atomics and cl_khr_int64_extended_atomics (64-bit
            atom_min for the IV write minimum in one pass).
        float_atomic_add: a native float add for the AR gather may exist: cl_ext_float_atomics
            and OpenCL C 3.0 (the compiled program says whether it has global fp32 add), or
            NVIDIA's platform (``nvidia_float_atomic_add``).
        correctly_rounded_sqrt: CL_FP_CORRECTLY_ROUNDED_DIVIDE_SQRT for float.
        fp64: cl_khr_fp64 (the bin search in double; ill-conditioned recode form factors are
            evaluated again in double).
        nvidia_float_atomic_add: NVIDIA's platform (its ``cl_nv_*`` extensions) without
            cl_ext_float_atomics: the float add is PTX ``red.global.add.f32`` inline, which
            NVIDIA's OpenCL compiler accepts.
    """

    int64_atomics: bool
    float_atomic_add: bool
    correctly_rounded_sqrt: bool
    fp64: bool
    nvidia_float_atomic_add: bool = False

    @classmethod
    def of(cls, device: cl.Device) -> DeviceFeatures:
        extensions = set(device.extensions.split())
        rounded = bool(device.single_fp_config & cl.device_fp_config.CORRECTLY_ROUNDED_DIVIDE_SQRT)
        return cls.from_extensions(extensions, _opencl_c_3(device), rounded)

    @classmethod
    def from_extensions(cls, extensions: set[str], opencl_c_3: bool,
                        correctly_rounded_sqrt: bool) -> DeviceFeatures:
        """The features of a device with these extension names."""
        ext_float = "cl_ext_float_atomics" in extensions and opencl_c_3
        nvidia = not ext_float and "cl_nv_device_attribute_query" in extensions
        return cls(
            int64_atomics={"cl_khr_int64_base_atomics",
                           "cl_khr_int64_extended_atomics"} <= extensions,
            float_atomic_add=ext_float or nvidia, correctly_rounded_sqrt=correctly_rounded_sqrt,
            fp64="cl_khr_fp64" in extensions, nvidia_float_atomic_add=nvidia)


def _opencl_c_3(device: cl.Device) -> bool:
    """Whether the device compiles OpenCL C 3.0 (its OpenCL C version string, e.g.
    ``OpenCL C 3.0 ...``)."""
    words = device.opencl_c_version.split()
    try:
        return float(words[2]) >= 3.0
    except (IndexError, ValueError):  # a malformed version string: treat as older
        return False


def build_options(features: DeviceFeatures, use_int64_atomics: bool,
                  use_float_atomic_add: bool, form_factor_double: bool,
                  bin_search_double: bool = False) -> tuple[str, ...]:
    """Options shared by every program: OpenCL C 1.2 (3.0 where cl_ext_float_atomics' add is
    used), correctly rounded divide and sqrt where offered, and the feature defines."""
    nvidia_add = use_float_atomic_add and features.nvidia_float_atomic_add
    cl3 = use_float_atomic_add and not nvidia_add
    options = ["-cl-std=CL3.0" if cl3 else "-cl-std=CL1.2"]
    if features.correctly_rounded_sqrt:
        options.append("-cl-fp32-correctly-rounded-divide-sqrt")
    flags = {"-DHAVE_INT64_ATOMICS": use_int64_atomics, "-DHAVE_FLOAT_ATOMIC_ADD": cl3,
             "-DHAVE_NV_FLOAT_ATOMIC_ADD": nvidia_add, "-DFORM_FACTOR_DOUBLE": form_factor_double,
             "-DBIN_SEARCH_DOUBLE": bin_search_double}
    options.extend(flag for flag, wanted in flags.items() if wanted)
    return tuple(options)


def exact_options(name: str, options: tuple[str, ...]) -> tuple[str, ...]:
    """``options`` for program ``name``: without ``INEXACT_OPTIONS`` for an exact program
    (``EXACT_PROGRAMS``), unchanged for the others."""
    if name not in EXACT_PROGRAMS:
        return options
    return tuple(option for option in options if option not in INEXACT_OPTIONS)


@dataclass
class BuiltProgram:
    """A built program, its kernels by name, the build log and the build time (s)."""

    program: cl.Program
    kernels: dict[str, cl.Kernel]
    log: str
    seconds: float


_BUILT: dict[tuple[cl.Context, str, tuple[str, ...]], BuiltProgram] = {}


def _build(context: cl.Context, name: str, options: tuple[str, ...]) -> BuiltProgram:
    source = kernel_source(PROGRAM_SOURCES[name])
    full_options = [*exact_options(name, options), *PROGRAM_DEFINES.get(name, ()), ARG_INFO]
    start = time.perf_counter()
    with warnings.catch_warnings():
        # A non-empty build log is kept in BuiltProgram.log, not printed.
        warnings.simplefilter("ignore", cl.CompilerWarning)
        try:
            program = cl.Program(context, source).build(options=full_options)
        except cl.RuntimeError as error:
            raise _build_failure(context, name, error) from error
    seconds = time.perf_counter() - start
    log = "\n".join(program.get_build_info(device, cl.program_build_info.LOG)
                    for device in context.devices)
    kernels = {kernel.function_name: declare_scalars(kernel) for kernel in program.all_kernels()}
    return BuiltProgram(program, kernels, log, seconds)


def _build_failure(context: cl.Context, name: str, error: cl.RuntimeError) -> Exception:
    """A failed build as one line that names the program, the device and the compiler's first
    line (``build_log.compiler_cause``); PyOpenCL's full message stays chained."""
    device = context.devices[0]
    cause = compiler_cause(str(error), device.platform.name.strip())
    return DeviceUnusableError(f"OpenCL program {name!r} does not build for "
                               f"{device.name.strip()}: {cause}")


def built_program(context: cl.Context, name: str, options: tuple[str, ...]) -> BuiltProgram:
    """The program ``name`` built for ``context`` with ``options`` (built on first use, then
    cached for the process; PyOpenCL's on-disk binary cache also applies).

    Raises:
        KeyError: unknown program name.
        DeviceUnusableError: the build failed: one line with the compiler's cause (PyOpenCL's
            error, with the whole build log, is its ``__cause__``).
    """
    key = (context, name, options)
    if key not in _BUILT:
        _BUILT[key] = _build(context, name, options)
    return _BUILT[key]


@dataclass
class Programs:
    """The backend's programs on one context, built lazily or all at once by ``build``."""

    context: cl.Context
    options: tuple[str, ...]
    build_seconds: dict[str, float] = field(default_factory=dict)

    def kernel(self, program: str, name: str) -> cl.Kernel:
        """Kernel ``name`` of ``program`` (builds the program on first use).

        Raises:
            KeyError: no such kernel in the program.
        """
        built = self._get(program)
        try:
            return built.kernels[name]
        except KeyError:
            raise KeyError(f"program {program!r} has no kernel {name!r}; "
                           f"it has {sorted(built.kernels)}") from None

    def new_kernel(self, program: str, name: str) -> cl.Kernel:
        """A new kernel object for ``name`` of ``program``, its arguments its own (a recorded
        launch sets them once and keeps them), its scalars declared (``declare_scalars``)."""
        self.kernel(program, name)  # the same KeyError for an unknown name
        return declare_scalars(cl.Kernel(self._get(program).program, name))

    def build(self, names: tuple[str, ...] | None = None) -> dict[str, float]:
        """Builds ``names`` (all programs by default) now; returns seconds per program built by
        this call (0 for programs already cached)."""
        seconds = {}
        for name in names or tuple(PROGRAM_SOURCES):
            cached = (self.context, name, self.options) in _BUILT
            built = self._get(name)
            seconds[name] = 0.0 if cached else built.seconds
        return seconds

    def log(self, program: str) -> str:
        """Build log of ``program`` (empty when the compiler said nothing)."""
        return self._get(program).log

    def _get(self, name: str) -> BuiltProgram:
        cached = (self.context, name, self.options) in _BUILT
        built = built_program(self.context, name, self.options)
        if not cached:
            self.build_seconds[name] = built.seconds
        return built
