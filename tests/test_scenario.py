"""Tests of closedchain.simulation.scenario: built-ins per robot.md, start states, files.

Expected values are robot.md's numbers and independent numpy kinematics (tip
velocities by central differences of the tip positions); bad scenario files
must give one clean :class:`ScenarioError` naming the file and the key.
"""

from __future__ import annotations

import math
import re
import textwrap

import numpy as np
import pytest

from closedchain.errors import ClosedChainError, ScenarioError
from closedchain.model import kinematics
from closedchain.params import default_parameters
from closedchain.simulation.scenario import (
    S1,
    S2,
    S3,
    get_scenario,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from closedchain.simulation.simulate import start_state

HOME = np.array([0.3, 0.1 * math.sqrt(3.0)])  # robot.md: centroid of the drives

S3_TOML = """\
[scenario]
name = "paper-as-file"
duration = 4.0

[start]
tcp_offset = [-0.06, -0.05]
angle_offsets_deg = [5, -4, -3, 2, 4, -3]

[controller]
[[controller.path]]
line = 0.06
[[controller.path]]
arc = 0.04
angle_deg = 90
[[controller.path]]
line = 0.06
[controller.timing]
start = 0.5
duration = 2.5
[[controller.prestress]]
t = 2.0
value = -10.0
"""


def tip_velocities_fd(arms, q, dq, h=1e-6):
    """Tip velocities by central differences of the numpy tip positions (error ~h^2)."""
    return (kinematics.tips(arms, q + h * dq) - kinematics.tips(arms, q - h * dq)) / (2 * h)


# --------------------------------------------------------------------------- built-ins
def test_builtin_scenarios_carry_robot_md_values():
    assert (S1.name, S1.duration, S1.torques, S1.controller) == ("free", 1.0, None, None)
    assert S1.start.tcp_velocity == (0.10, 0.05) and S1.start.tcp_offset == (0.0, 0.0)
    assert S1.start.angle_offsets_deg is None and S1.start.q is None
    assert (S2.name, S2.duration, S2.torques, S2.controller) == ("torque", 0.6,
                                                                 (0.2, -0.1, 0.05), None)
    assert S2.start.tcp_velocity == (0.0, 0.0)
    assert (S3.name, S3.duration, S3.torques) == ("paper", 4.0, None)
    assert S3.start.tcp_offset == (-0.06, -0.05)
    assert tuple(S3.start.angle_offsets_deg) == (5, -4, -3, 2, 4, -3)
    assert S3.start.tcp_velocity == (0.0, 0.0)
    c = S3.controller
    assert [dict(p) for p in c.path] == [{"line": 0.06}, {"arc": 0.04, "angle_deg": 90.0},
                                         {"line": 0.06}]
    assert c.timing == (0.5, 2.5)
    assert c.prestress == ((2.0, -10.0),)
    assert c.extra_outputs is None  # 3 arms: y3 = tau1 + tau2 + tau3 by default


@pytest.mark.parametrize(("name", "expected"), [
    ("free", S1), ("torque", S2), ("paper", S3), ("S1", S1), ("s2", S2), ("S3", S3),
    ("PAPER", S3),
])
def test_get_scenario_by_name_and_alias(name, expected):
    assert get_scenario(name) is expected


def test_unknown_scenario_name_suggests_a_close_one():
    with pytest.raises(ScenarioError, match=r"unknown scenario 'papr' \(did you mean 'paper'\?\)"):
        get_scenario("papr")


# --------------------------------------------------------------------------- start states
def test_s1_start_is_consistent_with_the_tcp_velocity():
    params = default_parameters()
    x0, p_s = start_state(params, S1)
    q, dq = x0[:6], x0[6:]
    np.testing.assert_allclose(p_s, HOME, atol=1e-15)
    np.testing.assert_allclose(kinematics.tips(params.arms, q), np.broadcast_to(HOME, (3, 2)),
                               atol=1e-15)  # IK then FK: round-off
    # every tip moves with (0.10, 0.05) m/s; FD truncation error ~h^2 |q'|^3 << 1e-8
    np.testing.assert_allclose(tip_velocities_fd(params.arms, q, dq),
                               np.broadcast_to([0.10, 0.05], (3, 2)), atol=1e-8)
    for i in range(3):  # elbow +1 on every arm (robot.md)
        assert math.sin(q[2 * i + 1] - q[2 * i]) > 0


def test_s3_start_is_ik_of_ps_plus_the_offsets():
    params = default_parameters()
    x0, p_s = start_state(params, S3)
    np.testing.assert_allclose(p_s, HOME + [-0.06, -0.05], atol=1e-15)
    q_ik = x0[:6] - np.deg2rad([5, -4, -3, 2, 4, -3])
    np.testing.assert_allclose(kinematics.tips(params.arms, q_ik),
                               np.broadcast_to(p_s, (3, 2)), atol=1e-15)
    for i in range(3):
        assert math.sin(q_ik[2 * i + 1] - q_ik[2 * i]) > 0
    np.testing.assert_array_equal(x0[6:], 0.0)
    # inconsistent: the tips are millimetres to centimetres apart
    tips = kinematics.tips(params.arms, x0[:6])
    assert np.min(np.linalg.norm(tips[:2] - tips[2], axis=1)) > 1e-3


def test_explicit_start_state_is_taken_as_given():
    params = default_parameters()
    q = kinematics.inverse_kinematics(params.arms, HOME + [0.01, 0.02])
    dq = kinematics.consistent_velocities(params.arms, q, (0.03, -0.02))
    sc = scenario_from_dict({"scenario": {"duration": 0.1},
                             "start": {"q": q.tolist(), "dq": dq.tolist()}})
    x0, p_s = start_state(params, sc)
    np.testing.assert_array_equal(x0, np.r_[q, dq])
    # the start TCP target is arm 1's tip
    np.testing.assert_allclose(p_s, HOME + [0.01, 0.02], atol=1e-15)


def test_explicit_start_of_the_wrong_size_is_refused():
    sc = scenario_from_dict({"scenario": {"duration": 0.1},
                             "start": {"q": [0.0] * 4, "dq": [0.0] * 4}})
    with pytest.raises(ScenarioError, match=r"start.q and start.dq need 6 entries"):
        start_state(default_parameters(), sc)


def test_angle_offsets_of_the_wrong_size_in_a_file_are_refused(tmp_path):
    f = tmp_path / "offsets.toml"
    f.write_text("[scenario]\nduration = 1.0\n[start]\nangle_offsets_deg = [1, 2, 3]\n")
    sc = load_scenario(f)
    with pytest.raises(ScenarioError, match=r"offsets.toml.*angle_offsets_deg needs 6 entries"):
        start_state(default_parameters(), sc)


# --------------------------------------------------------------------------- files
def test_s3_as_a_file_equals_the_builtin(tmp_path):
    f = tmp_path / "paper.toml"
    f.write_text(S3_TOML)
    sc = load_scenario(f)
    assert sc.name == "paper-as-file" and sc.source == str(f)
    assert (sc.duration, sc.torques) == (S3.duration, S3.torques)
    assert sc.start.tcp_offset == S3.start.tcp_offset
    assert tuple(sc.start.angle_offsets_deg) == tuple(S3.start.angle_offsets_deg)
    assert [dict(p) for p in sc.controller.path] == [dict(p) for p in S3.controller.path]
    assert sc.controller.timing == S3.controller.timing
    assert sc.controller.prestress == S3.controller.prestress
    assert get_scenario(str(f)) == sc  # a path is accepted where a name is
    params = default_parameters()
    np.testing.assert_array_equal(start_state(params, sc)[0], start_state(params, S3)[0])
    d = scenario_to_dict(sc)
    assert d["duration"] == 4.0 and d["controller"]["prestress"] == [{"t": 2.0, "value": -10.0}]


def test_torques_file_and_controller_options(tmp_path):
    f = tmp_path / "torque.toml"
    f.write_text("[scenario]\nduration = 0.6\n[input]\ntorques = [0.2, -0.1, 0.05]\n")
    sc = load_scenario(f)
    assert sc.torques == (0.2, -0.1, 0.05) and sc.controller is None
    sc = scenario_from_dict({
        "scenario": {"duration": 1.0},
        "controller": {"path": [{"line": 0.02, "heading_deg": 45}],
                       "tracking_poles": [-4.0, -6.0], "coupling_poles": -20.0,
                       "extra_outputs": [[1, 1, 1]],
                       "prestress": [{"t": 0.8, "value": 1.0}, {"t": 0.4, "value": -2.0}]},
    })
    c = sc.controller
    assert c.tracking_poles == (-4.0, -6.0) and c.coupling_poles == (-20.0,)
    assert c.extra_outputs == ((1.0, 1.0, 1.0),)
    assert c.prestress == ((0.4, -2.0), (0.8, 1.0))  # sorted by time
    assert c.timing == (0.5, 2.5)  # robot.md default time law


BAD_FILES = [
    # (file text, patterns the one message must contain)
    ("[scenario]\nduration = 1.0\n[start]\ntcp_ofset = [0.0, 0.0]\n",
     [r"unknown key 'start\.tcp_ofset' \(did you mean 'tcp_offset'\?\)"]),
    ("[scenario]\nduraton = 1.0\n",
     [r"unknown key 'scenario\.duraton' \(did you mean 'duration'\?\)",
      r"scenario\.duration: missing", r"2 problems"]),
    ("[scenarios]\nduration = 1.0\n",
     [r"unknown key 'scenarios' \(did you mean 'scenario'\?\)"]),
    ('[scenario]\nduration = "4"\n', [r"scenario\.duration: must be a number, got str"]),
    ("[scenario]\nduration = true\n", [r"scenario\.duration: must be a number, got bool"]),
    ("[scenario]\nname = \"x\"\n", [r"scenario\.duration: missing"]),
    ("[scenario]\nduration = -1.0\n", [r"scenario\.duration: must be > 0, got -1"]),
    ("[scenario]\nduration = 0\n", [r"scenario\.duration: must be > 0, got 0"]),
    ("[scenario]\nduration = 1.0\nname = \n", [r"TOML syntax error", r"line 3"]),
    ("[scenario]\nduration = 1.0\n[start]\ntcp_offset = [0.0, 0.0, 1.0]\n",
     [r"start\.tcp_offset: must have 2 entries, got 3"]),
    ("[scenario]\nduration = 1.0\n[start]\ntcp_velocity = [0.0, \"a\"]\n",
     [r"start\.tcp_velocity\[2\]: must be a number"]),
    ("[scenario]\nduration = 1.0\n[start]\nq = [0, 0, 0, 0, 0, 0]\n",
     [r"start: give both 'q' and 'dq'"]),
    ("[scenario]\nduration = 1.0\n[input]\ntorques = [1, 1, 1]\n"
     "[controller]\n[[controller.path]]\nline = 0.01\n",
     [r"input\.torques and \[controller\] exclude each other"]),
    ("[scenario]\nduration = 1.0\n[controller]\ntracking_poles = [5.0]\n"
     "[[controller.path]]\nline = 0.01\n",
     [r"controller\.tracking_poles\[1\]: must be < 0 \(a stable pole\)"]),
    ("[scenario]\nduration = 1.0\n[controller]\n[[controller.path]]\nline = 0.01\n"
     "[[controller.prestress]]\nt = 1.0\n",
     [r"controller\.prestress\[1\]: needs both 't' and 'value'"]),
    ("[scenario]\nduration = 1.0\n[controller]\n[[controller.path]]\nlin = 0.06\n",
     [r"path segment 1: needs exactly one of the keys 'line' or 'arc'"]),
    ("[scenario]\nduration = 1.0\n[controller]\n[[controller.path]]\nline = 0.06\n"
     "[[controller.path]]\nline = -0.06\n",
     [r"path segment 2: key 'line' \(length in m\) must be positive"]),
    ("[scenario]\nduration = 1.0\n[controller]\n[[controller.path]]\narc = 0.04\n",
     [r"path segment 1: an arc needs the key 'angle_deg'"]),
    ("[scenario]\nduration = 1.0\n[controller]\n[[controller.path]]\narc = 0.04\n"
     "angel_deg = 90\n",
     [r"path segment 1: unknown key 'angel_deg'"]),
    ("[scenario]\nduration = 1.0\n[controller]\n[[controller.path]]\nline = \"far\"\n",
     [r"path segment 1: key 'line' must be a finite number"]),
    ("[scenario]\nduration = 1.0\n[controller.timing]\nstart = -1.0\n",
     [r"controller\.timing\.start: must be >= 0"]),
]


@pytest.mark.parametrize(("text", "patterns"), BAD_FILES,
                         ids=[f"bad{i}" for i in range(len(BAD_FILES))])
def test_bad_scenario_file_gives_one_clean_message(tmp_path, text, patterns):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(f)
    msg = str(err.value)
    assert isinstance(err.value, ClosedChainError)
    assert str(f) in msg  # names the file
    assert "Traceback" not in msg
    for pat in patterns:
        assert re.search(pat, msg), (pat, msg)


def test_missing_scenario_file(tmp_path):
    f = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError, match=r"nope\.toml: scenario file not found"):
        load_scenario(f)
    with pytest.raises(ScenarioError, match=r"scenario file not found"):
        get_scenario(str(f))  # a .toml name is taken as a file


