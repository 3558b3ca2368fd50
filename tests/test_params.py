"""Tests of closedchain.params: defaults, vector layout, TOML round trip, validation."""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from closedchain.errors import ParameterError
from closedchain.model.kinematics import reach_margin
from closedchain.params import (
    ArmParameters,
    ControllerParameters,
    RobotParameters,
    default_parameters,
    dumps_parameters,
    load_parameters,
    parameters_from_dict,
    parameters_to_dict,
    save_parameters,
)

SQRT3 = math.sqrt(3.0)

# The example file of spec/robot.md, verbatim.
ROBOT_MD_EXAMPLE = """\
[robot]
tcp_mass = 0.5                 # m_e, split evenly over the arms

[[robot.arms]]                 # one table per arm, in order 1, 2, 3, ...
base = [0.0, 0.0]              # r_i0
lengths = [0.25, 0.35]         # [l_i1, l_i2]
masses = [1.2, 0.6]            # [m_i1, m_i2]
# inertias = [0.00625, 0.006125]  # [Θ_i1, Θ_i2]; default m·l²/12
# elbow = 1                    # σ_i, +1 or -1; default +1

[[robot.arms]]
base = [0.6, 0.0]
lengths = [0.25, 0.35]
masses = [1.2, 0.6]

[[robot.arms]]
base = [0.3, 0.5196152422706632]
lengths = [0.25, 0.35]
masses = [1.2, 0.6]
"""

# A valid file in which every test below changes one thing.
VALID = """\
[robot]
tcp_mass = 0.5

[[robot.arms]]
base = [0.0, 0.0]
lengths = [0.25, 0.35]
masses = [1.2, 0.6]

[[robot.arms]]
base = [0.6, 0.0]
lengths = [0.25, 0.35]
masses = [1.2, 0.6]

[[robot.arms]]
base = [0.3, 0.5196152422706632]
lengths = [0.25, 0.35]
masses = [1.2, 0.6]
"""

ARM2_LENGTHS = "base = [0.6, 0.0]\nlengths = [0.25, 0.35]"


def edit(old: str, new: str, text: str = VALID) -> str:
    """``text`` with the first ``old`` replaced by ``new`` (which must occur)."""
    assert old in text
    return text.replace(old, new, 1)


