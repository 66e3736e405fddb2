"""Environment switches that choose between two forms of a backend's kernels.

A switch is a ``LINKBENCH_*`` variable with a fixed set of values; unset or empty, each device
kind has its own default (the form that has been gated and measured there). Every run records
the switches that were set (``framework.harness.measure.environment``) and reports name them, so a
figure can be traced to the code that made it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

from framework.core.errors import ConfigError

PREFIX = "LINKBENCH_"
_DECLARED: dict[str, "Switch"] = {}


@dataclass(frozen=True)
class Switch:
    """One environment switch.

    Args:
        variable: the environment variable, ``LINKBENCH_...``.
        choices: the values it may hold.
        defaults: the value used where it is unset, by device kind (``cpu``, ``gpu``, or a
            backend's own kind names such as ``cuda``); ``"*"`` for every other kind.
    """

    variable: str
    choices: tuple[str, ...]
    defaults: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        if not self.variable.startswith(PREFIX):
            raise ValueError(f"switch {self.variable!r} must start with {PREFIX}")
        stray = set(self.defaults.values()) - set(self.choices)
        if stray:
            raise ValueError(f"switch {self.variable}: defaults {sorted(stray)} not in {self.choices}")
        _DECLARED[self.variable] = self

    def value(self, kind: str = "*") -> str:
        """The switch's value on a device of ``kind``: the variable where set, else the default.

        Raises:
            ConfigError: the variable holds a value outside ``choices``.
        """
        forced = os.environ.get(self.variable, "").strip()
        if not forced:
            return self.defaults.get(kind, self.defaults.get("*", self.choices[0]))
        if forced not in self.choices:
            raise ConfigError("environment", self.variable, forced, " or ".join(self.choices))
        return forced


def switches_set() -> dict[str, str]:
    """The declared switches (of the backends imported so far) that are set in this process,
    by variable, as set (for run metadata)."""
    return {name: os.environ[name].strip() for name in sorted(_DECLARED)
            if os.environ.get(name, "").strip()}
