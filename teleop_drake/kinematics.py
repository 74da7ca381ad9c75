"""Shared kinematics: everything the controllers need, computed once per step.

Coordinates. Drake's MultibodyPlant uses v = (w_WP, v_WPo, qdot): the pelvis
P's angular velocity and origin velocity in the world W, then the 25 joint
rates. The paper (and Henze et al. 2016) use nu = (v_c, qdot), with v_c the
spatial velocity (w_WC, v_WCm) of the CoM frame C: origin at the CoM Cm,
orientation of the pelvis. The change of coordinates is nu = S v with

    S = [[I3, 0,   0 ],
         [Jw, Jv,  Jq],      (J_Cm = [Jw Jv Jq], the CoM's translational Jacobian)
         [0,  0,   I ]]

so that a Jacobian in the paper's coordinates is J_nu = J_v S^-1. In these
coordinates gravity acts on the first six rows only, which is why the
balancer's joint torques need no gravity term (paper eq. 7). Joint torques are
the same in both coordinate systems (S^-T maps [0; tau] to [0; tau]).

Spatial vectors follow Drake's order: velocities [w; v], forces [tau; f].
End-effector names: ``right_foot``, ``left_foot`` (sole centres S),
``right_hand``, ``left_hand`` (hand points H).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

END_EFFECTOR_FRAMES = {
    "right_foot": "r_sole",
    "left_foot": "l_sole",
    "right_hand": "r_hand_point",
    "left_hand": "l_hand_point",
}
FEET = ("right_foot", "left_foot")
_I3 = np.eye(3)
HANDS = ("right_hand", "left_hand")


@dataclass
class EndEffectorState:
    """One end-effector frame E.

    X_WE: pose in the world. V_WE: spatial velocity [w; v] of E's origin in W
    (rad/s, m/s). J_v: 6 x 31 Jacobian of V_WE w.r.t. Drake's v.
    J_nu: 6 x 31 Jacobian w.r.t. the paper's nu; its first six columns are the
    adjoint Ad (CoM-frame motion to E motion), the rest Jbar (joint rates).
    """

    X_WE: RigidTransform
    V_WE: np.ndarray
    J_v: np.ndarray
    J_nu: np.ndarray

    @property
    def Ad(self) -> np.ndarray:
        return self.J_nu[:, :6]

    @property
    def Jbar(self) -> np.ndarray:
        return self.J_nu[:, 6:]


@dataclass
class RobotKinematics:
    """The robot's kinematics at one instant (see the module docstring for frames).

    Fields: time_s; q (32), v (31), nu (31); mass_kg; p_WCm, v_WCm (m, m/s);
    J_Cm_v (3 x 31); X_WC (CoM frame pose), V_WC (6, [w; v] at Cm); end_effectors
    by name; S, S_inv (31 x 31, nu = S v) computed on request.
    """

    time_s: float
    q: np.ndarray
    v: np.ndarray
    nu: np.ndarray
    mass_kg: float
    p_WCm: np.ndarray
    v_WCm: np.ndarray
    J_Cm_v: np.ndarray
    X_WC: RigidTransform
    V_WC: np.ndarray
    end_effectors: dict[str, EndEffectorState] = field(default_factory=dict)

    @property
    def S(self) -> np.ndarray:
        """nu = S v (31 x 31)."""
        return paper_coordinates(self.J_Cm_v)[0]

    @property
    def S_inv(self) -> np.ndarray:
        """v = S^-1 nu (31 x 31)."""
        return paper_coordinates(self.J_Cm_v)[1]

    @property
    def qdot_joints(self) -> np.ndarray:
        """The 25 joint rates, in plant velocity order (v[6:])."""
        return self.v[6:]


def jacobian_in_paper_coordinates(J_v: np.ndarray, J_Cm_v: np.ndarray) -> np.ndarray:
    """J_nu = J_v S^-1 without forming S^-1, for a base whose translational block of J_Cm is I.

    With Jv = I (Drake's floating base: v_WPo moves the CoM one for one),
    S^-1 = [[I, 0, 0], [-Jw, I, -Jq], [0, 0, I]], so J_nu differs from J_v only
    in its angular and joint columns.
    """
    J_nu = J_v.copy()
    J_lin = J_v[:, 3:6]
    J_nu[:, 0:3] -= J_lin @ J_Cm_v[:, 0:3]
    J_nu[:, 6:] -= J_lin @ J_Cm_v[:, 6:]
    return J_nu


def paper_coordinates(J_Cm_v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """S and S^-1 of nu = S v, from the CoM's translational Jacobian (3 x nv) in Drake's v."""
    nv = J_Cm_v.shape[1]
    S = np.eye(nv)
    S[3:6, :] = J_Cm_v
    Jv_inv = np.linalg.inv(J_Cm_v[:, 3:6])
    S_inv = np.eye(nv)
    # v_lin = Jv^-1 (nu_lin - Jw nu_ang - Jq nu_q)
    S_inv[3:6, :] = 0.0
    S_inv[3:6, 3:6] = Jv_inv
    S_inv[3:6, 0:3] = -Jv_inv @ J_Cm_v[:, 0:3]
    S_inv[3:6, 6:] = -Jv_inv @ J_Cm_v[:, 6:]
    return S, S_inv


def compute_robot_kinematics(
    plant: MultibodyPlant, plant_context, frames: dict | None = None, mass_kg: float | None = None
) -> RobotKinematics:
    """Computes a RobotKinematics from a plant context whose state is already set.

    Requires Drake's floating base convention (the CoM Jacobian's block for the
    pelvis's translational velocity is the identity), which is checked.
    """
    frames = frames or {name: plant.GetFrameByName(f) for name, f in END_EFFECTOR_FRAMES.items()}
    world = plant.world_frame()
    q = plant.GetPositions(plant_context)
    v = plant.GetVelocities(plant_context)
    p_WCm = plant.CalcCenterOfMassPositionInWorld(plant_context)
    J_Cm_v = plant.CalcJacobianCenterOfMassTranslationalVelocity(plant_context, JacobianWrtVariable.kV, world, world)
    if np.abs(J_Cm_v[:, 3:6] - _I3).max() > 1e-9:
        raise ValueError("the CoM Jacobian's translational base block is not the identity")
    nu = v.copy()
    nu[3:6] = J_Cm_v @ v
    X_WP = plant.EvalBodyPoseInWorld(plant_context, plant.GetBodyByName("pelvis"))
    X_WC = RigidTransform(X_WP.rotation(), p_WCm)
    end_effectors = {}
    for name, frame in frames.items():
        J_v = plant.CalcJacobianSpatialVelocity(plant_context, JacobianWrtVariable.kV, frame, np.zeros(3), world, world)
        end_effectors[name] = EndEffectorState(
            X_WE=plant.CalcRelativeTransform(plant_context, world, frame),
            V_WE=J_v @ v,
            J_v=J_v,
            J_nu=jacobian_in_paper_coordinates(J_v, J_Cm_v),
        )
    return RobotKinematics(
        time_s=plant_context.get_time(),
        q=q,
        v=v,
        nu=nu,
        mass_kg=plant.CalcTotalMass(plant_context) if mass_kg is None else mass_kg,
        p_WCm=p_WCm,
        v_WCm=nu[3:6].copy(),
        J_Cm_v=J_Cm_v,
        X_WC=X_WC,
        V_WC=nu[:6].copy(),
        end_effectors=end_effectors,
    )


class RobotKinematicsSystem(LeafSystem):
    """Reads the plant state once per step; outputs every controller's kinematics.

    .. pydrake_system::

        name: RobotKinematicsSystem
        input_ports:
        - robot_state
        output_ports:
        - robot_kinematics
        - end_effector_positions_W
        - com_position_W

    Ports:
        robot_state: 63, the plant's [q; v] (m, rad, m/s, rad/s).
        robot_kinematics: abstract RobotKinematics (see teleop_drake.kinematics):
            CoM, end-effector poses, velocities and Jacobians in Drake's and
            the paper's coordinates. No other block recomputes Jacobians.
        end_effector_positions_W: 12, positions (world, m) of the right sole, left sole,
            right hand point and left hand point.
        com_position_W: 3, p_WCm, m.

    The plant context used for the computation is a scratch value in a cache
    entry; the output is cached and depends only on ``robot_state``.
    """

    def __init__(self, plant: MultibodyPlant):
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
        state_ticket = {self.input_port_ticket(self.robot_state_input.get_index())}
        self._kinematics_cache = self.DeclareCacheEntry(
            description="robot kinematics",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make(_placeholder()).Clone, calc=self._calc_kinematics
            ),
            prerequisites_of_calc=state_ticket,
        )
        self.robot_kinematics_output = self.DeclareAbstractOutputPort(
            "robot_kinematics",
            alloc=lambda: AbstractValue.Make(_placeholder()),
            calc=self._copy_kinematics,
            prerequisites_of_calc={self._kinematics_cache.ticket()},
        )
        self.end_effector_positions_output = self.DeclareVectorOutputPort(
            "end_effector_positions_W",
            12,
            lambda context, output: output.SetFromVector(
                np.concatenate(
                    [self._kinematics_cache.Eval(context).end_effectors[n].X_WE.translation() for n in END_EFFECTOR_FRAMES]
                )
            ),
            prerequisites_of_calc={self._kinematics_cache.ticket()},
        )
        self.com_position_output = self.DeclareVectorOutputPort(
            "com_position_W",
            3,
            lambda context, output: output.SetFromVector(self._kinematics_cache.Eval(context).p_WCm),
            prerequisites_of_calc={self._kinematics_cache.ticket()},
        )

    def _calc_kinematics(self, context, value):
        plant_context = self._scratch_plant_context.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()
        plant_context.SetTime(context.get_time())
        self._plant.SetPositionsAndVelocities(plant_context, self.robot_state_input.Eval(context))
        value.set_value(compute_robot_kinematics(self._plant, plant_context, self._frames, self._mass_kg))

    def _copy_kinematics(self, context, output):
        output.set_value(self._kinematics_cache.Eval(context))


def _placeholder() -> RobotKinematics:
    z = np.zeros(0)
    return RobotKinematics(0.0, z, z, z, 0.0, np.zeros(3), np.zeros(3), z, RigidTransform(), np.zeros(6), {})