def write(tmp_path: Path, text: str, name: str = "robot.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def load_error(tmp_path: Path, text: str) -> str:
    """Load ``text`` from a file; it must fail with a ParameterError naming the file."""
    path = write(tmp_path, text)
    with pytest.raises(ParameterError) as info:
        load_parameters(path)
    assert isinstance(info.value, ValueError)
    message = str(info.value)
    assert message.startswith(str(path) + ":"), message
    return message


# --------------------------------------------------------------------------- defaults


def test_defaults_match_robot_md() -> None:
    p = default_parameters()
    assert p.n_arms == 3
    assert [a.base for a in p.arms] == [(0.0, 0.0), (0.6, 0.0), (0.3, 0.3 * SQRT3)]
    for arm in p.arms:
        assert arm.lengths == (0.25, 0.35)
        assert arm.masses == (1.2, 0.6)
        assert arm.inertias == (1.2 * 0.25**2 / 12, 0.6 * 0.35**2 / 12)
        assert arm.elbow == 1
    assert p.tcp_mass == 0.5
    assert p.arm_tcp_mass() == 0.5 / 3
    assert p.home is None
    assert p.home_position == pytest.approx((0.3, 0.1 * SQRT3), abs=1e-16)
    assert p.controller == ControllerParameters((-25.0, -25.0), (-5.0, -5.0))
    assert p.source is None


def test_robot_md_example_file_gives_the_defaults(tmp_path: Path) -> None:
    loaded = load_parameters(write(tmp_path, ROBOT_MD_EXAMPLE))
    assert loaded.source == str(tmp_path / "robot.toml")
    # robot.md prints 0.3*sqrt(3) one ulp above the correctly rounded value
    np.testing.assert_allclose(loaded.vector(), default_parameters().vector(), rtol=1e-15)
    assert loaded.arms[0] == default_parameters().arms[0]
    assert loaded.arms[2].inertias == (1.2 * 0.25**2 / 12, 0.6 * 0.35**2 / 12)


def test_default_two_arms_is_the_five_bar() -> None:
    p = default_parameters(2)
    assert [a.base for a in p.arms] == [(0.0, 0.0), (0.6, 0.0)]
    assert p.home == (0.3, 0.25)
    assert p.home_position == (0.3, 0.25)
    assert p.arm_tcp_mass() == 0.25


@pytest.mark.parametrize("n", [4, 5, 8])
def test_default_more_arms_on_the_circumcircle(n: int) -> None:
    p = default_parameters(n)
    assert p.n_arms == n
    assert p.arms[0].base == (0.0, 0.0)
    centre = np.array([0.3, 0.1 * SQRT3])
    bases = np.array([a.base for a in p.arms])
    np.testing.assert_allclose(np.hypot(*(bases - centre).T), 0.6 / SQRT3, rtol=1e-14)
    angles = np.unwrap(np.arctan2(*(bases - centre).T[::-1]))
    np.testing.assert_allclose(np.diff(angles), 2 * np.pi / n, rtol=1e-12)  # counter-clockwise
    assert p.home is None
    np.testing.assert_allclose(p.home_position, centre, atol=1e-15)
    assert all(reach_margin(a, p.home_position) > 0 for a in p.arms)
    assert all(a.lengths == (0.25, 0.35) and a.masses == (1.2, 0.6) for a in p.arms)


@pytest.mark.parametrize("n", [1, 0, 2.0, True])
def test_default_needs_two_or_more_arms(n: object) -> None:
    with pytest.raises(ParameterError, match="n_arms must be an integer >= 2"):
        default_parameters(n)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- vector


def test_vector_layout() -> None:
    arms = (
        ArmParameters((1.0, 2.0), (0.3, 0.4), (5.0, 6.0), (7.0, 8.0), elbow=-1),
        ArmParameters((1.5, 2.0), (0.31, 0.41), (5.1, 6.1), (7.1, 8.1)),
    )
    p = RobotParameters(arms=arms, tcp_mass=0.6, home=(1.2, 2.3))
    v = p.vector()
    assert v.shape == (18,)
    assert v.dtype == np.float64
    assert v.tolist() == [
        1.0, 2.0, 0.3, 0.4, 5.0, 6.0, 7.0, 8.0, 0.3,
        1.5, 2.0, 0.31, 0.41, 5.1, 6.1, 7.1, 8.1, 0.3,
    ]  # fmt: skip


def test_vector_of_defaults() -> None:
    rows = default_parameters().vector().reshape(3, 9)
    th = [1.2 * 0.25**2 / 12, 0.6 * 0.35**2 / 12]
    assert rows[2].tolist() == [0.3, 0.3 * SQRT3, 0.25, 0.35, 1.2, 0.6, *th, 0.5 / 3]


# --------------------------------------------------------------------------- round trip


def awkward(n: int) -> RobotParameters:
    """A robot of ``n`` arms whose every float needs all 17 significant digits."""
    base = default_parameters(n)
    arms = tuple(
        ArmParameters(
            base=(a.base[0] + (0.1 + 0.2) * 1e-3, a.base[1] - 1 / 3 * 1e-3 * (i + 1)),
            lengths=(0.25 + 1 / 3 * 1e-7, 0.35 - (0.1 + 0.2) * 1e-9),
            masses=(1 / 3, 0.1 + 0.2),
            inertias=(3e-12, 2 / 3 * 1e-5),  # an exponent (and within the magnitude range)
            elbow=1 if i % 2 == 0 else -1,
        )
        for i, a in enumerate(base.arms)
    )
    home = (base.home_position[0] + 1 / 7 * 1e-3, base.home_position[1] - 1 / 3 * 1e-3)
    controller = ControllerParameters(coupling_poles=(-1 / 3, -(0.1 + 0.2)), tracking_poles=(-7.1,))
    return RobotParameters(arms=arms, tcp_mass=1 / 3, home=home, controller=controller)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_round_trip_is_exact(tmp_path: Path, n: int) -> None:
    p = awkward(n)
    path = tmp_path / "p.toml"
    save_parameters(p, path)
    q = load_parameters(path)
    assert q == p
    assert q.vector().tobytes() == p.vector().tobytes()
    assert q.home == p.home and q.controller == p.controller
    assert q.source == str(path)
    assert [a.elbow for a in q.arms] == [1, -1, 1, -1][:n]


@pytest.mark.parametrize("n", [2, 3, 4])
def test_round_trip_of_defaults_keeps_home_unset(tmp_path: Path, n: int) -> None:
    p = default_parameters(n)
    save_parameters(p, tmp_path / "d.toml")
    q = load_parameters(tmp_path / "d.toml")
    assert q == p
    assert q.home == p.home  # None stays None, (0.3, 0.25) stays explicit
    assert parameters_from_dict(parameters_to_dict(p)) == p


def test_saved_file_has_inertias_and_elbow_explicitly(tmp_path: Path) -> None:
    save_parameters(default_parameters(), tmp_path / "d.toml")
    data = tomllib.loads((tmp_path / "d.toml").read_text(encoding="utf-8"))
    assert set(data) == {"robot", "controller"}
    assert "home" not in data["robot"]
    for arm in data["robot"]["arms"]:
        assert arm["inertias"] == [1.2 * 0.25**2 / 12, 0.6 * 0.35**2 / 12]
        assert arm["elbow"] == 1
    assert data["controller"] == {"coupling_poles": [-25.0, -25.0], "tracking_poles": [-5.0, -5.0]}


def test_dumps_is_the_saved_text(tmp_path: Path) -> None:
    p = awkward(3)
    save_parameters(p, tmp_path / "a.toml")
    assert (tmp_path / "a.toml").read_text(encoding="utf-8") == dumps_parameters(p)
    assert "0.30000000000000004" in dumps_parameters(p)
    assert "3e-12" in dumps_parameters(p)


# --------------------------------------------------------------------------- atomic save


def test_save_replaces_an_existing_file_without_leftovers(tmp_path: Path) -> None:
    path = write(tmp_path, "old contents\n", "p.toml")
    save_parameters(default_parameters(), path)
    assert os.listdir(tmp_path) == ["p.toml"]
    assert load_parameters(path) == default_parameters()


def test_save_leaves_original_untouched_when_serialisation_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write(tmp_path, "original\n", "p.toml")

    def boom(*args: object, **kwargs: object) -> str:
        raise RuntimeError("serialisation failed")

    monkeypatch.setattr(tomli_w, "dumps", boom)
    with pytest.raises(RuntimeError, match="serialisation failed"):
        save_parameters(default_parameters(), path)
    assert path.read_text(encoding="utf-8") == "original\n"
    assert os.listdir(tmp_path) == ["p.toml"]


def test_save_leaves_original_untouched_when_the_move_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write(tmp_path, "original\n", "p.toml")

    def boom(src: object, dst: object) -> None:
        raise OSError("disk on fire")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk on fire"):
        save_parameters(default_parameters(), path)
    assert path.read_text(encoding="utf-8") == "original\n"
    assert os.listdir(tmp_path) == ["p.toml"]


# --------------------------------------------------------------------------- file errors


def test_missing_file_names_the_path(tmp_path: Path) -> None:
    path = tmp_path / "nowhere.toml"
    with pytest.raises(ParameterError) as info:
        load_parameters(path)
    assert isinstance(info.value, ValueError)
    assert str(info.value) == f"{path}: parameter file not found"


def test_directory_is_not_a_parameter_file(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="is a directory"):
        load_parameters(tmp_path)


def test_toml_syntax_error_has_the_line_number(tmp_path: Path) -> None:
    message = load_error(tmp_path, "[robot]\ntcp_mass = 0.5\n[[robot.arms]\nbase = [0, 0]\n")
    assert "TOML syntax error" in message
    assert "(at line 3, column 13)" in message


def test_toml_syntax_error_line_of_a_bad_value(tmp_path: Path) -> None:
    message = load_error(tmp_path, edit("tcp_mass = 0.5", "tcp_mass = = 0.5"))
    assert "TOML syntax error" in message and "(at line 2, column 12)" in message


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "bin.toml"
    path.write_bytes(b"[robot]\ntcp_mass = 0.5 # \xff\n")
    with pytest.raises(ParameterError, match="not a UTF-8 text file"):
        load_parameters(path)


# --------------------------------------------------------------------------- unknown keys


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        (
            ARM2_LENGTHS,
            "base = [0.6, 0.0]\nlenghts = [0.25, 0.35]",
            "unknown key 'robot.arms[2].lenghts' (did you mean 'lengths'?)",
        ),
        (
            "tcp_mass = 0.5",
            "tcp_mas = 0.5",
            "unknown key 'robot.tcp_mas' (did you mean 'tcp_mass'?)",
        ),
        (
            "[robot]",
            "[robot]\nhomee = [0.3, 0.2]",
            "unknown key 'robot.homee' (did you mean 'home'?)",
        ),
        (
            "[robot]",
            "[controler]\ncoupling_poles = -25\n[robot]",
            "unknown key 'controler' (did you mean 'controller'?)",
        ),
        (
            "[robot]",
            "[controller]\ntracking_pole = -5\n[robot]",
            "unknown key 'controller.tracking_pole' (did you mean 'tracking_poles'?)",
        ),
        (
            "[robot]",
            "[robot]\ncolour = 'red'",
            "unknown key 'robot.colour' (allowed: tcp_mass, home, arms)",
        ),
        (
            "masses = [1.2, 0.6]\n",
            "masses = [1.2, 0.6]\nelbw = 1\n",
            "unknown key 'robot.arms[1].elbw' (did you mean 'elbow'?)",
        ),
    ],
)
def test_unknown_key_with_suggestion(tmp_path: Path, old: str, new: str, expected: str) -> None:
    assert expected in load_error(tmp_path, edit(old, new))


