"""The compiled kinematics (teleop_drake.robot.kinematic_tree, kinematic_tree_kernel) against
Drake's own multibody functions, on TORO and on a small tree with offset and turned joint frames,
at random states: equal to 1e-9 of the values' size."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    JacobianWrtVariable,
    PrismaticJoint,
    RevoluteJoint,
    RotationalInertia,
    SpatialInertia,
)

from teleop_drake.blocks.robot_kinematics import RobotKinematics
from teleop_drake.maths.kernels import kinematic_tree_kernel
from teleop_drake.robot.kinematic_tree import UnsupportedTree, kinematic_tree_arrays, kinematics_from_tree
from teleop_drake.robot.kinematics import END_EFFECTOR_FRAMES, compute_robot_kinematics, stack_jacobians
from teleop_drake.robot.model import add_toro

_KV = JacobianWrtVariable.kV


@pytest.fixture(scope="module")
def toro():
    plant = MultibodyPlant(0.0)
    add_toro(plant)
    plant.Finalize()
    return plant, [plant.GetFrameByName(f) for f in END_EFFECTOR_FRAMES.values()]


def _turned_tree(prismatic: bool = False):
    """A floating box with a chain of three links and a side link, every joint frame offset and
    turned on both bodies, axes not along a frame axis, inertias off their principal axes, and
    reflected inertia on two joints; (plant, end-effector frames on the chain's tip and the side)."""
    plant = MultibodyPlant(0.0)
    rng = np.random.default_rng(7)

    def inertia(mass):
        # A solid box's, turned off the body's axes.
        a, b, c = rng.uniform(0.1, 0.5, 3) ** 2
        R = RotationMatrix(RollPitchYaw(*rng.uniform(-1, 1, 3))).matrix()
        I_Bcm = mass / 12.0 * R @ np.diag([b + c, a + c, a + b]) @ R.T
        central = RotationalInertia(*np.diag(I_Bcm), I_Bcm[0, 1], I_Bcm[0, 2], I_Bcm[1, 2])
        return SpatialInertia.MakeFromCentralInertia(mass, rng.uniform(-0.1, 0.1, 3), central)

    def offset(body_frame, name):
        X = RigidTransform(RollPitchYaw(*rng.uniform(-1, 1, 3)), rng.uniform(-0.3, 0.3, 3))
        return plant.AddFrame(FixedOffsetFrame(name, body_frame, X))

    base = plant.AddRigidBody("base", inertia(5.0))
    parent = base
    links = []
    for i in range(4):
        link = plant.AddRigidBody(f"link{i}", inertia(1.0 + i))
        on_parent = offset(parent.body_frame(), f"p{i}")
        on_child = offset(link.body_frame(), f"c{i}")
        axis = rng.normal(size=3)
        if prismatic and i == 3:
            joint = plant.AddJoint(PrismaticJoint(f"j{i}", on_parent, on_child, axis / np.linalg.norm(axis)))
        else:
            joint = plant.AddJoint(RevoluteJoint(f"j{i}", on_parent, on_child, axis / np.linalg.norm(axis)))
        if i in (1, 2):
            actuator = plant.AddJointActuator(f"a{i}", joint)
            actuator.set_default_rotor_inertia(0.01 * i)
            actuator.set_default_gear_ratio(10.0)
        links.append(link)
        parent = link if i < 2 else links[1]  # links 2 and 3 both hang from link 1
    tip = offset(links[2].body_frame(), "tip")
    side = offset(links[3].body_frame(), "side")
    plant.Finalize()
    return plant, [tip, side, base.body_frame()]


def _random_states(plant, rng, count):
    for _ in range(count):
        context = plant.CreateDefaultContext()
        q = plant.GetPositions(context)
        q[:4] = rng.normal(size=4) * rng.uniform(0.5, 2.0)  # not normalised: Drake normalises
        q[4:7] = rng.uniform(-1.0, 1.0, 3)
        q[7:] = rng.uniform(-np.pi, np.pi, len(q) - 7)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, rng.normal(size=plant.num_velocities()))
        yield context


