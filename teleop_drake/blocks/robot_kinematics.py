"""RobotKinematics: the robot's kinematics block, one KinematicsResults per step for every other block."""

from __future__ import annotations

import functools

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem, ValueProducer

from teleop_drake.maths.kernels import (
    com_jacobian_from_mass_matrix_kernel,
    kinematic_tree_kernel,
    kinematics_stack_kernel,
)
from teleop_drake.robot.kinematic_tree import UnsupportedTree, kinematic_tree_arrays, kinematics_from_tree
from teleop_drake.robot.kinematics import (
    END_EFFECTOR_FRAMES,
    KinematicsResults,
    compute_robot_kinematics_prepared,
    stack_jacobians,
)


class RobotKinematics(LeafSystem):
    """Reads the plant state once per step; outputs every controller's kinematics.

    .. pydrake_system::

        name: RobotKinematics
        input_ports:
        - robot_state
        output_ports:
        - robot_kinematics
        - end_effector_positions_W
        - com_position_W

    Ports:
        robot_state: 63, the plant's [q; v] (m, rad, m/s, rad/s).
        robot_kinematics: abstract KinematicsResults (see teleop_drake.robot.kinematics):
            CoM, end-effector poses, velocities and Jacobians in Drake's and
            the paper's coordinates. No other block recomputes Jacobians.
        end_effector_positions_W: 12, positions (world, m) of the right sole, left sole,
            right hand point and left hand point.
        com_position_W: 3, p_WCm, m.

    The output is cached and depends only on ``robot_state``. For a floating base with revolute
    joints (TORO) it is one compiled call on the plant's tree read into arrays once
    (teleop_drake.robot.kinematic_tree: Drake's poses, Jacobians and mass matrix, tested equal to
    them); for any other plant, Drake's functions on a scratch plant context in a cache entry.
    ``use_compiled_tree=False`` takes Drake's functions for TORO too.
    """

    def __init__(self, plant: MultibodyPlant, use_compiled_tree: bool = True):
        super().__init__()
        self._plant = plant
        self._frames = {name: plant.GetFrameByName(f) for name, f in END_EFFECTOR_FRAMES.items()}
        self._mass_kg = plant.CalcTotalMass(plant.CreateDefaultContext())
        self.robot_state_input = self.DeclareVectorInputPort(
            "robot_state", plant.num_positions() + plant.num_velocities()
        )
        scratch_model = AbstractValue.Make(plant.CreateDefaultContext())
        self._scratch_plant_context = self.DeclareCacheEntry(
            description="scratch plant context",
            value_producer=ValueProducer(allocate=scratch_model.Clone, calc=lambda context, value: None),
            prerequisites_of_calc={self.nothing_ticket()},
        )
        self._names = tuple(self._frames)
        self._frame_list = tuple(self._frames.values())
        self._pelvis = plant.GetBodyByName("pelvis")
        self._world = plant.world_frame()
        self._nq = plant.num_positions()
        # Structural facts of the model, checked once here: the CoM Jacobian's base block is the
        # identity (Drake's floating base), and whether the mass matrix gives the CoM Jacobian.
        self._com_from_mass_matrix = mass_matrix_gives_com_jacobian(plant)
        self._tree_arguments = None
        if use_compiled_tree:
            try:
                self._tree_arguments = kinematic_tree_arrays(plant, self._frame_list).arguments
            except UnsupportedTree:
                pass
        state_ticket = {self.input_port_ticket(self.robot_state_input.get_index())}
        # The output port's own cache holds the kinematics (no separate cache entry: one
        # Python call per step fewer); the other outputs evaluate this port.
        self.robot_kinematics_output = self.DeclareAbstractOutputPort(
            "robot_kinematics",
            alloc=lambda: AbstractValue.Make(_placeholder()),
            calc=self._calc_kinematics,
            prerequisites_of_calc=state_ticket,
        )
        after = {self.robot_kinematics_output.cache_entry().ticket()}
        self.end_effector_positions_output = self.DeclareVectorOutputPort(
            "end_effector_positions_W",
            12,
            # The pose stack's translations: X_WC's, then the end effectors' in END_EFFECTOR_FRAMES order.
            lambda context, output: output.SetFromVector(
                self.robot_kinematics_output.Eval(context).pose_stack[1:, :3, 3].ravel()
            ),
            prerequisites_of_calc=after,
        )
        self.com_position_output = self.DeclareVectorOutputPort(
            "com_position_W",
            3,
            lambda context, output: output.SetFromVector(self.robot_kinematics_output.Eval(context).p_WCm),
            prerequisites_of_calc=after,
        )

    @property
    def uses_compiled_tree(self) -> bool:
        """Whether the kinematics are the compiled tree's (else Drake's functions: a plant outside
        its scope, or use_compiled_tree=False)."""
        return self._tree_arguments is not None

    def _calc_kinematics(self, context, value):
        if self._tree_arguments is not None:
            # A copy of the input (value() is a view of it), so q and v may be views of this.
            x = self.robot_state_input.EvalBasicVector(context).value().copy()
            q, v = x[: self._nq], x[self._nq :]
            arguments = self._tree_arguments
            # No consumer in the loop reads the mass matrix: it is computed if and when one asks.
            outputs = kinematic_tree_kernel(q, v, *arguments, False)
            value.set_value(
                kinematics_from_tree(
                    self._names,
                    context.get_time(),
                    q,
                    v,
                    self._mass_kg,
                    outputs,
                    functools.partial(_tree_mass_matrix, q, v, arguments),
                )
            )
            return
        plant = self._plant
        plant_context = self._scratch_plant_context.get_mutable_cache_entry_value(
            context
        ).GetMutableValueOrThrow()
        # A copy of the input (value() is a view of it), so q and v may be views of this.
        x = self.robot_state_input.EvalBasicVector(context).value().copy()
        nq = self._nq
        # Positions only: every quantity here is a function of q (the velocities are J v, in the
        # stack's compiled call), so the scratch context's velocity caches are never needed.
        plant.SetPositions(plant_context, x[:nq])
        # The CoM Jacobian from the mass matrix once that is known to give it
        # (see mass_matrix_gives_com_jacobian).
        M = plant.CalcMassMatrix(plant_context)
        J_Cm_v = (
            com_jacobian_from_mass_matrix_kernel(M, self._mass_kg) if self._com_from_mass_matrix else None
        )
        kin = compute_robot_kinematics_prepared(
            plant,
            plant_context,
            self._names,
            self._frame_list,
            self._mass_kg,
            self._pelvis,
            x[:nq],
            x[nq:],
            context.get_time(),
            False,
            self._world,
            J_Cm_v,
            _stack_jacobians_compiled,
        )
        kin.mass_matrix_v = M
        value.set_value(kin)


