"""Keyframes for any stance (teleop_drake.builders.stance_keyframe): solved by inverse kinematics,
cached by content, written by ``teleop-drake keyframe``; a scenario with another stance runs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.math import RotationMatrix
from pydrake.multibody.plant import MultibodyPlant

from teleop_drake.apps.cli import main
from teleop_drake.builders import stance_keyframe as sk
from teleop_drake.builders.scenario import FootConfig, StanceConfig, load_scenario
from teleop_drake.maths.compliance import GRAVITY_M_S2
from teleop_drake.maths.polygon import polygon_centroid, support_polygon
from teleop_drake.robot.model import add_toro, load_keyframe, set_keyframe
from teleop_drake.simulation.run import RunOptions, run_scenario

#: Feet 0.30 m apart, toes out 10 deg, the right foot 10 cm ahead.
WIDE = StanceConfig(
    right_foot=FootConfig(x_m=0.10, y_m=-0.15, yaw_rad=-math.radians(10)),
    left_foot=FootConfig(x_m=0.0, y_m=0.15, yaw_rad=math.radians(10)),
)


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TELEOP_DRAKE_CACHE", str(tmp_path / "cache"))


def _at(keyframe):
    plant = MultibodyPlant(0.0)
    add_toro(plant)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    set_keyframe(plant, context, keyframe)
    return plant, context


def test_the_default_stance_gives_the_shipped_keyframe():
    """Solved for the default stance, the keyframe is the shipped one: every joint within 1e-4 rad
    (its posture is the cost's nominal, and the shipped keyframe already meets every constraint)."""
    solved = sk.solve_stance_keyframe(StanceConfig(), 50.0)
    shipped = load_keyframe()
    for name, value in shipped.joint_positions_rad.items():
        assert solved.joint_positions_rad[name] == pytest.approx(value, abs=1e-4)


def test_a_solved_stance_has_flat_feet_where_it_says_and_the_com_over_the_centroid():
    """For feet 0.30 m apart, toes out 10 deg and one foot 10 cm ahead: each sole centre at its
    (x, y, 0) within 0.1 mm, each sole flat and turned by its yaw within 1e-4 rad, the CoM's
    ground projection at the polygon's centroid within 0.1 mm, and every joint within its limits."""
    plant, context = _at(sk.solve_stance_keyframe(WIDE, 50.0))
    world = plant.world_frame()
    for foot, side in ((WIDE.right_foot, "r"), (WIDE.left_foot, "l")):
        X = plant.CalcRelativeTransform(context, world, plant.GetFrameByName(f"{side}_sole"))
        np.testing.assert_allclose(X.translation(), [foot.x_m, foot.y_m, 0.0], atol=1e-4)
        assert (
            X.rotation().inverse() @ RotationMatrix.MakeZRotation(foot.yaw_rad)
        ).ToAngleAxis().angle() < 1e-4
    weight = plant.CalcTotalMass(context) * GRAVITY_M_S2
    centroid = polygon_centroid(support_polygon(sk._contacts(WIDE), 50.0, weight))
    np.testing.assert_allclose(plant.CalcCenterOfMassPositionInWorld(context)[:2], centroid, atol=1e-4)
    q = plant.GetPositions(context)
    assert np.all(q[7:] >= plant.GetPositionLowerLimits()[7:] - 1e-6)
    assert np.all(q[7:] <= plant.GetPositionUpperLimits()[7:] + 1e-6)


def test_a_stance_is_solved_once_then_read_from_the_cache(monkeypatch):
    """stance_keyframe writes the solution under the cache folder, keyed by content; asked again
    it returns the same file without solving; another stance is another file."""
    first = sk.stance_keyframe(WIDE, 50.0)
    assert first.is_file() and first.parent.parent == sk.cache_dir()

    def no_solve(*args, **kwargs):
        raise AssertionError("solved again")

    monkeypatch.setattr(sk, "solve_stance_keyframe", no_solve)
    assert sk.stance_keyframe(WIDE, 50.0) == first
    other = StanceConfig(right_foot=FootConfig(y_m=-0.12), left_foot=FootConfig(y_m=0.12))
    assert sk.stance_key(other, 50.0, sk.DEFAULT_KEYFRAME, sk.DEFAULT_URDF) != first.stem


def test_a_scenario_with_another_stance_stands_and_takes_a_push(tmp_path):
    """A scenario file that only says where the feet are (wide, toes out, one ahead) runs from its
    own solved keyframe, and takes a 150 N sideways push at the pelvis for 0.1 s: finished,
    balanced, the feet carrying the robot's weight within 2 % at the end."""
    path = tmp_path / "wide.yaml"
    path.write_text(
        "base: stand\nname: wide\nduration_s: 2.0\nstance:\n"
        "  right_foot: {x_m: 0.10, y_m: -0.15, yaw_rad: -0.17453}\n"
        "  left_foot: {y_m: 0.15, yaw_rad: 0.17453}\n"
        "pushes:\n  - {body: pelvis, force_N: [0.0, 150.0, 0.0], start_s: 0.5, duration_s: 0.1}\n"
    )
    result = run_scenario(
        load_scenario(str(path)),
        RunOptions(output_dir=str(tmp_path / "out"), realtime_rate=0.0, meshcat=False),
        echo=False,
    )
    summary = result.summary
    assert summary["ending"] == "finished" and summary["balanced"] is True
    assert summary["normal_force_sum_error_rel"] < 0.02


def test_keyframe_command_writes_a_loadable_keyframe_for_the_stance(tmp_path, capsys):
    """``teleop-drake keyframe SCENARIO --output FILE`` writes a keyframe file that loads, for the
    scenario's stance; ``--help`` is help (exit 0, nothing written)."""
    with pytest.raises(SystemExit) as exit_info:
        main(["keyframe", "--help"])
    assert exit_info.value.code == 0
    out = tmp_path / "kf" / "paper.yaml"
    assert main(["keyframe", "paper_stance", "--output", str(out)]) == 0
    keyframe = load_keyframe(out)
    assert keyframe.joint_positions_rad["r_knee"] > 0.5  # knees bent, as the nominal posture


def test_shipped_keyframe_script_writes_nothing_without_its_flag(capsys):
    """``python -m teleop_drake.apps.keyframe`` with no flag (or --help) overwrites nothing: it
    says what it would do and exits 2 (--help: 0)."""
    from teleop_drake.apps.keyframe import main as keyframe_main
    from teleop_drake.robot.model import DEFAULT_KEYFRAME

    before = DEFAULT_KEYFRAME.read_text()
    assert keyframe_main([]) == 2
    with pytest.raises(SystemExit) as exit_info:
        keyframe_main(["--help"])
    assert exit_info.value.code == 0
    assert DEFAULT_KEYFRAME.read_text() == before