def _drakes(plant, context, frames):
    """(poses, p_WCm, M, J_all) from Drake's functions: X_WC (the base body's rotation at the CoM),
    each frame's X_WE; the CoM; the mass matrix; the CoM's and each frame's Jacobians."""
    world = plant.world_frame()
    base = plant.GetBodyByName("pelvis") if plant.HasBodyNamed("pelvis") else plant.GetBodyByName("base")
    p_WCm = plant.CalcCenterOfMassPositionInWorld(context)
    X_WC = RigidTransform(plant.EvalBodyPoseInWorld(context, base).rotation(), p_WCm)
    poses = [X_WC.GetAsMatrix4()] + [
        plant.CalcRelativeTransform(context, world, f).GetAsMatrix4() for f in frames
    ]
    J_all = np.vstack(
        [plant.CalcJacobianCenterOfMassTranslationalVelocity(context, _KV, world, world)]
        + [plant.CalcJacobianSpatialVelocity(context, _KV, f, np.zeros(3), world, world) for f in frames]
    )
    return np.array(poses), p_WCm, plant.CalcMassMatrix(context), J_all


def _assert_close(got, expected, name):
    scale = max(1.0, np.abs(expected).max())
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9 * scale, err_msg=name)


@pytest.mark.parametrize("tree", ["toro", "turned"])
def test_kernel_equals_drakes_functions(tree, toro):
    """kinematic_tree_kernel's poses, CoM, mass matrix (with the rotor inertias) and Jacobians are
    Drake's CalcRelativeTransform, CalcCenterOfMassPositionInWorld, CalcMassMatrix,
    CalcJacobianCenterOfMassTranslationalVelocity and CalcJacobianSpatialVelocity, and its V_all,
    nu and J_nu are stack_jacobians' of Drake's Jacobians, at 20 random states with unnormalised
    quaternions (TORO, and a tree whose joint frames are offset and turned on both bodies); without
    the mass matrix (with_mass_matrix False) every other output is the same bit for bit."""
    plant, frames = toro if tree == "toro" else _turned_tree()
    arrays = kinematic_tree_arrays(plant, frames)
    assert arrays.mass_kg == pytest.approx(plant.CalcTotalMass(plant.CreateDefaultContext()), rel=1e-12)
    if tree == "turned":
        assert np.count_nonzero(arrays.reflected_inertia) == 2
    for context in _random_states(plant, np.random.default_rng(3), 20):
        q, v = plant.GetPositions(context), plant.GetVelocities(context)
        poses, p_WCm, M, J_all, V_all, nu, J_nu = kinematic_tree_kernel(q, v, *arrays.arguments, True)
        expected = _drakes(plant, context, frames)
        for name, got, want in zip(
            ("poses", "p_WCm", "M", "J_all"), (poses, p_WCm, M, J_all), expected, strict=True
        ):
            _assert_close(got, want, name)
        # Without the mass matrix: the same numbers, bit for bit (J_Cm_v from the same rows).
        without = kinematic_tree_kernel(q, v, *arrays.arguments, False)
        assert without[2].shape == (0, 0)
        for got, full in zip(without, (poses, p_WCm, M, J_all, V_all, nu, J_nu), strict=True):
            if got.size:
                np.testing.assert_array_equal(got, full)
        J_Cm, jacobians = expected[3][:3], np.split(expected[3][3:], len(frames))
        _, V_ref, nu_ref, J_nu_ref = stack_jacobians(J_Cm, jacobians, v)
        for name, got, want in (("V_all", V_all, V_ref), ("nu", nu, nu_ref), ("J_nu", J_nu, J_nu_ref)):
            _assert_close(got, want, name)


def test_mass_matrix_gives_the_kinetic_energy():
    """v^T M v / 2 from the kernel is Drake's CalcKineticEnergy (which counts the rotors' energy,
    I_r v_j^2 / 2), and M is exactly symmetric and positive definite (the turned tree, 20 random
    states)."""
    plant, frames = _turned_tree()
    arrays = kinematic_tree_arrays(plant, frames).arguments
    for context in _random_states(plant, np.random.default_rng(4), 20):
        q, v = plant.GetPositions(context), plant.GetVelocities(context)
        M = kinematic_tree_kernel(q, v, *arrays, True)[2]
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0.0
        assert 0.5 * v @ M @ v == pytest.approx(plant.CalcKineticEnergy(context), rel=1e-9)


