"""An OpenCL compiler that fails every build, as PoCL's does on a CPU its LLVM does not know.

``install`` replaces ``pyopencl.Program.build`` by one that raises exactly what PyOpenCL raises
there (pocl-binary-distribution 3.0, LLVM 14, on an AMD EPYC of family 26): a
``pyopencl.RuntimeError`` of routine ``clBuildProgram``, code -11, whose message is PyOpenCL's
wrapping (``clBuildProgram failed: BUILD_PROGRAM_FAILURE`` three times, the ``Build on``
header) around the log ``error: unknown target CPU 'generic'``. ``SITECUSTOMIZE`` is a
``sitecustomize.py`` that installs it in a ``linkbench`` subprocess.
"""

from __future__ import annotations

WRAPPED = " - ".join(["clBuildProgram failed: BUILD_PROGRAM_FAILURE"] * 3)
MESSAGE = (f"{WRAPPED}\n\nBuild on <pyopencl.Device 'pthread-AMD EPYC' on 'Portable Computing "
           "Language' at 0x55d0c0ffee00>:\n\nerror: unknown target CPU 'generic'\n"
           "Device pthread-AMD EPYC failed to build the program, log: error: unknown target "
           "CPU 'generic'\n(options: -I pyopencl/cl)")
#: What ``framework.core.probe`` reports for the device (``build_log.compiler_cause``).
CAUSE = "PoCL cannot compile for this CPU: LLVM reports unknown target CPU 'generic'"
SITECUSTOMIZE = "import tests.broken_opencl\ntests.broken_opencl.install()\n"


def failing_build(self, *args, **kwargs):
    """``pyopencl.Program.build`` of a compiler that does not know the CPU: always raises."""
    import pyopencl as cl

    raise cl.RuntimeError(cl._cl._ErrorRecord(msg=MESSAGE, code=-11, routine="clBuildProgram"))


def install(monkeypatch=None) -> None:
    """Makes every OpenCL build fail (through ``monkeypatch`` where given, undone after the
    test; else for the rest of the process) and drops the probes' verdicts and the built
    programs, so that nothing built before hides the failure."""
    import pyopencl as cl

    from backends.opencl.kernels import programs
    from framework.core import probe

    if monkeypatch is None:
        cl.Program.build = failing_build
        programs._BUILT.clear()
    else:
        monkeypatch.setattr(cl.Program, "build", failing_build)
        monkeypatch.setattr(programs, "_BUILT", {})
    probe.forget()