# --------------------------------------------------------------------------- wrong types


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        (
            "tcp_mass = 0.5",
            'tcp_mass = "0.5"',
            "robot.tcp_mass: must be a non-negative number (>= 0), got the string '0.5'",
        ),
        (
            "tcp_mass = 0.5",
            "tcp_mass = true",
            "robot.tcp_mass: must be a non-negative number (>= 0), got the boolean true "
            "(booleans are not numbers)",
        ),
        (
            ARM2_LENGTHS,
            "base = [0.6, 0.0]\nlengths = [0.25]",
            "robot.arms[2].lengths: must be a list of 2 numbers [l_i1, l_i2], got a list of 1 item",
        ),
        (
            ARM2_LENGTHS,
            "base = [0.6, 0.0]\nlengths = [0.25, 0.35, 0.1]",
            "robot.arms[2].lengths: must be a list of 2 numbers [l_i1, l_i2], got a list of 3",
        ),
        (
            "masses = [1.2, 0.6]",
            "masses = [1.2, false]",
            "robot.arms[1].masses: second entry must be a positive number (> 0), "
            "got the boolean false (booleans are not numbers)",
        ),
        (
            "base = [0.0, 0.0]",
            'base = ["0", 0.0]',
            "robot.arms[1].base: first entry must be a finite real number, got the string '0'",
        ),
        (
            "base = [0.0, 0.0]",
            "base = 0.0",
            "robot.arms[1].base: must be a list of 2 numbers [x, y], got 0.0",
        ),
        (
            "masses = [1.2, 0.6]",
            "masses = {m1 = 1.2, m2 = 0.6}",
            "robot.arms[1].masses: must be a list of 2 numbers [m_i1, m_i2], got a table",
        ),
        (
            "[robot]",
            "[robot]\nhome = [0.3]",
            "robot.home: must be a list of 2 numbers [x, y], got a list of 1 item",
        ),
    ],
)
def test_wrong_type(tmp_path: Path, old: str, new: str, expected: str) -> None:
    assert expected in load_error(tmp_path, edit(old, new))


