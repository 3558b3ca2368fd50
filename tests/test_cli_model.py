"""Tests of ``closedchain model`` and ``closedchain analyze`` (issue 2 item 7, issue 3 item 3).

The printed model is compared with the hand-derived two-link equations (M_i,
C_i) and the closure constraints of eq. (10); the analysis report with the
hand results of the constraint dynamics algorithm (robot.md: k* = 2, dim N = 4);
bad parameter files with the rule each breaks.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
import tomli_w
from sympy.parsing.sympy_parser import (
    implicit_multiplication,
    parse_expr,
    standard_transformations,
)

from closedchain.cli import main
from closedchain.params import default_parameters, save_parameters

SRC = Path(__file__).resolve().parents[1] / "src"

NAMES = "q1 q2 dq1 dq2 r0x r0y l1 l2 m1 m2 Th1 Th2 me"
SYM = dict(zip(NAMES.split(), sp.symbols(NAMES, real=True), strict=True))
q1, q2, dq1, dq2, l1, l2, m1, m2, Th1, Th2, me = (
    SYM[k] for k in "q1 q2 dq1 dq2 l1 l2 m1 m2 Th1 Th2 me".split()
)

# the hand formulas (derived in tests/test_model.py::hand_arm)
HAND_M = sp.Matrix(
    [
        [Th1 + l1**2 * (m1 / 4 + m2 + me), l1 * l2 * (m2 / 2 + me) * sp.cos(q1 - q2)],
        [l1 * l2 * (m2 / 2 + me) * sp.cos(q1 - q2), Th2 + l2**2 * (m2 / 4 + me)],
    ]
)
HAND_C = l1 * l2 * (m2 / 2 + me) * sp.sin(q1 - q2) * sp.Matrix([dq2**2, -(dq1**2)])


def run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def params_file(tmp_path: Path, n_arms: int) -> Path:
    path = tmp_path / f"robot{n_arms}.toml"
    save_parameters(default_parameters(n_arms), path)
    return path


def same_expression(a: sp.Expr, b: sp.Expr) -> bool:
    """Equal as functions: exact simplification of the difference, plus a numeric spot check."""
    diff = sp.simplify(sp.expand_trig(a - b))
    rng = np.random.default_rng(0)
    free = sorted((a - b).free_symbols, key=str)
    val = (a - b).subs({s: float(rng.uniform(0.1, 1.0)) for s in free})
    return diff == 0 and abs(float(val)) < 1e-12


# ----------------------------------------------------------------- a tiny LaTeX reader
def _group(s: str, i: int) -> tuple[str, int]:
    """The brace group starting at s[i] == '{' and the index after it."""
    assert s[i] == "{", s[i:]
    depth = 0
    for j in range(i, len(s)):
        depth += {"{": 1, "}": -1}.get(s[j], 0)
        if depth == 0:
            return s[i + 1 : j], j + 1
    raise ValueError("unbalanced braces")


def _latex_to_text(s: str) -> str:
    out, i = [], 0
    while i < len(s):
        if s.startswith(r"\frac", i):
            num, i = _group(s, i + 5)
            den, i = _group(s, i)
            out.append(f"(({_latex_to_text(num)})/({_latex_to_text(den)}))")
        elif m := re.match(r"\\(cos|sin)", s[i:]):
            arg, i = _group(s, i + len(m.group(0)))
            out.append(f" {m.group(1)}({_latex_to_text(arg)})")
        elif s.startswith(r"\left", i) or s.startswith(r"\right", i):
            i += 5 if s.startswith(r"\left", i) else 6
        elif s[i] == "_" and s[i + 1] == "{":
            sub, i = _group(s, i + 1)
            out.append(_latex_to_text(sub).replace(" ", "_"))
        elif s[i] == "^" and s[i + 1] == "{":
            sup, i = _group(s, i + 1)
            out.append(f"**({_latex_to_text(sup)})")
        else:
            out.append(s[i])
            i += 1
    return "".join(out)


def latex_matrix(tex: str) -> sp.Matrix:
    """Read sympy's ``\\left[\\begin{matrix}...\\end{matrix}\\right]`` back into sympy."""
    body = tex.strip()
    body = body.removeprefix(r"\left[\begin{matrix}").removesuffix(r"\end{matrix}\right]")
    # the paper's notation (robot.md / paper eq. 1-8) back to the arm's symbol names
    for tex_name, name in ((r"\Theta_{i1}", "Th1"), (r"\Theta_{i2}", "Th2"),
                           (r"\dot q_{i1}", "dq1"), (r"\dot q_{i2}", "dq2"),
                           ("q_{i1}", "q1"), ("q_{i2}", "q2"), ("l_{i1}", "l1"),
                           ("l_{i2}", "l2"), ("m_{i1}", "m1"), ("m_{i2}", "m2"),
                           ("m_{ie}", "me")):
        body = body.replace(tex_name, f" {name} ")
    rows = []
    for row in body.split(r"\\"):
        rows.append([
            parse_expr(_latex_to_text(cell), local_dict=SYM,
                       transformations=(*standard_transformations, implicit_multiplication))
            for cell in row.split("&")
        ])
    return sp.Matrix(rows)