def test_syntax_error_reports_the_line(tmp_path):
    f = tmp_path / "syntax.toml"
    f.write_text(textwrap.dedent("""\
        [scenario]
        duration = 1.0

        [start
        tcp_offset = [0.0, 0.0]
        """))
    with pytest.raises(ScenarioError, match=r"syntax\.toml: TOML syntax error.*line 4"):
        load_scenario(f)


# --------------------------------------------------------------------------- file form
@pytest.mark.parametrize("name", ["free", "torque", "paper"])
def test_a_builtin_scenario_shown_as_a_file_reads_back_equal(name, tmp_path, capsys):
    """`closedchain scenario show NAME` prints the scenario-file layout; the file reads
    back to the same scenario and runs the same trajectory."""
    import tomllib

    import closedchain as cc
    from closedchain.cli import main
    from closedchain.simulation.scenario import get_scenario, load_scenario

    assert main(["scenario", "show", name]) == 0
    text = capsys.readouterr().out
    tomllib.loads(text)  # valid TOML
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    back, orig = load_scenario(path), get_scenario(name)
    for key in ("name", "duration", "start", "torques", "controller", "description"):
        assert getattr(back, key) == getattr(orig, key), key
    a = cc.simulate(str(path), dt=0.01)
    b = cc.simulate(name, dt=0.01)
    np.testing.assert_array_equal(a.q, b.q)
    # what `simulate NAME --out D` records: the same file form, under "scenario_file"
    assert b.summary()["scenario_file"] == tomllib.loads(text)
