"""The simulation Diagram (teleop_drake.builders.plant): structure, and the uncontrolled fall."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from teleop_drake.builders.plant import build_standing_diagram


def test_plant_configuration():
    """The plant is discrete at 1 ms with SAP and point contact, and starts at the keyframe (the CoM over
    the default polygon's centroid, x = +2 cm, midway between the feet)."""
    setup = build_standing_diagram()
    plant = setup.plant
    assert plant.time_step() == pytest.approx(0.001)
    assert plant.get_discrete_contact_approximation().name == "kSap"
    assert plant.get_contact_model().name == "kPoint"
    context = plant.CreateDefaultContext()
    p_WCm = plant.CalcCenterOfMassPositionInWorld(context)
    assert abs(p_WCm[0] - 0.02) < 1e-3 and abs(p_WCm[1]) < 1e-3
    names = [setup.diagram.GetSubsystemByName(n).get_name() for n in ("stand_in_controller",)]
    assert names == ["stand_in_controller"]


def test_unknown_controller_raises():
    """An unknown controller name is refused with its name in the message."""
    with pytest.raises(ValueError, match="balancing_act"):
        build_standing_diagram(controller="balancing_act")


def test_fall_without_controller_rests_on_ground():
    """With zero torques the robot falls, comes to rest, and no geometry is more than 5 cm into the ground."""
    setup = build_standing_diagram(controller="none")
    simulator = Simulator(setup.diagram)
    root = simulator.get_mutable_context()
    plant_context = setup.plant.GetMyContextFromRoot(root)
    sg_context = setup.scene_graph.GetMyContextFromRoot(root)
    deepest = 0.0
    for t in np.arange(0.1, 6.0 + 1e-9, 0.1):
        simulator.AdvanceTo(t)
        query = setup.scene_graph.get_query_output_port().Eval(sg_context)
        depths = [p.depth for p in query.ComputePointPairPenetration()]
        deepest = max([deepest, *depths])
    pelvis_z = setup.plant.GetPositions(plant_context)[6]
    assert pelvis_z < 0.4, "the robot did not fall"
    assert deepest < 0.05
    assert np.abs(setup.plant.GetVelocities(plant_context)).max() < 0.5, "not at rest"
    # Lying on the ground: several bodies other than the feet touch it.
    query = setup.scene_graph.get_query_output_port().Eval(sg_context)
    inspector = query.inspector()
    touching = {inspector.GetName(p.id_A) for p in query.ComputePointPairPenetration()}
    assert any("sole" not in name for name in touching)