# ----------------------------------------------------------------- model
def test_model_json_equations_and_dimensions(capsys):
    rc, out, err = run(capsys, "model", "--format", "json")
    assert rc == 0 and err == ""
    doc = json.loads(out)
    arm = doc["arm"]
    M = sp.Matrix([[sp.sympify(e, locals=SYM) for e in row] for row in arm["M_i"]])
    C = sp.Matrix([[sp.sympify(e, locals=SYM) for e in row] for row in arm["C_i"]])
    for i in range(2):
        assert same_expression(C[i, 0], HAND_C[i])
        for j in range(2):
            assert same_expression(M[i, j], HAND_M[i, j]), (i, j, M[i, j])
    assert doc["dimensions"] == {"n_arms": 3, "coordinates": 6, "fictitious_inputs": 4,
                                 "inputs": 3, "constraints": 4, "state": 12}
    assert doc["names"]["fictitious_inputs"] == ["F1x", "F1y", "F2x", "F2y"]
    assert doc["names"]["inputs"] == ["tau1", "tau2", "tau3"]
    # eq. (10): c1 = x-coordinate of r_1e - r_3e, with each arm's own parameter symbols
    arm_syms = {f"{n}_{i}": sp.Symbol(f"{n}_{i}", real=True)
                for n in ("l1", "l2", "r0x", "r0y") for i in (1, 2, 3)}
    arm_syms.update({f"q{i}{j}": sp.Symbol(f"q{i}{j}", real=True) for i in (1, 2, 3)
                     for j in (1, 2)})
    c = [sp.sympify(e, locals=arm_syms) for e in doc["constraints"]]
    assert len(c) == 4
    s = arm_syms

    def tip(i, f, r0):
        return s[f"{r0}_{i}"] + s[f"l1_{i}"] * f(s[f"q{i}1"]) + s[f"l2_{i}"] * f(s[f"q{i}2"])

    expected = [tip(1, sp.cos, "r0x") - tip(3, sp.cos, "r0x"),
                tip(1, sp.sin, "r0y") - tip(3, sp.sin, "r0y"),
                tip(2, sp.cos, "r0x") - tip(3, sp.cos, "r0x"),
                tip(2, sp.sin, "r0y") - tip(3, sp.sin, "r0y")]
    for got, want in zip(c, expected, strict=True):
        assert sp.expand(got - want) == 0


@pytest.mark.parametrize(("n_arms", "state", "constraints"), [(2, 8, 2), (4, 16, 6)])
def test_model_json_dimensions_other_arm_counts(capsys, tmp_path, n_arms, state, constraints):
    path = params_file(tmp_path, n_arms)
    rc, out, _ = run(capsys, "model", "--format", "json", "--params", str(path))
    assert rc == 0
    dims = json.loads(out)["dimensions"]
    assert dims == {"n_arms": n_arms, "coordinates": 2 * n_arms,
                    "fictitious_inputs": constraints, "inputs": n_arms,
                    "constraints": constraints, "state": state}


def test_model_latex_contains_the_mass_matrix_and_C(capsys):
    rc, out, err = run(capsys, "model", "--format", "latex")
    assert rc == 0 and err == ""
    line = next(ln for ln in out.splitlines() if ln.startswith("M_i = "))
    M = latex_matrix(line.removeprefix("M_i = "))
    assert M.shape == (2, 2)
    for i in range(2):
        for j in range(2):
            assert same_expression(M[i, j], HAND_M[i, j]), (i, j, M[i, j])
    line = next(ln for ln in out.splitlines() if ln.startswith("C_i = "))
    C = latex_matrix(line.removeprefix("C_i = "))
    assert C.shape == (2, 1)
    assert all(same_expression(C[i, 0], HAND_C[i]) for i in range(2))
    heads = ("c_{1} =", "c_{2} =", "c_{3} =", "c_{4} =")
    assert sum(ln.startswith(heads) for ln in out.splitlines()) == 4


def test_model_text_contains_the_mass_matrix(capsys):
    rc, out, err = run(capsys, "model")
    assert rc == 0 and err == ""
    block = out.split("M_i =", 1)[1].split("C_i =", 1)[0]
    # the pretty-printed 2x2 matrix holds both inertias and the coupling term cos(q1 - q2)
    # twice (M12 = M21); the exact entries are checked on the JSON and LaTeX forms above
    assert "Th1" in block and "Th2" in block
    assert block.count("cos(q1 - q2)") == 2
    assert "coordinates 6, fictitious_inputs 4, inputs 3, constraints 4, state 12" in out


# ----------------------------------------------------------------- analyze
def test_analyze_json_contract(capsys):
    rc, out, err = run(capsys, "analyze", "--format", "json")
    assert rc == 0 and err == ""
    rep = json.loads(out)
    expected = {"state_dim": 12, "n_constraints": 4, "n_fictitious_inputs": 4, "n_inputs": 3,
                "k_star": 2, "n_restrictions": 8, "manifold_dim": 4, "dof": 2, "regular": True}
    assert {k: rep[k] for k in expected} == expected
    assert len(rep["steps"]) == 3
    assert [s["n_new_restrictions"] for s in rep["steps"]] == [4, 4, 0]
    assert [s["rank_MB"] for s in rep["steps"]] == [None, 0, 4]


