"""The backlash-free prestress policy (issue 10, part 1) against an independent optimum.

The prestress is internal, so along the same motion the torques are affine in it:
``tau(t; y3) = a(t) + b(t) y3``.  Two runs with fixed prestress (0, and 1 N m from the
start) give ``a`` and ``b`` at every sample; the test computes the policy's optimum from
them by hand (the clipped scalar of the smallest ``||tau||`` with ``s_i tau_i >=
margin``) and compares.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import closedchain as cc
from closedchain.errors import SimulationError
from closedchain.feedback.prestress import PrestressPolicy
from closedchain.simulation.scenario import S3, scenario_from_dict

MARGIN = 0.5
SIGNS = (-1.0, -1.0, -1.0)


def _with(controller_changes: dict) -> cc.Scenario:
    return dataclasses.replace(S3, controller=dataclasses.replace(S3.controller,
                                                                  **controller_changes))


def _optimum(a: np.ndarray, b: np.ndarray, signs: np.ndarray, margin: float) -> np.ndarray:
    """Per sample: argmin ||a + b y|| subject to s_i (a_i + b_i y) >= margin (by hand)."""
    out = np.empty(a.shape[0])
    for k in range(a.shape[0]):
        lo, hi = -np.inf, np.inf
        for ai, bi, si in zip(a[k], b[k], signs, strict=True):
            if si * bi > 0:
                lo = max(lo, (margin - si * ai) / (si * bi))
            elif si * bi < 0:
                hi = min(hi, (margin - si * ai) / (si * bi))
        assert lo <= hi, "the margin is reachable all along S3"
        out[k] = min(max(-(a[k] @ b[k]) / (b[k] @ b[k]), lo), hi)
    return out


@pytest.fixture(scope="module")
def runs():
    policy = cc.simulate(_with({"prestress_policy": PrestressPolicy(MARGIN, SIGNS)}))
    free = cc.simulate(S3, prestress=False)
    one = cc.simulate(_with({"prestress": ((0.0, 1.0),)}))
    return policy, free, one


def test_the_policy_is_the_independent_optimum_and_keeps_the_margin(runs):
    policy, free, one = runs
    a, b = free.tau, one.tau - free.tau
    np.testing.assert_allclose(b.sum(axis=1), 1.0, atol=1e-9)  # y3 = sum tau moved by 1
    want = _optimum(a, b, np.array(SIGNS), MARGIN)
    np.testing.assert_allclose(policy.tau.sum(axis=1), want, rtol=0, atol=1e-5)
    np.testing.assert_allclose(policy.y3, policy.tau.sum(axis=1), rtol=0, atol=1e-12)
    assert np.min(np.array(SIGNS) * policy.tau) >= MARGIN - 1e-9  # every drive, every sample
    assert np.max(np.abs(policy.q - free.q)) <= 1e-8  # the prestress is internal


def test_the_summary_compares_with_the_constant_prestress(runs):
    policy, free, _ = runs
    rep = policy.summary()["prestress_policy"]
    assert rep["min_signed_torque"] == pytest.approx(MARGIN, abs=1e-9)
    assert rep["infeasible_from_s"] is None
    # the constant prestress meeting the same margin, from the free run's a and the
    # sensitivity b (sum b = 1: every torque moves by b_i y3)
    c = rep["constant_prestress"]
    assert c is not None and c < 0
    assert rep["peak_abs_torque"] <= rep["peak_abs_torque_constant"] + 1e-9


def test_an_unreachable_margin_is_reported_or_stops_a_strict_run():
    # drive 1 positive, drives 2 and 3 negative by 5 N m: y3 moves all three the same way
    # (b_i > 0), so no prestress separates them by that much
    scen = _with({"prestress_policy": PrestressPolicy(5.0, (1.0, -1.0, -1.0))})
    res = cc.simulate(scen)
    note = [n for n in res.settings["notes"] if "no prestress keeps every drive" in n]
    assert note and "best margin there" in note[0]
    rep = res.summary()["prestress_policy"]
    assert rep["infeasible_from_s"] is not None and rep["constant_prestress"] is None
    # where the margin cannot be met, the policy takes the best achievable one: no other
    # prestress does better at the first such sample (checked on a fine grid of y3)
    k = int(np.searchsorted(res.t, rep["infeasible_from_s"]))
    tau0 = res.trajectory.samples.driven["tau0"][k]
    g = res.trajectory.samples.driven["dtau_dy3"][k]
    grid = np.linspace(-30.0, 30.0, 60001)
    best = np.max(np.min((tau0 + np.outer(grid, g)) * np.array([1.0, -1.0, -1.0]), axis=1))
    assert rep["best_margin_there"] >= best - 1e-3
    strict = _with({"prestress_policy": PrestressPolicy(5.0, (1.0, -1.0, -1.0), strict=True)})
    with pytest.raises(SimulationError, match="no prestress keeps every drive") as info:
        cc.simulate(strict)
    partial = info.value.partial.summary()  # what the CLI writes to summary.json
    assert partial["status"] == "failed" and "no prestress keeps" in partial["error"]


def test_the_policy_is_read_from_a_scenario_file():
    doc = {"scenario": {"name": "p", "duration": 1.0},
           "controller": {"path": [{"line": 0.02}],
                          "prestress_policy": {"kind": "backlash-free", "margin": 0.3,
                                               "signs": [-1, -1, -1]}}}
    sc = scenario_from_dict(doc, source="p.toml")
    assert sc.controller.prestress_policy == PrestressPolicy(0.3, (-1.0, -1.0, -1.0))
    bad = {**doc, "controller": {**doc["controller"],
                                 "prestress_policy": {"margin": 0.3, "signs": [2, 1, 1]}}}
    with pytest.raises(cc.errors.ScenarioError,
                       match=r"(?s)p.toml.*controller.prestress_policy.signs"):
        scenario_from_dict(bad, source="p.toml")


def test_several_redundant_drives_solve_the_qp_exactly():
    """Four arms, two extra outputs: at sampled times the policy's torques against an
    independent numerical solution of the same QP (scipy's SLSQP) from the samples'
    tau = tau0 + G y; the margin holds everywhere and the motion is the unprestressed
    one."""
    from scipy.optimize import minimize

    params = cc.default_parameters(4)
    spec = {"scenario": {"name": "four", "duration": 0.6},
            "start": {"tcp_offset": [-0.06, -0.05]},
            "controller": {"path": [{"line": 0.03}], "timing": {"start": 0.1, "duration": 0.4},
                           "extra_outputs": [[1, 1, 1, 1], [1, -1, 1, -1]],
                           "prestress_policy": {"margin": 0.3, "signs": [-1, -1, -1, -1]}}}
    res = cc.simulate(scenario_from_dict(spec), params)
    free_spec = {**spec, "controller": {k: v for k, v in spec["controller"].items()
                                        if k != "prestress_policy"}}
    free = cc.simulate(scenario_from_dict(free_spec), params, prestress=False)
    signs = -np.ones(4)
    assert np.min(res.tau * signs) >= 0.3 - 1e-9
    assert np.max(np.abs(res.q - free.q)) <= 1e-8
    d = res.trajectory.samples.driven
    for k in range(0, res.t.size, 20):
        tau0 = d["tau0"][k]
        g = d["dtau_dy3"][k].reshape(2, 4).T
        cons = {"type": "ineq", "fun": lambda y, tau0=tau0, g=g: signs * (tau0 + g @ y) - 0.3}
        ref = minimize(lambda y, tau0=tau0, g=g: np.sum((tau0 + g @ y) ** 2), np.zeros(2),
                       constraints=[cons], method="SLSQP", options={"ftol": 1e-14})
        assert ref.success
        np.testing.assert_allclose(res.tau[k], tau0 + g @ ref.x, rtol=0, atol=1e-5)