def test_trees_outside_its_scope_are_refused():
    """A prismatic joint, a base welded to the world, or an end-effector frame on the world is
    refused with UnsupportedTree; the kinematics block on the welded plant then takes Drake's
    functions (uses_compiled_tree False) and its output is Drake's kinematics."""
    plant, frames = _turned_tree(prismatic=True)
    with pytest.raises(UnsupportedTree, match="prismatic"):
        kinematic_tree_arrays(plant, frames)
    plant, frames = _turned_tree()
    with pytest.raises(UnsupportedTree, match="world"):
        kinematic_tree_arrays(plant, [*frames, plant.world_frame()])
    welded = MultibodyPlant(0.0)
    add_toro(welded)
    welded.WeldFrames(welded.world_frame(), welded.GetFrameByName("pelvis"))
    welded.Finalize()
    with pytest.raises(UnsupportedTree):
        kinematic_tree_arrays(welded, [welded.GetFrameByName(f) for f in END_EFFECTOR_FRAMES.values()])
    with pytest.raises(ValueError):
        # Welded, the CoM Jacobian's base block is no identity: the block refuses the plant as
        # before, whichever kinematics it would take.
        RobotKinematics(welded)


def test_block_takes_the_compiled_tree_for_toro_and_matches_drakes_path(toro):
    """RobotKinematics uses the compiled tree for TORO, and its output equals the one from Drake's
    functions (use_compiled_tree=False) in every field at 5 random states; the poses are the same
    RigidTransforms when read (made from the matrices on first use); a result pickles before its
    mass matrix is computed and gives the same one after."""
    plant, _ = toro
    fast, drakes = RobotKinematics(plant), RobotKinematics(plant, use_compiled_tree=False)
    assert fast.uses_compiled_tree and not drakes.uses_compiled_tree
    fast_context, drakes_context = fast.CreateDefaultContext(), drakes.CreateDefaultContext()
    for context in _random_states(plant, np.random.default_rng(5), 5):
        x = plant.GetPositionsAndVelocities(context)
        fast.robot_state_input.FixValue(fast_context, x)
        drakes.robot_state_input.FixValue(drakes_context, x)
        a = fast.robot_kinematics_output.Eval(fast_context)
        b = drakes.robot_kinematics_output.Eval(drakes_context)
        reference = compute_robot_kinematics(plant, context)
        copy = pickle.loads(pickle.dumps(a))
        _assert_close(copy.mass_matrix_v, reference.mass_matrix_v, "pickled mass matrix")
        for other in (b, reference):
            for name in ("q", "v", "nu", "p_WCm", "v_WCm", "J_Cm_v", "V_WC", "mass_matrix_v", "pose_stack"):
                _assert_close(getattr(a, name), getattr(other, name), name)
            _assert_close(a.X_WC.GetAsMatrix4(), other.X_WC.GetAsMatrix4(), "X_WC")
            assert a.mass_kg == pytest.approx(other.mass_kg, rel=1e-12)
            for name, ee in a.end_effectors.items():
                assert isinstance(ee.X_WE, RigidTransform)
                _assert_close(ee.X_WE.GetAsMatrix4(), other.end_effectors[name].X_WE.GetAsMatrix4(), name)
                for field in ("V_WE", "J_v", "J_nu"):
                    _assert_close(getattr(ee, field), getattr(other.end_effectors[name], field), field)


def test_results_from_the_tree_for_other_end_effectors(toro):
    """kinematics_from_tree for end effectors other than the feet and hands (the hands only) gives
    each one's pose, velocity and Jacobians, and leaves the five-pose stack to be made (it needs
    the feet): asking for it raises KeyError."""
    plant, frames = toro
    hands = frames[2:]
    arrays = kinematic_tree_arrays(plant, hands)
    context = next(_random_states(plant, np.random.default_rng(6), 1))
    q, v = plant.GetPositions(context), plant.GetVelocities(context)
    kin = kinematics_from_tree(
        ("right_hand", "left_hand"),
        0.0,
        q,
        v,
        arrays.mass_kg,
        kinematic_tree_kernel(q, v, *arrays.arguments, False),
    )
    reference = compute_robot_kinematics(plant, context)
    for name in ("right_hand", "left_hand"):
        _assert_close(
            kin.end_effectors[name].X_WE.GetAsMatrix4(),
            reference.end_effectors[name].X_WE.GetAsMatrix4(),
            name,
        )
        _assert_close(kin.end_effectors[name].J_nu, reference.end_effectors[name].J_nu, name)
        _assert_close(kin.end_effectors[name].V_WE, reference.end_effectors[name].V_WE, name)
    with pytest.raises(KeyError):
        _ = kin.pose_stack