@pytest.mark.parametrize(("n_arms", "state_dim"), [(2, 8), (4, 16)])
def test_analyze_json_other_arm_counts(capsys, tmp_path, n_arms, state_dim):
    path = params_file(tmp_path, n_arms)
    rc, out, _ = run(capsys, "analyze", "--format", "json", "--params", str(path))
    assert rc == 0
    rep = json.loads(out)
    nc = 2 * (n_arms - 1)
    assert (rep["state_dim"], rep["n_constraints"], rep["n_inputs"]) == (state_dim, nc, n_arms)
    assert (rep["k_star"], rep["n_restrictions"]) == (2, 2 * nc)
    assert (rep["manifold_dim"], rep["dof"], rep["regular"]) == (4, 2, True)


def test_analyze_text_one_line_per_step(capsys):
    rc, out, _ = run(capsys, "analyze")
    assert rc == 0
    steps = [ln for ln in out.splitlines() if ln.strip().startswith("step ")]
    assert len(steps) == 3
    assert "dim N = 4 in 12" in out


@pytest.mark.parametrize("command", ["model", "analyze"])
def test_help_has_an_example(capsys, command):
    rc, out, _ = run(capsys, command, "--help")
    assert rc == 0
    assert "example" in out and f"closedchain {command}" in out


# ----------------------------------------------------------------- bad parameter files
def _valid() -> dict:
    from closedchain.params import dumps_parameters

    return tomllib.loads(dumps_parameters(default_parameters(3)))


def _write(path: Path, data: dict) -> None:
    path.write_text(tomli_w.dumps(data))


def _case(name: str, tmp_path: Path) -> tuple[Path, list[str]]:
    """Write the bad file of case ``name``; return its path and what the message must name."""
    path = tmp_path / f"{name}.toml"
    d = _valid()
    arms = d["robot"]["arms"]
    if name == "missing":
        return path, ["not found"]
    if name == "syntax":
        path.write_text("[robot]\ntcp_mass = = 0.5\n")
        return path, ["TOML syntax error", "line 2"]
    if name == "unknown-key":
        d["robot"]["tcp_mas"] = 0.5
        _write(path, d)
        return path, ["robot.tcp_mas", "did you mean 'tcp_mass'"]
    if name == "wrong-type":
        arms[1]["masses"] = "heavy"
        _write(path, d)
        return path, ["robot.arms[2].masses", "list of 2 numbers", "'heavy'"]
    if name == "non-positive-length":
        arms[0]["lengths"] = [0.25, -0.35]
        _write(path, d)
        return path, ["robot.arms[1].lengths", "positive", "-0.35"]
    if name == "one-arm":
        d["robot"]["arms"] = arms[:1]
        _write(path, d)
        return path, ["robot.arms", "at least 2 arms"]
    if name == "elbow-0":
        arms[2]["elbow"] = 0
        _write(path, d)
        return path, ["robot.arms[3].elbow", "1 or -1", "got 0"]
    if name == "unreachable-home":
        d["robot"]["home"] = [0.3, -0.18]  # 0.35 m from A1 and A2, 0.70 m > 0.6 m from A3
        _write(path, d)
        return path, ["robot.home", "out of reach", "arm 3"]
    raise AssertionError(name)


BAD_CASES = ["missing", "syntax", "unknown-key", "wrong-type", "non-positive-length",
             "one-arm", "elbow-0", "unreachable-home"]


@pytest.mark.parametrize("command", ["model", "analyze"])
@pytest.mark.parametrize("case", BAD_CASES)
def test_bad_parameter_file(capsys, tmp_path, command, case):
    path, must_name = _case(case, tmp_path)
    rc, out, err = run(capsys, command, "--params", str(path))
    assert rc == 2
    assert out == ""
    assert "Traceback" not in err
    assert err.startswith("closedchain: error: ") and str(path) in err
    for text in must_name:
        assert text in err, (text, err)
    assert len(err.strip().splitlines()) <= 3  # the headline and the one problem


def test_subprocess_bad_file_and_good_run(tmp_path):
    """The real entry point: exit codes, and never a traceback on stderr."""
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    env.pop("CLOSEDCHAIN_DEBUG", None)
    path, must_name = _case("elbow-0", tmp_path)
    bad = subprocess.run([sys.executable, "-m", "closedchain.cli", "analyze", "--params",
                          str(path)], capture_output=True, text=True, env=env, timeout=120)
    assert bad.returncode == 2
    assert "Traceback" not in bad.stderr
    assert all(t in bad.stderr for t in must_name)
    good = subprocess.run([sys.executable, "-m", "closedchain.cli", "analyze", "--format",
                           "json"], capture_output=True, text=True, env=env, timeout=120)
    assert good.returncode == 0, good.stderr
    assert "Traceback" not in good.stderr
    rep = json.loads(good.stdout)
    assert (rep["k_star"], rep["manifold_dim"], rep["state_dim"]) == (2, 4, 12)
