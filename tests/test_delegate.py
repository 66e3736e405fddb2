"""``framework.core.delegate.delegate_stages``: forwarding stage methods and the mistakes it refuses."""

import types

import pytest

from backends.reference import ReferenceBackend
from framework.core.delegate import delegate_stages


def _module(**functions):
    return types.SimpleNamespace(__name__="fake", **functions)


def test_forwards_with_context_and_keeps_docstring():
    def oracle(tag, scene, queue):
        """Fake oracle."""
        return (tag, scene, queue)

    @delegate_stages(_module(oracle=oracle), "oracle", context=lambda self: (self.tag,))
    class Fake(ReferenceBackend):
        tag = "ctx"

    assert Fake("cpu").oracle("scene", "queue") == ("ctx", "scene", "queue")
    assert Fake.oracle.__doc__ == "Fake oracle."


def test_an_optional_stage_is_delegated_too():
    def render_display(*args):
        return args

    @delegate_stages(_module(render_display=render_display), "render_display")
    class Fake(ReferenceBackend):
        pass

    assert Fake("cpu").render_display("scene", "tree") == ("scene", "tree")


def test_refuses_a_name_that_is_not_a_stage():
    with pytest.raises(TypeError, match="not a Backend stage"):
        delegate_stages(_module(orcale=len), "orcale")(type("Fake", (ReferenceBackend,), {}))


def test_refuses_a_missing_function():
    with pytest.raises(TypeError, match="has no function 'gather'"):
        delegate_stages(_module(), "gather")(type("Fake", (ReferenceBackend,), {}))


def test_refuses_a_stage_the_class_defines():
    cls = type("Fake", (ReferenceBackend,), {"push": lambda self, *a: None})
    with pytest.raises(TypeError, match="defined in the class"):
        delegate_stages(_module(push=len), "push")(cls)


def test_first_party_backends_have_no_abstract_stage_left():
    from framework.core.registry import available_backends
    for cls in available_backends().values():
        assert not cls.__abstractmethods__, cls.__name__
