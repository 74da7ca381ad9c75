"""What the compiled kernels buy: each per-step function of the loop, its reference (numpy, Drake's
types, or Python floats) against its compiled twin in teleop_drake.maths.kernels, on the same inputs
(the robot standing at its keyframe, experiment III's settings), in one run, printed as times and
ratios (best of 7 repeats of 200 calls each).

    .venv/bin/python benchmarks/kernels_against_references.py [--calls 200] [--repeats 7]

The kernels' equality with their references (1e-9) is tested in tests/test_kernels.py; this only
times them. It also prints what the first compile costs (numba's on-disk cache cleared for a
fresh process is not measured here: see the README's "Compiled maths").
"""

from __future__ import annotations

import argparse
import time
import timeit

import numpy as np
from pydrake.systems.analysis import Simulator


def _best_us(function, number: int = 200, repeat: int = 7) -> float:
    return min(timeit.repeat(function, number=number, repeat=repeat)) / number * 1e6


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=200, help="calls per repeat (default 200)")
    parser.add_argument("--repeats", type=int, default=7, help="repeats; the best is kept (default 7)")
    args = parser.parse_args(argv)
    if args.calls < 1 or args.repeats < 1:
        parser.error(f"--calls and --repeats must be at least 1, got {args.calls} and {args.repeats}")
    from teleop_drake.blocks.robot_kinematics import RobotKinematics
    from teleop_drake.blocks.support_polygon import foot_contacts_from_kinematics
    from teleop_drake.builders.scenario import load_scenario
    from teleop_drake.builders.teleop import build_teleop_diagram
    from teleop_drake.maths import kernels
    from teleop_drake.maths.command_limits import (
        DesiredPoseLimits,
        initial_pose_references,
        limit_desired_poses,
    )
    from teleop_drake.maths.compliance import BalancerLaw, reference_balancer_command
    from teleop_drake.maths.haptics import compute_haptics, polygon_geometry
    from teleop_drake.maths.haptics_law import HapticsLaw
    from teleop_drake.maths.master import MasterLaw, master_update
    from teleop_drake.maths.null_space import (
        com_velocity_command,
        null_space_kernel_settings,
        task_jacobian_and_velocities,
    )
    from teleop_drake.maths.polygon import support_polygon
    from teleop_drake.maths.rotations import vector_to_pose
    from teleop_drake.robot.kinematics import stack_jacobians

    start = time.perf_counter()
    kernels.warm_up()
    print(f"warm_up (compile, or load from numba's cache): {time.perf_counter() - start:.2f} s")

    scenario = load_scenario("experiment3")
    diagram, systems = build_teleop_diagram(scenario)
    simulator = Simulator(diagram)
    simulator.Initialize()
    simulator.AdvanceTo(0.2)
    root = simulator.get_context()
    balancer = systems.balancing.balancer
    context = balancer.GetMyContextFromRoot(root)
    kin = balancer.robot_kinematics_input.Eval(context)
    polygon = balancer.support_polygon_input.Eval(context)
    poses = [vector_to_pose(port.Eval(context)) for port in balancer._pose_inputs]
    D = np.stack([X.GetAsMatrix4() for X in poses])
    hands = {"right_hand": poses[1], "left_hand": poses[2]}
    X_WH = {name: kin.end_effectors[name].X_WE for name in hands}
    limits = balancer._pose_limits
    config = scenario.balancer
    qp = balancer.wrench_qp_scratch.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()
    q_posture = context.get_numeric_parameter(balancer._q_posture).value().copy()
    law = BalancerLaw(config, balancer._limits, balancer._v_idx, balancer._arm_joints)
    haptic_config = scenario.teleop.haptics
    twists = np.linspace(-0.05, 0.05, 12)
    geometry = tuple(np.array(part, float) for part in polygon_geometry(polygon))
    haptics = HapticsLaw(haptic_config)
    master_config = scenario.teleop.master
    master = MasterLaw(master_config)
    state = np.zeros(26)
    state[3] = state[16] = 1.0
    nullspace = scenario.teleop.nullspace
    J, y = task_jacobian_and_velocities(kin, twists)
    settings = null_space_kernel_settings(nullspace)
    nu_des = np.linspace(-0.01, 0.01, 31)
    polygon_block = systems.balancing.support_polygon
    f_min, weight = polygon_block._f_min_N, polygon_block._weight_N
    jacobians = [
        kin.end_effectors[name].J_v for name in ("right_foot", "left_foot", "right_hand", "left_hand")
    ]
    X_C0 = initial_pose_references({"com": poses[0], **hands})
    limits = DesiredPoseLimits(X_C0, config.limits)
    rows = [
        (
            "balancer law (demand, QP, torques)",
            lambda: reference_balancer_command(
                kin,
                poses[0],
                hands,
                config,
                qp,
                q_posture,
                balancer._limits,
                balancer._v_idx,
                balancer._arm_joints,
            ),
            lambda: law.command(kin, D, qp, q_posture),
        ),
        (
            "command limits",
            lambda: limit_desired_poses(
                poses[0], hands, kin.X_WC, kin.p_WCm, X_WH, polygon, X_C0, config.limits
            ),
            lambda: limits.apply(D, kin.pose_stack, kin.p_WCm, polygon),
        ),
        (
            "haptic feedback",
            lambda: compute_haptics(kin, polygon, twists, twists, haptic_config, None, geometry),
            lambda: haptics.compute(kin, polygon, twists, twists, None, geometry),
        ),
        (
            "null-space CoM command",
            lambda: com_velocity_command(kin, twists, nu_des, nullspace),
            lambda: kernels.com_velocity_command_kernel(
                J, y, nu_des, settings.first_term, settings.gain, settings.com_speeds
            ),
        ),
        (
            "support polygon",
            lambda: support_polygon(foot_contacts_from_kinematics(kin, polygon_block._cops), f_min, weight),
            lambda: kernels.support_polygon_kernel(
                kin.pose_stack[1:3], polygon_block._cop_array, f_min / weight
            ),
        ),
        (
            "kinematics' Jacobian stack",
            lambda: stack_jacobians(kin.J_Cm_v, jacobians, kin.v),
            lambda: kernels.kinematics_stack_kernel(kin.J_Cm_v, *jacobians, kin.v),
        ),
        (
            "HUG master step and faults",
            lambda: master_update(state, twists, twists, master_config, 0.001, 1.0, 1.0, 0, 0.0),
            lambda: master.update(state, twists, twists, 0.001, 1.0, 1.0, 0, 0.0),
        ),
    ]

    def balancer_parts():
        limited_D, _ = balancer_limits.apply(D, kin.pose_stack, kin.p_WCm, polygon)
        share, _ = kernels.hand_share_kernel(kin.p_WCm[0], kin.p_WCm[1], polygon, config.limits.com_margin_m)
        return law.command(kin, limited_D, qp, q_posture, share)

    balancer_limits = balancer._pose_limits
    rows += [
        (
            "balancer step: parts against fused",
            balancer_parts,
            lambda: law.step(D, kin, polygon, balancer_limits, qp, q_posture),
        ),
        (
            "haptic feedback: parts against fused",
            lambda: haptics.compute(kin, polygon, twists, twists, None, polygon_geometry_kernel(polygon)[:3]),
            lambda: haptics.compute_from_polygon(kin, polygon, twists, twists, None, None),
        ),
    ]
    # The kinematics block's step: Drake's functions on its scratch plant context against the
    # compiled tree (teleop_drake.robot.kinematic_tree), on the standing state.
    plant = systems.balancing.plant
    x = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(root))
    steps = []
    for compiled in (False, True):
        block = RobotKinematics(plant, use_compiled_tree=compiled)
        block_context = block.CreateDefaultContext()
        block.robot_state_input.FixValue(block_context, x)
        value = block.robot_kinematics_output.Allocate()
        steps.append(lambda b=block, c=block_context, v=value: b._calc_kinematics(c, v))
    rows.append(("kinematics block's step (Drake's calls)", *steps))
    polygon_geometry_kernel = kernels.polygon_geometry_kernel
    print(f"{'function':38s} {'reference us':>13s} {'kernel us':>10s} {'ratio':>7s}")
    for name, reference, compiled in rows:
        a = _best_us(reference, args.calls, args.repeats)
        b = _best_us(compiled, args.calls, args.repeats)
        print(f"{name:38s} {a:13.1f} {b:10.1f} {a / b:7.1f}")


if __name__ == "__main__":
    main()
