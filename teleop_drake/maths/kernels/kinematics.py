"""The kinematics' stacking of Jacobians and velocities (teleop_drake.robot.kinematics), compiled."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def com_jacobian_from_mass_matrix_kernel(M, mass_kg):
    """robot_kinematics's J_Cm_v = M[3:6] / m (3, nv), C-ordered, from Drake's mass matrix M (nv, nv;
    column-major as Drake gives it: numpy divides such a row slice some ten times slower)."""
    nv = M.shape[1]
    J = np.empty((3, nv))
    for i in range(3):
        for j in range(nv):
            J[i, j] = M[3 + i, j] / mass_kg
    return J


@njit(cache=True, error_model="numpy")
def kinematics_stack_kernel(J_Cm_v, J_0, J_1, J_2, J_3, v):
    """robot.kinematics.stack_jacobians(J_Cm_v, (J_0, J_1, J_2, J_3), v): (J_all (3 + 24, nv), the
    CoM's translational Jacobian over the end effectors' spatial ones; V_all = J_all v; nu, v with
    its translational base velocity replaced by the CoM's; J_nu (24, nv), the end effectors'
    Jacobians in the paper's coordinates)."""
    nv = v.shape[0]
    J_all = np.empty((27, nv))
    J_all[:3] = J_Cm_v
    J_all[3:9] = J_0
    J_all[9:15] = J_1
    J_all[15:21] = J_2
    J_all[21:27] = J_3
    V_all = np.zeros(27)
    for i in range(27):
        total = 0.0
        for j in range(nv):
            total += J_all[i, j] * v[j]
        V_all[i] = total
    nu = v.copy()
    nu[3:6] = V_all[:3]
    # J_nu = J_v - J_lin J_Cm (J_lin: J_v's translational base columns), those columns then J_lin.
    J_nu = np.empty((24, nv))
    for i in range(24):
        a0, a1, a2 = J_all[3 + i, 3], J_all[3 + i, 4], J_all[3 + i, 5]
        for j in range(nv):
            J_nu[i, j] = J_all[3 + i, j] - (a0 * J_Cm_v[0, j] + a1 * J_Cm_v[1, j] + a2 * J_Cm_v[2, j])
        J_nu[i, 3], J_nu[i, 4], J_nu[i, 5] = a0, a1, a2
    return J_all, V_all, nu, J_nu
