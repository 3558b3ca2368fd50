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