def test_arms_must_be_an_array_of_tables(tmp_path: Path) -> None:
    text = "[robot]\ntcp_mass = 0.5\n[robot.arms]\nbase = [0.0, 0.0]\n"
    message = load_error(tmp_path, text)
    assert "robot.arms: must be an array of tables (one [[robot.arms]] per arm), got a table" in (
        message
    )


def test_robot_and_controller_must_be_tables(tmp_path: Path) -> None:
    message = load_error(tmp_path, "robot = 1\ncontroller = [-25.0]\n")
    assert "robot: must be a table ([robot]), got 1" in message
    assert "controller: must be a table ([controller]), got a list of 1 item" in message


def test_ints_are_accepted_as_floats(tmp_path: Path) -> None:
    text = edit("tcp_mass = 0.5", "tcp_mass = 1", VALID.replace("[0.0, 0.0]", "[0, 0]"))
    text = edit("[1.2, 0.6]", "[2, 1]", text)
    p = load_parameters(write(tmp_path, edit("[0.3, 0.5196152422706632]", "[0.3, 0.5]", text)))
    assert p.arms[0].base == (0.0, 0.0) and type(p.arms[0].base[0]) is float
    assert p.arms[0].masses == (2.0, 1.0) and type(p.arms[0].masses[0]) is float
    assert p.tcp_mass == 1.0 and type(p.tcp_mass) is float
    assert p.arms[0].inertias == (2.0 * 0.25**2 / 12, 1.0 * 0.35**2 / 12)


