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

import functools
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

END_EFFECTOR_FRAMES = {
    "right_foot": "r_sole",
    "left_foot": "l_sole",
    "right_hand": "r_hand_point",
    "left_hand": "l_hand_point",
}
FEET = ("right_foot", "left_foot")
_I3 = np.eye(3)
HANDS = ("right_hand", "left_hand")
# KinematicsResults.pose_stack's order after X_WC (the end effector positions output relies on it).
assert tuple(END_EFFECTOR_FRAMES) == FEET + HANDS


class _LazyTransform:
    """A pose attribute that may be set as a RigidTransform or as its 4 x 4 matrix, and reads as a
    RigidTransform (made from the matrix on first read and kept); stored as "_" + its name."""

    def __set_name__(self, owner, name: str) -> None:
        self._stored = "_" + name

    def __get__(self, instance, owner=None):
        if instance is None:
            return self
        X = getattr(instance, self._stored)
        if not isinstance(X, RigidTransform):
            X = RigidTransform(X)
            setattr(instance, self._stored, X)
        return X

    def __set__(self, instance, X: RigidTransform | np.ndarray) -> None:
        setattr(instance, self._stored, X)


class EndEffectorState:
    """One end-effector frame E.

    X_WE: pose in the world. V_WE: spatial velocity [w; v] of E's origin in W
    (rad/s, m/s). J_v: 6 x 31 Jacobian of V_WE w.r.t. Drake's v.
    J_nu: 6 x 31 Jacobian w.r.t. the paper's nu; its first six columns are the
    adjoint Ad (CoM-frame motion to E motion), the rest Jbar (joint rates).

    X_WE may be given as a RigidTransform or as its 4 x 4 matrix; from a matrix the RigidTransform
    is made on first use (the compiled kinematics give matrices, and most steps read none).
    """

    __slots__ = ("_X_WE", "V_WE", "J_v", "J_nu")

    def __init__(
        self, X_WE: RigidTransform | np.ndarray, V_WE: np.ndarray, J_v: np.ndarray, J_nu: np.ndarray
    ):
        self._X_WE = X_WE
        self.V_WE = V_WE
        self.J_v = J_v
        self.J_nu = J_nu

    X_WE = _LazyTransform()

    @property
    def Ad(self) -> np.ndarray:
        return self.J_nu[:, :6]

    @property
    def Jbar(self) -> np.ndarray:
        return self.J_nu[:, 6:]

    def __repr__(self) -> str:
        return f"EndEffectorState(X_WE={self.X_WE!r}, V_WE={self.V_WE!r})"


@dataclass
class EndEffectorStack:
    """The end effectors' Jacobians and velocities as one stack, 6 rows each in ``names`` order:
    J_v and J_nu (6 n x 31), V_WE (6 n, [w; v] per end effector). Each EndEffectorState holds
    views of these."""

    names: tuple[str, ...]
    J_v: np.ndarray
    J_nu: np.ndarray
    V_WE: np.ndarray


def end_effector_states(stack: EndEffectorStack, poses: np.ndarray) -> dict[str, EndEffectorState]:
    """Each end effector's state from the stack (views of its rows) and poses (1 + n, 4, 4: X_WC,
    then the end effectors' X_WE in the stack's order, as matrices)."""
    states = {}
    for k, name in enumerate(stack.names):
        rows = slice(6 * k, 6 * k + 6)
        states[name] = EndEffectorState(poses[1 + k], stack.V_WE[rows], stack.J_v[rows], stack.J_nu[rows])
    return states


