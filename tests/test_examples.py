"""The examples run headless and print the hand-derived numbers of their docstrings."""

from __future__ import annotations

import importlib

import pytest


@pytest.mark.parametrize(
    ("module", "needles"),
    [
        ("closedchain.examples.pendulum", ["k* = 2", "dim N = 2 in 4"]),
        ("closedchain.examples.linear_chain", ["k* = 3"]),
    ],
)
def test_example_main(module, needles, capsys):
    importlib.import_module(module).main()
    out = capsys.readouterr().out
    for needle in needles:
        assert needle in out


def test_every_gallery_module_follows_the_contract():
    """What `closedchain simulate --example NAME` and the registry rely on (signatures only:
    each module's own test file checks its numbers)."""
    import inspect

    from closedchain.examples import GALLERY, load_example

    for name in GALLERY:
        module = load_example(name)
        assert module.NAME == name
        assert module.DESCRIPTION == GALLERY[name][1]
        for fn in ("system", "mechanism", "start", "run", "main"):
            assert callable(getattr(module, fn)), (name, fn)
        params = inspect.signature(module.run).parameters
        assert {"mech", "method", "rtol", "atol", "dt", "duration"} <= set(params), name