# --------------------------------------------------------------------------- value rules


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        (
            ARM2_LENGTHS,
            "base = [0.6, 0.0]\nlengths = [0.25, 0.0]",
            "robot.arms[2].lengths: second entry must be a positive number (> 0), got 0.0",
        ),
        (
            ARM2_LENGTHS,
            "base = [0.6, 0.0]\nlengths = [-0.25, 0.35]",
            "robot.arms[2].lengths: first entry must be a positive number (> 0), got -0.25",
        ),
        (
            "masses = [1.2, 0.6]",
            "masses = [0, 0.6]",
            "robot.arms[1].masses: first entry must be a positive number (> 0), got 0.0",
        ),
        (
            "masses = [1.2, 0.6]",
            "masses = [1.2, 0.6]\ninertias = [0.01, -1e-3]",
            "robot.arms[1].inertias: second entry must be a positive number (> 0), got -0.001",
        ),
        (
            "tcp_mass = 0.5",
            "tcp_mass = -0.5",
            "robot.tcp_mass: must be a non-negative number (>= 0), got -0.5",
        ),
    ],
)
def test_non_positive_values(tmp_path: Path, old: str, new: str, expected: str) -> None:
    assert expected in load_error(tmp_path, edit(old, new))


def test_zero_tcp_mass_is_allowed(tmp_path: Path) -> None:
    p = load_parameters(write(tmp_path, edit("tcp_mass = 0.5", "tcp_mass = 0")))
    assert p.tcp_mass == 0.0 and p.arm_tcp_mass() == 0.0


def test_tcp_mass_defaults_to_half_a_kilogram(tmp_path: Path) -> None:
    assert load_parameters(write(tmp_path, edit("tcp_mass = 0.5\n", ""))).tcp_mass == 0.5


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        (
            ARM2_LENGTHS,
            "base = [0.6, 0.0]\nlengths = [inf, 0.35]",
            "robot.arms[2].lengths: first entry must be a positive number (> 0), "
            "got the non-finite value inf",
        ),
        (
            "base = [0.0, 0.0]",
            "base = [nan, 0.0]",
            "robot.arms[1].base: first entry must be a finite real number, "
            "got the non-finite value nan",
        ),
        (
            "[robot]",
            "[robot]\nhome = [0.3, -inf]",
            "robot.home: second entry must be a finite real number, got the non-finite value -inf",
        ),
        (
            "tcp_mass = 0.5",
            "tcp_mass = nan",
            "robot.tcp_mass: must be a non-negative number (>= 0), got the non-finite value nan",
        ),
    ],
)
def test_non_finite_numbers(tmp_path: Path, old: str, new: str, expected: str) -> None:
    assert expected in load_error(tmp_path, edit(old, new))


@pytest.mark.parametrize("n_tables", [0, 1])
def test_fewer_than_two_arms(tmp_path: Path, n_tables: int) -> None:
    head, *arms = VALID.split("[[robot.arms]]")
    text = "[[robot.arms]]".join([head, *arms[:n_tables]])
    message = load_error(tmp_path, text)
    assert (
        f"robot.arms: at least 2 arms are required (one [[robot.arms]] table each), got {n_tables}"
        in (message)
    )


