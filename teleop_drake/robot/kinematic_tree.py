"""The robot's kinematic tree as plain arrays, for the compiled kinematics (kinematic_tree_kernel).

A MultibodyPlant of one floating base (Drake's quaternion floating joint, world to base body, with
both joint frames the bodies' own) and revolute joints is read once into arrays: bodies in an
order where every parent comes before its children, each with its joint's frames, axis and
indices, its mass, centre of mass and rotational inertia; the end effectors' frames; the joints'
reflected (rotor) inertias. ``teleop_drake.maths.kernels.kinematics.kinematic_tree_kernel`` then
computes, from q and v, what Drake's CalcMassMatrix, CalcCenterOfMassPositionInWorld,
CalcJacobianSpatialVelocity and CalcRelativeTransform give, in one call (tested equal to them at
1e-9 in tests/test_kinematic_tree.py).

Conventions (Drake's): q = (quaternion wxyz of R_WP, p_WPo, joint angles), v = (w_WP, v_WPo in
the world, joint rates), P the floating base; a revolute joint turns its child frame M about its
axis, fixed in its parent frame F: X_FM = AngleAxis(q_j, axis_F), X_PB = X_PF X_FM X_MB.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from teleop_drake.robot.kinematics import (
    FEET,
    HANDS,
    EndEffectorStack,
    KinematicsResults,
    end_effector_states,
)

#: Columns of KinematicTreeArrays.bodies: the parent's row (-1: the floating base), the joint's
#: position index and velocity index.
PARENT, POSITION_INDEX, VELOCITY_INDEX = 0, 1, 2
#: Columns of KinematicTreeArrays.body_parameters: the joint axis (in F, 3), the mass (kg), the
#: centre of mass in the body frame (p_BoBcm_B, m, 3), the rotational inertia about the centre of
#: mass in the body frame (I_Bcm_B, kg m^2, 3 x 3 row by row).
AXIS, MASS, COM, INERTIA = slice(0, 3), 3, slice(4, 7), slice(7, 16)


class UnsupportedTree(ValueError):
    """The plant is not a floating base with revolute joints (the compiled kinematics' scope)."""


@dataclass(frozen=True)
class KinematicTreeArrays:
    """The tree of kinematic_tree_arrays, n bodies (the world left out) and k end effectors.

    bodies: (n, 3) int64, PARENT, POSITION_INDEX, VELOCITY_INDEX per body (row 0: the floating
    base, its q at 0..6 and v at 0..5). joint_frames: (n, 2, 4, 4), X_PF and X_MB (the joint's
    frame on the parent in the parent's frame, and the child body's frame in the joint's frame on
    the child) per body (identity for the base). body_parameters: (n, 16), see the column
    constants. end_effector_bodies: (k,) int64, the row of each end effector's body;
    end_effector_frames: (k, 4, 4), X_BE. reflected_inertia: (nv,), added to the mass matrix's
    diagonal (kg m^2; Drake's rotor inertia times the gear ratio squared). mass_kg: the total.
    """

    bodies: np.ndarray
    joint_frames: np.ndarray
    body_parameters: np.ndarray
    end_effector_bodies: np.ndarray
    end_effector_frames: np.ndarray
    reflected_inertia: np.ndarray
    mass_kg: float

    @property
    def arguments(self) -> tuple:
        """The arrays in kinematic_tree_kernel's order, after q and v."""
        return (
            self.bodies,
            self.joint_frames,
            self.body_parameters,
            self.end_effector_bodies,
            self.end_effector_frames,
            self.reflected_inertia,
        )


def kinematic_tree_arrays(plant: MultibodyPlant, frames) -> KinematicTreeArrays:
    """Reads a finalised plant's tree and the end-effector frames ``frames`` into arrays; raises
    UnsupportedTree unless the plant is one model of a quaternion-floating base (its joint frames
    the world's and the base's own) with revolute joints only, and no other mobilities."""
    context = plant.CreateDefaultContext()
    joints = [plant.get_joint(i) for i in plant.GetJointIndices()]
    floating = [j for j in joints if j.type_name() == "quaternion_floating"]
    others = [j for j in joints if j.type_name() not in ("quaternion_floating", "weld")]
    if len(floating) != 1 or any(j.type_name() != "revolute" for j in others):
        raise UnsupportedTree(
            "the compiled kinematics needs one quaternion-floating base and revolute joints, got "
            + ", ".join(sorted({j.type_name() for j in joints}))
        )
    base_joint = floating[0]
    if (
        base_joint.parent_body().index() != plant.world_body().index()
        or base_joint.position_start() != 0
        or base_joint.velocity_start() != 0
        or not _is_identity(base_joint.frame_on_parent().GetFixedPoseInBodyFrame().GetAsMatrix4())
        or not _is_identity(base_joint.frame_on_child().GetFixedPoseInBodyFrame().GetAsMatrix4())
    ):
        raise UnsupportedTree("the floating joint's frames must be the world's and the base body's")
    if plant.num_positions() != 7 + len(others) or plant.num_velocities() != 6 + len(others):
        raise UnsupportedTree("the plant has mobilities other than the floating base and revolute joints")
    joint_of_child = {j.child_body().index(): j for j in others}
    base = base_joint.child_body()
    order = [base.index()]
    children = {}
    for j in others:
        children.setdefault(j.parent_body().index(), []).append(j.child_body().index())
    for body in order:  # breadth first: every parent before its children
        order.extend(sorted(children.get(body, []), key=int))
    if len(order) != plant.num_bodies() - 1:
        raise UnsupportedTree("every body but the world must hang from the floating base by revolute joints")
    row = {body: k for k, body in enumerate(order)}
    n = len(order)
    bodies = np.zeros((n, 3), np.int64)
    joint_frames = np.tile(np.eye(4), (n, 2, 1, 1))
    parameters = np.zeros((n, 16))
    for k, body_index in enumerate(order):
        body = plant.get_body(body_index)
        if k == 0:
            bodies[k] = (-1, 0, 0)
        else:
            joint = joint_of_child[body_index]
            bodies[k] = (row[joint.parent_body().index()], joint.position_start(), joint.velocity_start())
            joint_frames[k, 0] = joint.frame_on_parent().GetFixedPoseInBodyFrame().GetAsMatrix4()
            joint_frames[k, 1] = joint.frame_on_child().GetFixedPoseInBodyFrame().inverse().GetAsMatrix4()
            axis = np.asarray(joint.revolute_axis(), float)
            parameters[k, AXIS] = axis / np.linalg.norm(axis)
        inertia = body.CalcSpatialInertiaInBodyFrame(context)
        mass = inertia.get_mass()
        p_BoBcm_B = inertia.get_com()
        parameters[k, MASS] = mass
        parameters[k, COM] = p_BoBcm_B
        # Drake's inertia about Bo, shifted to Bcm.
        parameters[k, INERTIA] = inertia.Shift(p_BoBcm_B).CalcRotationalInertia().CopyToFullMatrix3().ravel()
    reflected = np.zeros(plant.num_velocities())
    for i in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(i)
        reflected[actuator.joint().velocity_start()] += actuator.default_reflected_inertia()
    if any(f.body().index() not in row for f in frames):
        raise UnsupportedTree("an end-effector frame is on the world, not on one of the robot's bodies")
    ee_bodies = np.array([row[f.body().index()] for f in frames], np.int64)
    ee_frames = np.array([f.GetFixedPoseInBodyFrame().GetAsMatrix4() for f in frames]).reshape(-1, 4, 4)
    return KinematicTreeArrays(
        bodies, joint_frames, parameters, ee_bodies, ee_frames, reflected, float(parameters[:, MASS].sum())
    )


def _is_identity(X: np.ndarray) -> bool:
    return bool(np.abs(X - np.eye(4)).max() < 1e-15)


def kinematics_from_tree(
    names: tuple[str, ...],
    time_s: float,
    q: np.ndarray,
    v: np.ndarray,
    mass_kg: float,
    tree_outputs: tuple,
    mass_matrix=None,
) -> KinematicsResults:
    """The KinematicsResults of kinematic_tree_kernel's outputs (poses, p_WCm, M, J_all, V_all, nu,
    J_nu) for the end effectors ``names`` (the order of the tree's end-effector frames): the same
    fields as robot.kinematics.compute_robot_kinematics, the poses as matrices (made
    RigidTransforms on first use). The mass matrix is the outputs' M when the kernel computed it,
    else ``mass_matrix`` (an array, or a function computing it on first use)."""
    poses, p_WCm, M, J_all, V_all, nu, J_nu = tree_outputs
    feet_then_hands = names == FEET + HANDS
    if M.size == 0:
        M = mass_matrix
    stack = EndEffectorStack(names, J_all[3:], J_nu, V_all[3:])
    return KinematicsResults(
        time_s,
        q,
        v,
        nu,
        mass_kg,
        p_WCm,
        V_all[:3],
        J_all[:3],
        poses[0],
        nu[:6].copy(),
        None if feet_then_hands else end_effector_states(stack, poses),
        M,
        stack,
        # For the feet and hands, the end effectors are made from the stacks on first use.
        pose_stack=poses if feet_then_hands else None,
    )
