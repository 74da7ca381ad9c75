"""The TORO-like model: counts, totals, limits, drives, geometry (teleop_drake.robot.model, models/toro)."""

from __future__ import annotations

import logging
import subprocess
import sys

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder

from teleop_drake.robot.model import DEFAULT_URDF, JOINT_NAMES, MODEL_DIR, add_toro


@pytest.fixture(scope="module")
def robot():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=0.001, discrete_contact_approximation="sap", contact_model="point"),
        builder,
    )
    instance = add_toro(plant)
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    return plant, scene_graph, instance, diagram, context


def test_model_loads_without_warnings(caplog):
    """Parsing the URDF into a plant emits no warning through Drake's logger."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001), builder)
    with caplog.at_level(logging.WARNING, logger="drake"):
        Parser(plant).AddModels(str(DEFAULT_URDF))
        plant.Finalize()
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING] == []


def test_25_named_actuated_revolute_joints(robot):
    """Exactly 25 actuators, one on each named revolute joint, in the documented order."""
    plant, *_ = robot
    actuators = [plant.get_joint_actuator(i) for i in plant.GetJointActuatorIndices()]
    assert len(actuators) == 25
    names = tuple(a.joint().name() for a in actuators)
    assert names == JOINT_NAMES
    assert all(a.joint().type_name() == "revolute" for a in actuators)
    assert plant.num_velocities() == 31  # 6 floating base + 25 joints


def test_leg_axis_order(robot):
    """Leg axes: hip roll x, hip pitch y, hip yaw z, knee y, ankle roll x, ankle pitch y."""
    plant, *_ = robot
    expected = {"hip_roll": 0, "hip_pitch": 1, "hip_yaw": 2, "knee": 1, "ankle_roll": 0, "ankle_pitch": 1}
    for side in ("r", "l"):
        for joint, axis_index in expected.items():
            axis = plant.GetJointByName(f"{side}_{joint}").revolute_axis()
            assert abs(axis[axis_index]) == pytest.approx(1.0), (side, joint, axis)


def test_total_mass(robot):
    """The total mass is the published 76.4 kg within 0.05 kg."""
    plant, _, _, diagram, context = robot
    plant_context = plant.GetMyContextFromRoot(context)
    assert plant.CalcTotalMass(plant_context) == pytest.approx(76.4, abs=0.05)


def _collision_extent_z(plant, scene_graph, context):
    """Lowest and highest z of the collision geometry (spheres, capsules, boxes) in the world."""
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    low, high = np.inf, -np.inf
    for geometry_id in inspector.GetAllGeometryIds(Role.kProximity):
        frame_id = inspector.GetFrameId(geometry_id)
        if inspector.GetName(frame_id) == "world" or "world" == inspector.GetName(frame_id).split("::")[-1]:
            continue
        shape = inspector.GetShape(geometry_id)
        X_WG = query.GetPoseInWorld(geometry_id)
        name = shape.__class__.__name__
        if name == "Sphere":
            points, radius = [np.zeros(3)], shape.radius()
        elif name == "Capsule":
            half = shape.length() / 2
            points, radius = [np.array([0, 0, half]), np.array([0, 0, -half])], shape.radius()
        elif name == "Box":
            w, d, h = shape.width() / 2, shape.depth() / 2, shape.height() / 2
            points = [
                np.array([sx * w, sy * d, sz * h]) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)
            ]
            radius = 0.0
        else:
            raise AssertionError(f"unexpected collision shape {name}")
        for p in points:
            z = (X_WG @ p)[2]
            low, high = min(low, z - radius), max(high, z + radius)
    return low, high


def test_standing_height(robot):
    """With the legs straight (all joints at 0) the robot is 1.74 m tall within 2 cm."""
    plant, scene_graph, _, diagram, context = robot
    plant_context = plant.GetMyContextFromRoot(context)
    plant.SetPositions(plant_context, plant.GetDefaultPositions())
    low, high = _collision_extent_z(plant, scene_graph, context)
    assert high - low == pytest.approx(1.74, abs=0.02)


def test_limits_on_every_joint(robot):
    """Every joint has finite position limits (lower < upper), a velocity limit and a torque limit."""
    plant, *_ = robot
    for name in JOINT_NAMES:
        joint = plant.GetJointByName(name)
        lo, hi = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
        assert np.isfinite(lo) and np.isfinite(hi) and lo < hi, name
        assert 0 < joint.velocity_upper_limits()[0] < np.inf, name
        assert np.allclose(joint.velocity_lower_limits(), -joint.velocity_upper_limits()), name
    for i in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(i)
        assert 0 < actuator.effort_limit() < np.inf, actuator.name()


def test_reflected_rotor_inertia_on_every_actuator(robot):
    """Each actuator has a positive reflected inertia (rotor inertia times gear ratio squared)."""
    plant, *_ = robot
    for i in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(i)
        reflected = actuator.default_rotor_inertia() * actuator.default_gear_ratio() ** 2
        assert reflected > 0.01, actuator.name()
        assert actuator.default_reflected_inertia() == pytest.approx(reflected)


def test_collision_geometry_on_every_link(robot):
    """Every robot body has collision geometry; each foot has four contact points at its sole corners."""
    plant, scene_graph, instance, *_ = robot
    inspector = scene_graph.model_inspector()
    for body_index in plant.GetBodyIndices(instance):
        body = plant.get_body(body_index)
        assert len(plant.GetCollisionGeometriesForBody(body)) >= 1, body.name()
    for side in ("r", "l"):
        foot = plant.GetBodyByName(f"{side}_foot")
        ids = plant.GetCollisionGeometriesForBody(foot)
        corners = np.array([inspector.GetPoseInFrame(g).translation()[:2] for g in ids])
        p_FS = plant.GetFrameByName(f"{side}_sole").GetFixedPoseInBodyFrame().translation()
        span = corners.max(axis=0) - corners.min(axis=0)
        assert len(ids) == 4
        np.testing.assert_allclose(span, [0.20, 0.10], atol=1e-9)
        np.testing.assert_allclose(corners.mean(axis=0), p_FS[:2], atol=1e-9)


def test_committed_urdf_matches_generator(tmp_path):
    """toro.urdf is exactly what generate_toro_urdf.py writes (the numbers live in the script)."""
    script = MODEL_DIR / "generate_toro_urdf.py"
    code = (
        "import importlib.util, pathlib, sys;"
        f"spec = importlib.util.spec_from_file_location('gen', {str(script)!r});"
        "gen = importlib.util.module_from_spec(spec); sys.modules['gen'] = gen; spec.loader.exec_module(gen);"
        f"gen.write_urdf(pathlib.Path({str(tmp_path / 'toro.urdf')!r}))"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    assert (tmp_path / "toro.urdf").read_text() == DEFAULT_URDF.read_text()