@pytest.mark.parametrize(
    ("value", "got"),
    [("0", "got 0"), ("2", "got 2"), ("1.0", "got 1.0"), ("true", "got the boolean true")],
)
def test_elbow_must_be_plus_or_minus_one(tmp_path: Path, value: str, got: str) -> None:
    text = edit("masses = [1.2, 0.6]\n", f"masses = [1.2, 0.6]\nelbow = {value}\n")
    message = load_error(tmp_path, text)
    assert f"robot.arms[1].elbow: must be the integer 1 or -1, {got}" in message


def test_elbow_minus_one_is_kept(tmp_path: Path) -> None:
    text = edit("masses = [1.2, 0.6]\n", "masses = [1.2, 0.6]\nelbow = -1\n")
    assert [a.elbow for a in load_parameters(write(tmp_path, text)).arms] == [-1, 1, 1]


@pytest.mark.parametrize("key", ["base", "lengths", "masses"])
def test_missing_required_arm_key(tmp_path: Path, key: str) -> None:
    lines = VALID.splitlines(keepends=True)
    index = max(i for i, line in enumerate(lines) if line.startswith(key))  # arm 3's
    text = "".join(lines[:index] + lines[index + 1 :])
    assert f"robot.arms[3].{key}: required key is missing" in load_error(tmp_path, text)


def test_missing_robot_table(tmp_path: Path) -> None:
    message = load_error(tmp_path, "[controller]\ncoupling_poles = -25.0\n")
    assert "robot: required table [robot] is missing" in message


def test_unreachable_home_names_arm_and_distance(tmp_path: Path) -> None:
    message = load_error(tmp_path, edit("[robot]", "[robot]\nhome = [0.0, 0.55]"))
    # arm 1 at (0, 0) is 0.55 away: reachable; arm 2 at (0.6, 0) is sqrt(0.36 + 0.3025) away
    assert "arm 1" not in message
    assert (
        "robot.home: the home position (0.0, 0.55) is out of reach of arm 2: its distance "
        f"{math.hypot(0.6, 0.55):.6g} m from the base (0.6, 0) must lie strictly between "
        "|l_21 - l_22| = 0.1 m and l_21 + l_22 = 0.6 m"
    ) in message
    assert "arm 3" not in message  # (0.3, 0.52) is 0.3 away from (0, 0.55)


def test_home_too_close_to_a_base(tmp_path: Path) -> None:
    message = load_error(tmp_path, edit("[robot]", "[robot]\nhome = [0.05, 0.0]"))
    assert "is out of reach of arm 1: its distance 0.05 m" in message


def test_unreachable_centroid_is_reported_as_such(tmp_path: Path) -> None:
    text = edit("base = [0.6, 0.0]", "base = [2.0, 0.0]")
    message = load_error(tmp_path, text)
    assert "robot.home: the home position (0.766667, 0.173205) (the centroid of the bases" in (
        message
    )
    assert "out of reach of arm 1" in message and "out of reach of arm 2" in message


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (
            "5.0",
            "controller.coupling_poles: the pole must be a negative real number (< 0), got 5.0",
        ),
        (
            "[-25.0, 0.0]",
            "controller.coupling_poles: pole 2 of 2 must be a negative real number (< 0), got 0.0",
        ),
        (
            '["-25+3j"]',
            "controller.coupling_poles: the pole must be a negative real number (< 0), "
            "got the string '-25+3j'",
        ),
        ("[]", "controller.coupling_poles: must list at least one pole, got an empty list"),
        ("nan", "the pole must be a negative real number (< 0), got the non-finite value nan"),
        (
            "'fast'",
            "controller.coupling_poles: must be a negative real number or a list of them, "
            "got the string 'fast'",
        ),
    ],
)
def test_poles_must_be_negative_real(tmp_path: Path, value: str, expected: str) -> None:
    text = VALID + f"\n[controller]\ncoupling_poles = {value}\n"
    assert expected in load_error(tmp_path, text)


