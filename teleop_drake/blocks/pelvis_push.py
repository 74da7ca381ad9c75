"""PelvisPush: an analysis input, a force at the pelvis (teleop_drake.analysis.frequency)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.systems.framework import LeafSystem


class PelvisPush(LeafSystem):
    """A force at the pelvis's origin, for the plant's ``applied_spatial_force`` input.

    .. pydrake_system::

        name: PelvisPush
        input_ports:
        - pelvis_force
        output_ports:
        - applied_spatial_forces

    Ports:
        pelvis_force: 3, f_Po_W, the force applied at the pelvis's origin Po, world frame, N.
        applied_spatial_forces: abstract list of one ExternallyAppliedSpatialForce (zero
            torque). Direct feedthrough.
    """

    def __init__(self, plant: MultibodyPlant, body_name: str = "pelvis"):
        super().__init__()
        self._body_index = plant.GetBodyByName(body_name).index()
        self.pelvis_force_input = self.DeclareVectorInputPort("pelvis_force", 3)
        self.applied_spatial_forces_output = self.DeclareAbstractOutputPort(
            "applied_spatial_forces",
            alloc=lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            calc=self._calc,
        )

    def _calc(self, context, output):
        force = ExternallyAppliedSpatialForce()
        force.body_index = self._body_index
        force.p_BoBq_B = np.zeros(3)
        force.F_Bq_W = SpatialForce(
            tau=np.zeros(3), f=np.asarray(self.pelvis_force_input.Eval(context), float)
        )
        output.set_value([force])
