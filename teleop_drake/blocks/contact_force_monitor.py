"""Small systems that measure the simulation for logs and tests."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import ContactResults, MultibodyPlant
from pydrake.systems.framework import LeafSystem


def contact_force_on_bodies_W(
    plant: MultibodyPlant, contact_results: ContactResults, body_indices
) -> np.ndarray:
    """The ground's contact force (world, N) on each of the given bodies, (len(body_indices), 3)."""
    world = int(plant.world_body().index())
    rows = {int(index): k for k, index in enumerate(body_indices)}
    out = [[0.0, 0.0, 0.0] for _ in rows]
    # Floats, not numpy rows: a run calls this every step (about 40 against 23 us for 8 contacts).
    for i in range(contact_results.num_point_pair_contacts()):
        info = contact_results.point_pair_contact_info(i)
        a, b = int(info.bodyA_index()), int(info.bodyB_index())
        if b == world and a in rows:
            row, sign = out[rows[a]], -1.0
        elif a == world and b in rows:
            row, sign = out[rows[b]], 1.0
        else:
            continue
        fx, fy, fz = info.contact_force().tolist()
        row[0] += sign * fx
        row[1] += sign * fy
        row[2] += sign * fz
    return np.array(out).reshape(len(rows), 3)


def contact_force_on_robot_W(plant: MultibodyPlant, contact_results: ContactResults) -> np.ndarray:
    """The sum of all point-contact forces acting on the robot, in the world frame (N).

    Drake reports ``contact_force()`` as the force on body B of each pair; when
    the robot's body is A (the world is B) the force on it is the opposite.
    """
    world = plant.world_body().index()
    total = np.zeros(3)
    for i in range(contact_results.num_point_pair_contacts()):
        info = contact_results.point_pair_contact_info(i)
        f_Bc_W = info.contact_force()
        if info.bodyB_index() == world:
            total -= f_Bc_W
        elif info.bodyA_index() == world:
            total += f_Bc_W
    return total


class ContactForceMonitor(LeafSystem):
    """Sums the ground's contact forces on the robot.

    .. pydrake_system::

        name: ContactForceMonitor
        input_ports:
        - contact_results
        output_ports:
        - contact_force_on_robot
        - foot_normal_forces

    Ports:
        contact_results: abstract ContactResults from the plant.
        contact_force_on_robot: 3, f_W (N), the total ground force on the robot
            in world coordinates; its z entry is the sum of normal forces on flat ground.
        foot_normal_forces: 2, the ground's vertical force on the right and the left foot, N.
    """

    def __init__(self, plant: MultibodyPlant):
        super().__init__()
        self._plant = plant
        self.contact_results_input = self.DeclareAbstractInputPort(
            "contact_results", plant.get_contact_results_output_port().Allocate()
        )
        self.contact_force_output = self.DeclareVectorOutputPort(
            "contact_force_on_robot",
            3,
            self._calc,
            prerequisites_of_calc={self.input_port_ticket(self.contact_results_input.get_index())},
        )

        self._feet = [plant.GetBodyByName("r_foot").index(), plant.GetBodyByName("l_foot").index()]
        self.foot_normal_forces_output = self.DeclareVectorOutputPort(
            "foot_normal_forces",
            2,
            lambda context, output: output.SetFromVector(
                contact_force_on_bodies_W(self._plant, self.contact_results_input.Eval(context), self._feet)[
                    :, 2
                ]
            ),
            prerequisites_of_calc={self.input_port_ticket(self.contact_results_input.get_index())},
        )

    def _calc(self, context, output):
        output.SetFromVector(contact_force_on_robot_W(self._plant, self.contact_results_input.Eval(context)))
