"""The cause of a failed OpenCL build in one line, from PyOpenCL's message.

PyOpenCL's ``RuntimeError`` for a failed build reads ``clBuildProgram failed:
BUILD_PROGRAM_FAILURE`` three times (its own wrapping of one error), then ``Build on <device>``,
then the compiler's log, then the options and where the source was saved. Only the log says
what went wrong; its first line is the cause.
"""

from __future__ import annotations

import re

#: Lines of PyOpenCL's build-failure message that are its own wrapping, not the compiler's.
WRAPPING = ("clBuildProgram failed", "clCompileProgram failed", "Build on <", "(options:",
            "(source saved as")
UNKNOWN_CPU = re.compile(r"unknown target CPU '([^']*)'")


def compiler_cause(message: str, platform: str) -> str:
    """The cause of a failed build in one line: the first line of ``message`` (PyOpenCL's
    ``RuntimeError`` text) that is not PyOpenCL's wrapping (``WRAPPING``). LLVM's ``unknown
    target CPU`` reads as what it means for ``platform`` (the platform's name)."""
    lines = [line.strip() for line in message.splitlines()]
    found = next((line for line in lines if line and not line.startswith(WRAPPING)),
                 lines[0] if lines else "(no message)")
    unknown = UNKNOWN_CPU.search(found)
    if unknown:
        who = "PoCL" if "portable computing language" in platform.lower() else platform
        return (f"{who} cannot compile for this CPU: LLVM reports unknown target CPU "
                f"'{unknown.group(1)}'")
    return found
