"""Tests of scenario files (teleop_drake.builders.scenario) and the scripted schedules (teleop_drake.blocks.scripted_targets)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from teleop_drake.blocks.scripted_targets import minimum_jerk, scheduled_offset
from teleop_drake.builders.scenario import (
    Scenario,
    TargetMove,
    load_scenario,
    scenario_to_dict,
    validate_scenario,
)
from teleop_drake.common.errors import UserError
from teleop_drake.maths.compliance import BalancerConfig
from teleop_drake.robot.model import REPO_ROOT

SCENARIO_FILES = sorted((REPO_ROOT / "scenarios").glob("*.yaml"))


def _write(tmp_path: Path, text: str) -> str:
    path = tmp_path / "scenario.yaml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=[p.stem for p in SCENARIO_FILES])
def test_every_scenario_file_loads(path):
    """Every scenarios/*.yaml loads, by name and by path, into a Scenario with a positive duration."""
    by_name = load_scenario(path.stem)
    by_path = load_scenario(str(path))
    assert isinstance(by_name, Scenario)
    assert scenario_to_dict(by_name) == scenario_to_dict(by_path)
    assert by_name.duration_s > 0


def test_scenario_files_exist():
    """The repository ships the standing scenario and several others."""
    assert "stand" in {p.stem for p in SCENARIO_FILES}
    assert len(SCENARIO_FILES) >= 5


def test_balancer_section_is_read(tmp_path):
    """A `balancer:` section sets the balancer's fields."""
    scenario = load_scenario(_write(tmp_path, "balancer:\n  f_min_N: 40.0\n  qp_solver: clarabel\n"))
    assert scenario.balancer.f_min_N == 40.0
    assert scenario.balancer.qp_solver == "clarabel"


def test_plant_section_is_read(tmp_path):
    """A `plant:` section sets the plant's fields."""
    assert load_scenario(_write(tmp_path, "plant:\n  time_step: 0.002\n")).plant.time_step == 0.002


def test_fields_override_defaults(tmp_path):
    """A file need only say what differs: given fields are read, the others keep their defaults."""
    scenario = load_scenario(
        _write(
            tmp_path,
            "name: custom\nduration_s: 2.5\nstance:\n  left_foot: {y_m: 0.12, cop_x_max_m: 0.09}\n"
            "target_moves:\n  - {target: left_hand, start_s: 0.2, duration_s: 0.5, offset_m: [0.0, 0.1, 0.0]}\n",
        )
    )
    default = Scenario()
    assert scenario.name == "custom" and scenario.duration_s == 2.5
    assert scenario.stance.left_foot.y_m == 0.12 and scenario.stance.left_foot.cop_x_max_m == 0.09
    assert scenario.stance.left_foot.cop_x_min_m == default.stance.left_foot.cop_x_min_m
    assert scenario.stance.right_foot == default.stance.right_foot
    assert scenario.target_moves == [TargetMove("left_hand", 0.2, 0.5, [0.0, 0.1, 0.0])]
    assert scenario.controller == default.controller


def test_unknown_field_is_named(tmp_path):
    """An unknown field, at the top or nested, raises UserError naming it."""
    with pytest.raises(UserError, match="bogus_field"):
        load_scenario(_write(tmp_path, "name: x\nbogus_field: 1\n"))
    with pytest.raises(UserError, match="heel_m"):
        load_scenario(_write(tmp_path, "stance:\n  right_foot: {heel_m: 0.1}\n"))


def test_mistyped_field_raises_user_error(tmp_path):
    """A string where a float belongs raises UserError (not a raw parser exception) naming the file."""
    path = _write(tmp_path, "name: x\nduration_s: fast\n")
    with pytest.raises(UserError, match="scenario.yaml"):
        load_scenario(path)


def test_mistyped_field_is_named(tmp_path):
    """A string where a float belongs raises UserError naming the field."""
    with pytest.raises(UserError, match="duration_s"):
        load_scenario(_write(tmp_path, "name: x\nduration_s: fast\n"))


@pytest.mark.parametrize("axis", ["x", "y"])
def test_zero_area_cop_rectangle(tmp_path, axis):
    """A CoP rectangle with max = min raises UserError naming the foot and the field."""
    text = f"stance:\n  right_foot: {{cop_{axis}_min_m: 0.02, cop_{axis}_max_m: 0.02}}\n"
    with pytest.raises(UserError, match=rf"stance\.right_foot\.cop_{axis}_max_m"):
        load_scenario(_write(tmp_path, text))


def test_unknown_target_is_named(tmp_path):
    """A target move of an unknown target raises UserError naming the field and the known targets."""
    text = "target_moves:\n  - {target: head, offset_m: [0.0, 0.0, 0.1]}\n"
    with pytest.raises(UserError, match=r"target_moves\[0\]\.target") as info:
        load_scenario(_write(tmp_path, text))
    for name in ("com", "right_hand", "left_hand", "head"):
        assert name in str(info.value)


def test_unknown_scenario_lists_known_names():
    """An unknown scenario name raises UserError listing every scenario in scenarios/."""
    with pytest.raises(UserError, match="no_such_scenario") as info:
        load_scenario("no_such_scenario")
    for path in SCENARIO_FILES:
        assert path.stem in str(info.value)


def test_missing_scenario_file(tmp_path):
    """A path to a missing YAML file raises UserError naming it."""
    with pytest.raises(UserError, match="missing.yaml"):
        load_scenario(str(tmp_path / "missing.yaml"))


# ----------------------------------------------------------------------------- schedules


def test_minimum_jerk_profile():
    """The minimum-jerk profile goes from 0 at 0 to 1 at 1, monotonically, symmetric about (1/2, 1/2),
    with zero slope at both ends and clamped outside [0, 1]."""
    assert minimum_jerk(0.0) == 0.0
    assert minimum_jerk(1.0) == pytest.approx(1.0, abs=1e-15)
    s = np.linspace(0.0, 1.0, 1001)
    values = np.array([minimum_jerk(x) for x in s])
    assert np.all(np.diff(values) > 0.0)
    np.testing.assert_allclose(values + values[::-1], 1.0, atol=1e-12)
    h = 1e-4
    assert minimum_jerk(h) / h < 1e-6  # slope ~ 10 h^2 at 0, against 1 for a linear ramp
    assert (1.0 - minimum_jerk(1.0 - h)) / h < 1e-6
    # The peak slope, at the middle, is 15/8.
    assert (minimum_jerk(0.5 + h) - minimum_jerk(0.5 - h)) / (2 * h) == pytest.approx(15 / 8, rel=1e-6)
    assert minimum_jerk(-0.5) == 0.0 and minimum_jerk(1.5) == 1.0


def test_scheduled_offset_step():
    """A step (duration 0) is 0 before its start and its full offset from the start on."""
    moves = [TargetMove("com", start_s=0.5, duration_s=0.0, offset_m=[0.03, 0.0, -0.01])]
    np.testing.assert_array_equal(scheduled_offset(moves, "com", 0.49), 0.0)
    np.testing.assert_allclose(scheduled_offset(moves, "com", 0.5), [0.03, 0.0, -0.01])
    np.testing.assert_allclose(scheduled_offset(moves, "com", 10.0), [0.03, 0.0, -0.01])
    np.testing.assert_array_equal(scheduled_offset(moves, "right_hand", 10.0), 0.0)


def test_scheduled_offset_ramp():
    """A ramp follows the minimum-jerk profile from its start over its duration; moves of the same
    target add up, moves of other targets are ignored."""
    ramp = TargetMove("right_hand", start_s=0.5, duration_s=1.0, offset_m=[0.15, 0.0, 0.0])
    np.testing.assert_array_equal(scheduled_offset([ramp], "right_hand", 0.2), 0.0)
    np.testing.assert_allclose(scheduled_offset([ramp], "right_hand", 0.5), 0.0, atol=1e-15)
    np.testing.assert_allclose(scheduled_offset([ramp], "right_hand", 1.0), [0.075, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(scheduled_offset([ramp], "right_hand", 1.5), [0.15, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(scheduled_offset([ramp], "right_hand", 3.0), [0.15, 0.0, 0.0], atol=1e-12)
    quarter = scheduled_offset([ramp], "right_hand", 0.75)[0] / 0.15
    assert quarter == pytest.approx(10 * 0.25**3 - 15 * 0.25**4 + 6 * 0.25**5)
    step = TargetMove("right_hand", start_s=1.0, duration_s=0.0, offset_m=[0.0, 0.0, 0.02])
    other = TargetMove("left_hand", start_s=0.0, duration_s=0.0, offset_m=[1.0, 1.0, 1.0])
    np.testing.assert_allclose(
        scheduled_offset([ramp, step, other], "right_hand", 1.0), [0.075, 0.0, 0.02], atol=1e-12
    )


def test_validate_scenario_names_balancer_field():
    """validate_scenario passes the balancer's checks on, naming the field under `balancer`."""
    scenario = Scenario(balancer=BalancerConfig(hand_stiffness_N_per_m=[100.0, -1.0, 100.0]))
    with pytest.raises(UserError, match=r"balancer\.hand_stiffness_N_per_m"):
        validate_scenario(scenario)
    with pytest.raises(UserError, match="duration_s"):
        validate_scenario(Scenario(duration_s=0.0))
    with pytest.raises(UserError, match="controller"):
        validate_scenario(Scenario(controller="pid"))
    validate_scenario(Scenario())


def test_base_scenario_is_the_defaults(tmp_path):
    """A file starting with ``base: experiment3`` is experiment III but for what it says; lists and
    values it does not mention come from the base, and the base file is left alone."""
    path = _write(
        tmp_path, "base: experiment3\nname: mine\nduration_s: 7\nteleop:\n  nullspace:\n    enabled: false\n"
    )
    mine = load_scenario(path)
    three = load_scenario("experiment3")
    assert (mine.name, mine.duration_s, mine.teleop.nullspace.enabled) == ("mine", 7.0, False)
    assert mine.teleop.operator == three.teleop.operator == "human"
    assert mine.keyframe == three.keyframe and mine.teleop.haptics.guidance_enabled
    mine.name, mine.duration_s, mine.teleop.nullspace.enabled = three.name, three.duration_s, True
    assert scenario_to_dict(mine) == scenario_to_dict(three)


def test_base_by_relative_path_and_cycles(tmp_path):
    """A base may be a YAML file beside the scenario; bases that lead back to the file are refused
    with the chain."""
    (tmp_path / "first.yaml").write_text("base: second.yaml\nname: first\n")
    (tmp_path / "second.yaml").write_text("base: first.yaml\nname: second\n")
    with pytest.raises(UserError, match="cycle"):
        load_scenario(str(tmp_path / "first.yaml"))
    (tmp_path / "parent.yaml").write_text("duration_s: 3.0\n")
    (tmp_path / "child.yaml").write_text("base: parent.yaml\nname: child\n")
    child = load_scenario(str(tmp_path / "child.yaml"))
    assert (child.name, child.duration_s) == ("child", 3.0)


@pytest.mark.parametrize(
    "text, line, field",
    [
        ("name: x\nduraton_s: 2\n", 2, "duraton_s"),
        ("name: x\nteleop:\n  haptics:\n    max_force_N: strong\n", 4, "teleop.haptics.max_force_N"),
        ("name: x\nbalancer:\n  f_min_N: [1, 2]\n", 3, "balancer.f_min_N"),
        ("base: experiment3\nname: x\nteleop:\n  operatr: human\n", 4, "teleop.operatr"),
    ],
)
def test_errors_name_the_file_the_line_and_the_field(tmp_path, text, line, field):
    """An unknown or mistyped field is a UserError naming the file, the line and the field's path."""
    path = _write(tmp_path, text)
    with pytest.raises(UserError) as error:
        load_scenario(path)
    message = str(error.value)
    assert path in message and f"line {line}" in message and field in message


def test_yaml_syntax_error_names_the_line(tmp_path):
    """A YAML syntax error names the file and its line."""
    path = _write(tmp_path, "name: x\npushes: [1,\n")
    with pytest.raises(UserError, match=r"s\.yaml:3: not valid YAML|\.yaml:\d+: not valid YAML"):
        load_scenario(path)


def test_numbers_as_users_write_them(tmp_path):
    """1e1, 5e-1 and 1.0e2 are numbers (YAML 1.1 would read the first two as strings)."""
    scenario = load_scenario(_write(tmp_path, "duration_s: 1e1\nbalancer:\n  f_min_N: 5e1\n"))
    assert scenario.duration_s == 10.0 and scenario.balancer.f_min_N == 50.0


def test_value_errors_name_the_line(tmp_path):
    """A value the types allow but the checks refuse (a negative duration, a 2-vector force) is a
    UserError naming the file, the line where the file sets it and the field."""
    path = _write(tmp_path, "name: x\nduration_s: -1\n")
    with pytest.raises(UserError, match=r"line 2: duration_s must be positive"):
        load_scenario(path)
    path = _write(tmp_path, "name: x\npushes:\n  - body: pelvis\n    force_N: [1, 2]\n")
    with pytest.raises(UserError, match=r"line 4: pushes\[0\]\.force_N"):
        load_scenario(path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "duration_s: 2.0\npushes:\n  - {force_N: [100, 0, 0], start_s: -0.5}\n",
            r"line 3: pushes\[0\]\.start_s must be >= 0 s, got -0\.5",
        ),
        (
            "duration_s: 2.0\npushes:\n  - {force_N: [100, 0, 0], start_s: 2.5}\n",
            r"line 3: pushes\[0\]\.start_s = 2\.5 s is at or after the end of the run \(duration_s = 2\.0 s\)",
        ),
        (
            "duration_s: 2.0\ntarget_moves:\n  - {target: com, offset_m: [0.01, 0, 0], start_s: 1.5, duration_s: 1.0}\n",
            r"line 3: target_moves\[0\]\.duration_s: the move ends at 2\.5 s, after the end of the run",
        ),
    ],
)
def test_timed_events_outside_the_run_are_refused(tmp_path, text, message):
    """A push that starts before 0 or at or after the end of the run (it would never act), and a
    target move that ends after the run, are errors that name the file, the line and the field."""
    with pytest.raises(UserError, match=message):
        load_scenario(_write(tmp_path, text))


def test_the_readme_tutorials_scenarios_load(tmp_path):
    """Every YAML block of the README that is a scenario file (its first line ``# NAME.yaml``)
    loads and validates, under its own name: the tutorial's files are real files."""
    import re

    from teleop_drake.robot.model import REPO_ROOT

    blocks = re.findall(r"```yaml\n(# (\w+)\.yaml\n.*?)```", (REPO_ROOT / "README.md").read_text(), re.S)
    assert len(blocks) >= 2
    for text, name in blocks:
        path = tmp_path / f"{name}.yaml"
        path.write_text(text)
        assert load_scenario(str(path)).name == name


def test_a_push_on_a_body_the_model_lacks_names_the_file_line_and_bodies(tmp_path):
    """A push on a body that is not in the model is an error at load, naming the file, the line,
    the field and the value, and listing the model's bodies."""
    text = "duration_s: 2.0\npushes:\n  - {body: no_such_body, force_N: [100, 0, 0], start_s: 1.0}\n"
    with pytest.raises(
        UserError, match=r"scenario\.yaml: line 3: pushes\[0\]\.body .*'no_such_body' \(its bodies: pelvis"
    ):
        load_scenario(_write(tmp_path, text))