class KinematicsResults:
    """The robot's kinematics at one instant (see the module docstring for frames).

    Fields: time_s; q (32), v (31), nu (31); mass_kg; p_WCm, v_WCm (m, m/s);
    J_Cm_v (3 x 31); X_WC (CoM frame pose), V_WC (6, [w; v] at Cm); end_effectors
    by name; S, S_inv (31 x 31, nu = S v) computed on request; mass_matrix_v (31 x 31, Drake's
    M(q) in v, kg and kg m^2) when the producer gives it (computed on first use when it gives a
    function for it), else None; mass_matrix_nu, M in the
    paper's nu (S^-T M S^-1), on request; stack, the end effectors' Jacobians and velocities as
    one EndEffectorStack when the producer made them so (None otherwise); pose_stack, X_WC and
    the end effectors' poses as matrices (pose_stack, given by the producer or made on first use).

    X_WC may be given as a RigidTransform or as its 4 x 4 matrix (made a RigidTransform on first
    use, as EndEffectorState.X_WE). A KinematicsResults is one instant's: nothing changes it after,
    and its arrays are read-only by contract (not by flag: the compiled kinematics give writable
    ones, shared by the fields made on first use, X_WC a view of pose_stack[0] and the mass matrix
    computed from q and v).
    """

    def __init__(
        self,
        time_s: float,
        q: np.ndarray,
        v: np.ndarray,
        nu: np.ndarray,
        mass_kg: float,
        p_WCm: np.ndarray,
        v_WCm: np.ndarray,
        J_Cm_v: np.ndarray,
        X_WC: RigidTransform | np.ndarray,
        V_WC: np.ndarray,
        end_effectors: dict[str, EndEffectorState] | None = None,
        mass_matrix_v: np.ndarray | None = None,
        stack: EndEffectorStack | None = None,
        pose_stack: np.ndarray | None = None,
    ):
        self.time_s = time_s
        self.q = q
        self.v = v
        self.nu = nu
        self.mass_kg = mass_kg
        self.p_WCm = p_WCm
        self.v_WCm = v_WCm
        self.J_Cm_v = J_Cm_v
        self._X_WC = X_WC
        self.V_WC = V_WC
        self._end_effectors = end_effectors
        self._mass_matrix_v = mass_matrix_v
        self.stack = stack
        if pose_stack is not None:
            # In the instance's dict, the attribute reads without a call (pose_stack is a
            # cached_property: a non-data descriptor, which the instance's dict shadows).
            self.__dict__["pose_stack"] = pose_stack

    @property
    def end_effectors(self) -> dict[str, EndEffectorState]:
        """The end effectors by name. Where the producer gave none but the stack and the pose
        stack, they are made from those on first use (views of the stack, the poses as matrices):
        the per-step consumers read the stacks."""
        ees = self._end_effectors
        if ees is None:
            stack = self.stack
            poses = self.__dict__.get("pose_stack")
            ees = {} if stack is None or poses is None else end_effector_states(stack, poses)
            self._end_effectors = ees
        return ees

    @end_effectors.setter
    def end_effectors(self, ees: dict[str, EndEffectorState]) -> None:
        self._end_effectors = ees

    @property
    def mass_matrix_v(self) -> np.ndarray | None:
        """M(q) in Drake's v (31 x 31), or None; a producer may give a function that computes it,
        called on first use (the per-step consumers need none)."""
        M = self._mass_matrix_v
        if callable(M):
            M = self._mass_matrix_v = M()
        return M

    @mass_matrix_v.setter
    def mass_matrix_v(self, M: np.ndarray | None) -> None:
        self._mass_matrix_v = M

    X_WC = _LazyTransform()

    @functools.cached_property
    def pose_stack(self) -> np.ndarray:
        """(5, 4, 4): X_WC, then the right foot's, left foot's, right hand's and left hand's X_WE,
        as homogeneous matrices (the compiled kernels' layout, teleop_drake.maths.kernels),
        computed on first use and kept when the producer did not give it."""
        ees = self.end_effectors
        stack = np.empty((5, 4, 4))  # filled in place: 2 us less than np.stack of five
        stack[0] = self.X_WC.GetAsMatrix4()
        for k, name in enumerate(FEET + HANDS):
            stack[k + 1] = ees[name].X_WE.GetAsMatrix4()
        return stack

    @property
    def mass_matrix_nu(self) -> np.ndarray | None:
        """M in the paper's coordinates (31 x 31): the kinetic energy is nu^T M_nu nu / 2."""
        if self.mass_matrix_v is None:
            return None
        S_inv = self.S_inv
        return S_inv.T @ self.mass_matrix_v @ S_inv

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


_KV = JacobianWrtVariable.kV


