"""Stage methods that call a backend module's function of the same name.

Most backends keep each stage in a module (``linkgen.oracle``, ``light.gather``, ...) and their
``Backend`` class only forwards to it. ``delegate_stages`` writes those forwarding methods once,
here, instead of in every backend::

    @delegate_stages(linkgen, "oracle", "scan", "refine")
    @delegate_stages(light, "gather", "push", context=lambda self: (self.runtime,))
    class MyBackend(Backend): ...

Each generated method calls ``module.<stage>(*context(self), *args, **kwargs)`` and carries the
function's docstring. A method the class defines itself is never replaced, and a name that is not
one of ``Backend``'s methods (its abstract stages, or an optional one such as ``render_display``)
is refused, so a typo cannot pass silently.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from types import ModuleType
from typing import Any, TypeVar

from framework.core.stages import Backend

B = TypeVar("B", bound=type[Backend])
Context = Callable[[Any], tuple]


def _no_context(_backend: Any) -> tuple:
    return ()


def _backend_methods() -> set[str]:
    """Public instance methods of ``Backend``: the abstract stages and the optional ones."""
    return {name for name, value in vars(Backend).items()
            if not name.startswith("_") and callable(value)}


def _forward(function: Callable[..., Any], context: Context, name: str,
             owner: type) -> Callable[..., Any]:
    def method(self, *args, **kwargs):
        return function(*context(self), *args, **kwargs)
    method.__name__ = name
    method.__qualname__ = f"{owner.__qualname__}.{name}"
    method.__doc__ = function.__doc__
    method.__wrapped__ = function
    return method


def delegate_stages(module: ModuleType, *stages: str,
                    context: Context = _no_context) -> Callable[[B], B]:
    """Class decorator: each of ``stages`` becomes a method forwarding to ``module.<stage>``.

    Args:
        module: the backend's module holding one function per stage.
        stages: names of ``Backend`` methods (e.g. ``"oracle"``, ``"gather"``,
            ``"render_display"``).
        context: ``context(self)`` gives leading arguments passed before the stage's own (e.g.
            an OpenCL runtime); by default none.

    Raises:
        TypeError: a name is not a method of ``Backend``, the module lacks it, or the class
            already defines it.
    """
    def decorate(cls: B) -> B:
        allowed = _backend_methods()
        for name in stages:
            if name not in allowed:
                raise TypeError(f"{cls.__name__}: {name!r} is not a Backend stage; expected one "
                                f"of {sorted(allowed)}")
            if name in vars(cls):
                raise TypeError(f"{cls.__name__}.{name} is defined in the class and delegated "
                                f"to {module.__name__}; keep one")
            function = getattr(module, name, None)
            if not callable(function):
                raise TypeError(f"{cls.__name__}: {module.__name__} has no function {name!r}")
            setattr(cls, name, _forward(function, context, name, cls))
        abc.update_abstractmethods(cls)
        return cls
    return decorate