def _tree_mass_matrix(q: np.ndarray, v: np.ndarray, arguments: tuple) -> np.ndarray:
    """The mass matrix at q (kinematic_tree_kernel with it), for KinematicsResults.mass_matrix_v
    on first use (a module function, so that a result waiting for it still pickles)."""
    return kinematic_tree_kernel(q, v, *arguments, True)[2]


def _stack_jacobians_compiled(J_Cm_v, jacobians, v):
    """robot.kinematics.stack_jacobians by its compiled twin (kinematics_stack_kernel, tested equal
    to it) for the four end effectors."""
    if len(jacobians) != 4:
        return stack_jacobians(J_Cm_v, jacobians, v)
    return kinematics_stack_kernel(J_Cm_v, *jacobians, v)


def mass_matrix_gives_com_jacobian(plant: MultibodyPlant) -> bool:
    """Whether the CoM Jacobian is rows 3-5 of the mass matrix over the mass, as for TORO; raises
    ValueError unless the CoM Jacobian's translational base block is the identity.

    With Drake's floating base (v[3:6] the pelvis origin's velocity in the world, which moves
    every body one for one), the momentum conjugate to v[3:6] is the robot's linear momentum,
    m v_WCm = m J_Cm v: rows 3-5 of M(q) are m J_Cm. CalcMassMatrix (composite bodies) costs a
    sixth of CalcJacobianCenterOfMassTranslationalVelocity (a Jacobian per body). Both facts are
    structural, not state-dependent: they are checked at one generic configuration (every joint
    turned by a fixed pseudo-random angle within its limits) against Drake's Jacobian.
    """
    context = plant.CreateDefaultContext()
    q = plant.GetPositions(context)
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    rng = np.random.default_rng(0)
    for i in range(7, len(q)):
        lo, hi = max(lower[i], -0.5), min(upper[i], 0.5)
        q[i] = rng.uniform(lo, hi) if hi > lo else q[i]
    plant.SetPositions(context, q)
    world = plant.world_frame()
    J_Cm_v = plant.CalcJacobianCenterOfMassTranslationalVelocity(
        context, JacobianWrtVariable.kV, world, world
    )
    if np.abs(J_Cm_v[:, 3:6] - np.eye(3)).max() > 1e-9:
        raise ValueError("the CoM Jacobian's translational base block is not the identity")
    J_mm = plant.CalcMassMatrix(context)[3:6] / plant.CalcTotalMass(context)
    return bool(np.abs(J_mm - J_Cm_v).max() <= 1e-12 * max(1.0, np.abs(J_Cm_v).max()))


def _placeholder() -> KinematicsResults:
    z = np.zeros(0)
    return KinematicsResults(
        0.0, z, z, z, 0.0, np.zeros(3), np.zeros(3), z, RigidTransform(), np.zeros(6), {}
    )
