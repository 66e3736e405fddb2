"""Whether an OpenCL device can work at all (``Backend.probe``): one tiny kernel built and run,
and the cause of a failure in one line.

A device can be listed by its platform and still be unable to build anything: PoCL's LLVM names
a CPU it does not know ``generic`` and then refuses it (``error: unknown target CPU 'generic'``,
on CPUs newer than that LLVM); a driver can be broken or its GPU busy. PyOpenCL's message for a
failed build starts with ``clBuildProgram failed: BUILD_PROGRAM_FAILURE`` three times and a
``Build on <device>`` header; ``kernels.build_log.compiler_cause`` keeps the first line of the
log under them.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from backends.opencl.device_runtime import NamedDevice, shared_context
from backends.opencl.kernels.build_log import compiler_cause
from framework.toolkit import DeviceUnusableError

PROBE_SOURCE = "kernel void probe(global int *values) { values[get_global_id(0)] += 1; }"
PROBE_ITEMS = 4


def error_cause(error: cl.Error, platform: str) -> str:
    """One line for any PyOpenCL error: a build's compiler cause, else the error's first line."""
    message = str(error)
    if getattr(error, "routine", "") in ("clBuildProgram", "clCompileProgram") or \
            "BUILD_PROGRAM_FAILURE" in message:
        return compiler_cause(message, platform)
    first = next((line.strip() for line in message.splitlines() if line.strip()), "")
    return f"{type(error).__name__}: {first or '(no message)'}"


def probe(named: NamedDevice) -> None:
    """Builds ``PROBE_SOURCE`` on ``named``'s shared context, runs it over ``PROBE_ITEMS`` ints
    and checks that each was incremented.

    Raises:
        DeviceUnusableError: the build, the launch or the copies failed (the cause in one line,
            ``error_cause``), or the kernel wrote other values than expected.
    """
    platform = named.device.platform.name.strip()
    host = np.arange(PROBE_ITEMS, dtype=np.int32)
    result = np.empty_like(host)
    try:
        context = shared_context(named.device)
        queue = cl.CommandQueue(context)
        program = cl.Program(context, PROBE_SOURCE).build()
        flags = cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR
        values = cl.Buffer(context, flags, hostbuf=host)
        program.probe(queue, (PROBE_ITEMS,), None, values)
        cl.enqueue_copy(queue, result, values)
        queue.finish()
    except cl.Error as error:
        raise DeviceUnusableError(error_cause(error, platform)) from error
    if not np.array_equal(result, host + 1):
        raise DeviceUnusableError(f"the probe kernel on {named.name} wrote {result.tolist()}, "
                                  f"expected {(host + 1).tolist()}")