def stack_jacobians(
    J_Cm_v: np.ndarray, jacobians: list[np.ndarray], v: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(J_all, V_all, nu, J_nu): one stack J_all = [J_Cm; J_v of each end effector] (3 + 6 n, nv),
    so that one product V_all = J_all v gives v_WCm and every V_WE; nu, v with its translational
    base velocity replaced by v_WCm; and J_nu (6 n, nv), jacobian_in_paper_coordinates of the end
    effectors in one product: J_nu = J_v - J_lin J_Cm, then the translational base columns
    (where J_Cm is I) set back to J_v's (J_lin). (maths.kernels.kinematics_stack_kernel is its
    compiled twin for four end effectors, which RobotKinematics passes in.)"""
    J_all = np.concatenate([J_Cm_v, *jacobians])
    J_v = J_all[3:]
    V_all = J_all @ v
    nu = v.copy()
    nu[3:6] = V_all[:3]
    J_lin = J_v[:, 3:6]
    J_nu = J_v - J_lin @ J_Cm_v
    J_nu[:, 3:6] = J_lin
    return J_all, V_all, nu, J_nu


def compute_robot_kinematics(
    plant: MultibodyPlant, plant_context, frames: dict | None = None, mass_kg: float | None = None
) -> KinematicsResults:
    """Computes a KinematicsResults from a plant context whose state is already set.

    Requires Drake's floating base convention (the CoM Jacobian's block for the
    pelvis's translational velocity is the identity), which is checked.
    """
    frames = frames or {name: plant.GetFrameByName(f) for name, f in END_EFFECTOR_FRAMES.items()}
    kin = compute_robot_kinematics_prepared(
        plant,
        plant_context,
        tuple(frames),
        tuple(frames.values()),
        plant.CalcTotalMass(plant_context) if mass_kg is None else mass_kg,
        plant.GetBodyByName("pelvis"),
        plant.GetPositions(plant_context),
        plant.GetVelocities(plant_context),
        plant_context.get_time(),
        True,
    )
    kin.mass_matrix_v = plant.CalcMassMatrix(plant_context)
    return kin


def compute_robot_kinematics_prepared(
    plant: MultibodyPlant,
    plant_context,
    names: tuple,
    frames: tuple,
    mass_kg: float,
    pelvis,
    q,
    v,
    time_s,
    check,
    world=None,
    J_Cm_v=None,
    stack=stack_jacobians,
) -> KinematicsResults:
    """compute_robot_kinematics with everything looked up beforehand (the per-step path).

    J_Cm_v: the CoM Jacobian when the caller has it (see RobotKinematics), else Drake's. stack:
    stack_jacobians or a function like it (RobotKinematics passes its compiled twin).
    The end effectors' Jacobians and velocities are computed as one stack
    (6 rows per end effector, in ``names`` order); each EndEffectorState holds
    views of it, and the stack is the result's ``stack`` (for the balancer).
    """
    if world is None:
        world = plant.world_frame()
    p_WCm = plant.CalcCenterOfMassPositionInWorld(plant_context)
    if J_Cm_v is None:
        J_Cm_v = plant.CalcJacobianCenterOfMassTranslationalVelocity(plant_context, _KV, world, world)
    if check and np.abs(J_Cm_v[:, 3:6] - _I3).max() > 1e-9:
        raise ValueError("the CoM Jacobian's translational base block is not the identity")
    X_WC = RigidTransform(plant.EvalBodyPoseInWorld(plant_context, pelvis).rotation(), p_WCm)
    # A fresh writable offset: Drake's bindings take a read-only array only after a second pass
    # over the overloads (a Jacobian call 5.8 against 4.9 us), and a shared writable one could be
    # changed by anyone.
    origin = np.zeros(3)
    jacobians = [
        plant.CalcJacobianSpatialVelocity(plant_context, _KV, frame, origin, world, world) for frame in frames
    ]
    J_all, V_all, nu, J_nu = stack(J_Cm_v, jacobians, v)
    J_v = J_all[3:]
    V = V_all[3:]
    end_effectors = {}
    for k, name in enumerate(names):
        rows = slice(6 * k, 6 * k + 6)
        end_effectors[name] = EndEffectorState(
            plant.CalcRelativeTransform(plant_context, world, frames[k]), V[rows], J_v[rows], J_nu[rows]
        )
    # v_WCm: the CoM velocity row of the product (the same numbers as nu[3:6], not a view of nu).
    kin = KinematicsResults(
        time_s,
        q,
        v,
        nu,
        mass_kg,
        p_WCm,
        V_all[:3],
        J_Cm_v,
        X_WC,
        nu[:6].copy(),
        end_effectors,
        stack=EndEffectorStack(tuple(names), J_v, J_nu, V),
    )
    if tuple(names) == FEET + HANDS:
        _ = kin.pose_stack  # made now, by the producer, rather than on a consumer's first use
    return kin
