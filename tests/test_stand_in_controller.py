"""The stand-in standing controller: its static feedforward, and 5 s of standing (teleop_drake.blocks.stand_in_controller)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from teleop_drake.blocks.stand_in_controller import StandInController, static_standing_torques
from teleop_drake.robot.model import actuated_joint_indices, add_toro, load_keyframe, set_keyframe


def test_static_feedforward_balances_gravity():
    """Feedforward torques plus foot wrenches balance gravity in all 31 equations at the keyframe."""
    plant = MultibodyPlant(0.0)
    add_toro(plant)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    set_keyframe(plant, context, load_keyframe())
    soles = [plant.GetFrameByName("r_sole"), plant.GetFrameByName("l_sole")]
    u = static_standing_torques(plant, context, soles)
    tau_g = plant.CalcGravityGeneralizedForces(context)
    J = np.vstack(
        [
            plant.CalcJacobianSpatialVelocity(
                context, JacobianWrtVariable.kV, f, np.zeros(3), plant.world_frame(), plant.world_frame()
            )
            for f in soles
        ]
    )
    F = -np.linalg.pinv(J[:, :6].T) @ tau_g[:6]
    residual = tau_g + plant.MakeActuationMatrix() @ u + J.T @ F
    assert np.abs(residual).max() < 1e-8
    # The feet carry the weight: vertical forces sum to m g and both feet are loaded.
    weight = plant.CalcTotalMass(context) * 9.81
    assert F[5] + F[11] == pytest.approx(weight, rel=1e-9)
    assert F[5] > 0.3 * weight and F[11] > 0.3 * weight


def test_controller_output_pd_and_clipping():
    """The output is tau_ff + kp (q_des - q) - kd v, clipped at each actuator's effort limit."""
    plant = MultibodyPlant(0.001)
    add_toro(plant)
    plant.Finalize()
    n = plant.num_actuators()
    q_idx, v_idx = actuated_joint_indices(plant)
    controller = StandInController(plant, np.zeros(n), np.full(n, 1.0), np.full(n, 10.0), np.full(n, 2.0))
    context = controller.CreateDefaultContext()
    x = np.zeros(plant.num_positions() + plant.num_velocities())
    x[0] = 1.0
    x[q_idx] = 0.1
    x[plant.num_positions() + v_idx] = 0.5
    controller.robot_state_input.FixValue(context, x)
    np.testing.assert_allclose(controller.joint_torques_output.Eval(context), 1.0 - 1.0 - 1.0)
    x[q_idx] = -1000.0
    controller.robot_state_input.FixValue(context, x)
    limits = np.array([plant.get_joint_actuator(i).effort_limit() for i in plant.GetJointActuatorIndices()])
    np.testing.assert_allclose(controller.joint_torques_output.Eval(context), limits)


def test_standing_5s_pelvis_drift(standing_5s):
    """Standing for 5 s, the pelvis drifts less than 1 cm from where it started, at every sample."""
    drift = np.linalg.norm(standing_5s["p_WP"] - standing_5s["p_WP0"], axis=1)
    assert drift.max() < 0.01


def test_standing_5s_finite(standing_5s):
    """Nothing in the state becomes NaN or inf while standing."""
    assert np.all(np.isfinite(standing_5s["states"]))


def test_standing_5s_feet_carry_weight(standing_5s):
    """At the end of 5 s the normal contact forces sum to m g within 2 % (and no net horizontal force)."""
    f_W, weight = standing_5s["f_W"], standing_5s["weight_N"]
    assert f_W[2] == pytest.approx(weight, rel=0.02)
    assert np.linalg.norm(f_W[:2]) < 0.02 * weight