def test_tracking_poles_checked_too(tmp_path: Path) -> None:
    text = VALID + "\n[controller]\ntracking_poles = [-5, 1]\n"
    assert "controller.tracking_poles: pole 2 of 2 must be a negative real number" in load_error(
        tmp_path, text
    )


def test_controller_table(tmp_path: Path) -> None:
    text = VALID + "\n[controller]\ncoupling_poles = -30\ntracking_poles = [-4, -6]\n"
    p = load_parameters(write(tmp_path, text))
    assert p.controller.coupling_poles == (-30.0,)
    assert p.controller.tracking_poles == (-4.0, -6.0)
    assert ControllerParameters(coupling_poles=-30.0).coupling_poles == (-30.0,)  # type: ignore[arg-type]


def test_all_problems_of_a_file_in_one_message(tmp_path: Path) -> None:
    text = edit("tcp_mass = 0.5", "tcp_mass = -1")
    text = edit(ARM2_LENGTHS, "base = [0.6, 0.0]\nlenghts = [0.25, 0.35]", text)
    path = write(tmp_path, text)
    with pytest.raises(ParameterError) as info:
        load_parameters(path)
    lines = str(info.value).splitlines()
    assert lines[0] == f"{path}: 3 problems in the parameters:"
    assert lines[1:] == [
        "  - robot.tcp_mass: must be a non-negative number (>= 0), got -1.0",
        "  - unknown key 'robot.arms[2].lenghts' (did you mean 'lengths'?)",
        "  - robot.arms[2].lengths: required key is missing",
    ]


def test_two_problems_in_different_tables(tmp_path: Path) -> None:
    text = edit("masses = [1.2, 0.6]", "masses = [1.2, -0.6]")
    text += "\n[controller]\ntracking_poles = 0\n"
    message = load_error(tmp_path, text)
    assert message.splitlines()[0].endswith(": 2 problems in the parameters:")
    assert "robot.arms[1].masses: second entry must be a positive number (> 0), got -0.6" in message
    assert "controller.tracking_poles: the pole must be a negative real number" in message


def test_from_dict_default_source() -> None:
    with pytest.raises(ParameterError) as info:
        parameters_from_dict({})
    assert str(info.value).startswith("<dict>: 1 problem in the parameters:")


# --------------------------------------------------------------------------- direct construction


def test_arm_parameters_are_validated_and_normalised() -> None:
    arm = ArmParameters(base=[0, 1], lengths=[1, 2], masses=(3, 6))  # type: ignore[arg-type]
    assert arm.base == (0.0, 1.0) and arm.inertias == (3 * 1**2 / 12, 6 * 2**2 / 12)
    with pytest.raises(ParameterError) as info:
        ArmParameters((0.0, 0.0), (0.25, -0.35), (1.2, 0.6), elbow=3)
    message = str(info.value)
    assert message.startswith("<ArmParameters>: 2 problems")
    assert "lengths: second entry must be a positive number (> 0), got -0.35" in message
    assert "elbow: must be the integer 1 or -1, got 3" in message


def test_with_changes_revalidates() -> None:
    p = load_parameters_default_source()
    q = p.with_changes(tcp_mass=0.9)
    assert q.tcp_mass == 0.9 and q.arms == p.arms and q.source == "robot.toml"
    assert p.tcp_mass == 0.5  # frozen original unchanged
    with pytest.raises(ParameterError) as info:
        p.with_changes(home=(0.3, 2.0))
    message = str(info.value)
    assert message.startswith("robot.toml: 3 problems")
    assert "robot.home: the home position (0.3, 2.0) is out of reach of arm 1" in message
    with pytest.raises(ParameterError, match="at least 2 arms are required"):
        p.with_changes(arms=p.arms[:1])
    with pytest.raises(ParameterError, match="robot.tcp_mass: must be a non-negative number"):
        p.with_changes(tcp_mass=-1.0)


def load_parameters_default_source() -> RobotParameters:
    return RobotParameters(arms=default_parameters().arms, source="robot.toml")


def test_source_is_not_compared() -> None:
    assert load_parameters_default_source() == default_parameters()
