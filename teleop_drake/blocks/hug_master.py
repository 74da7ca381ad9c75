"""HugMaster: the HUG bimanual haptic master block, eq. (8) (the device's maths in teleop_drake.maths.master)."""

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem, NumericParameterIndex, ValueProducer

from teleop_drake.common.errors import UserError
from teleop_drake.common.validation import require_positive
from teleop_drake.maths.master import (
    ARMS,
    PACKED,
    MasterConfig,
    MasterLaw,
    handle_positions,
    handle_quaternions,
    handle_twists,
    initial_master_state,
    master_state,
    validate_master_config,
)

DEVICE_PARAMETERS = (
    "translational_mass_kg",
    "rotational_inertia_kg_m2",
    "translational_friction_N_s_per_m",
    "rotational_friction_N_m_s_per_rad",
)


class HugMaster(LeafSystem):
    """The HUG bimanual haptic master, eq. (8), with the operator-fault dead-man.

    .. pydrake_system::

        name: HugMaster
        input_ports:
        - haptic_force
        - operator_force
        - clutch
        - operator_sample_time
        output_ports:
        - handle_positions
        - handle_quaternions
        - handle_twists
        - coupled_handle_twists
        - operator_fault

    Ports (world frame = the robot's world frame; right arm then left arm):
        haptic_force: 12, F_m, [tau; f] per arm (N m, N), rendered by the controller.
            Non-finite entries are taken as zero.
        operator_force: 12, F_h, [tau; f] per arm (N m, N), the human's. A non-finite
            one is fault 1 and the step uses zero operator force.
        clutch: 2, 1.0 = clutched (right, left): the arm's handle moves freely but is not
            coupled to the robot.
        operator_sample_time: 1, s, when the operator source produced its current sample
            (a sample older than operator_timeout_s is fault 3). With
            operator_samples_every_step (a source that gives a sample every step, as the
            scripted, human and interactive operators do) it is not read and may be left
            unconnected: every step's sample is the current time's.
        handle_positions: 6, m. handle_quaternions: 8, wxyz per arm.
        handle_twists: 12, [w; v] per arm (rad/s, m/s).
        coupled_handle_twists: 12, the twists, zero for a clutched arm and for both arms
            while a fault is active (the robot's hands then hold their pose): what the device
            passes to the robot, latched at each update from the new twists, the clutch read
            then and the new fault code (a state group, as a device's controller holds the
            command it sends for a period).
        operator_fault: 1, the active fault: 0 none, 1 non-finite operator force, 2 a pose
            jump larger than max_speed_m_s * time_step_s, 3 operator timeout.

    Outputs depend on the state only, so the device has no direct feedthrough from its
    inputs. A fault detected in the update at t shows from
    t + dt on. The device model always follows master_step (a fault changes only the
    coupling).

    State (discrete, period time_step_s): the device, master_step's 26-vector (per arm p,
    quaternion wxyz, w, v), held as three groups, the handle positions (6), quaternions (8)
    and twists (12) (the three outputs of the same names are those groups; device_state()
    gives the 26-vector); the coupled twists (12, the output of that name); and the fault
    state [active code, time of the last fault event (s)]. Parameters: device_parameters (4): translational_mass_kg,
    rotational_inertia_kg_m2, translational_friction_N_s_per_m,
    rotational_friction_N_m_s_per_rad (see MasterConfig for the model and where the
    defaults come from).
    """

    def __init__(
        self,
        config: MasterConfig,
        initial_handle_poses: dict[str, RigidTransform],
        time_step_s: float = 0.001,
        operator_samples_every_step: bool = False,
    ):
        """operator_samples_every_step: the operator source gives a sample every step, so its
        sample time is always the current time and the operator_sample_time input is not read
        (no call into Python a step for it); False (the default) reads it, and then it must be
        connected: the timeout guards against a source that stalls."""
        super().__init__()
        validate_master_config(config)
        self._operator_samples_every_step = bool(operator_samples_every_step)
        require_positive(time_step_s, "time_step_s")
        self.time_step_s = float(time_step_s)
        for arm in ARMS:
            if arm not in initial_handle_poses:
                raise UserError(
                    f"initial_handle_poses needs a {arm!r} pose, got keys {sorted(initial_handle_poses)}"
                )
        self._config = config
        self.haptic_force_input = self.DeclareVectorInputPort("haptic_force", 12)
        self.operator_force_input = self.DeclareVectorInputPort("operator_force", 12)
        self.clutch_input = self.DeclareVectorInputPort("clutch", 2)
        self.operator_sample_time_input = self.DeclareVectorInputPort("operator_sample_time", 1)
        self.device_parameters_index = self.DeclareNumericParameter(
            BasicVector(np.array([getattr(config, name) for name in DEVICE_PARAMETERS], float))
        )
        # The device state in three groups, one per output, so that those are state output ports
        # (no Python call a step); device_state() puts them together in master_step's layout.
        x0 = initial_master_state(initial_handle_poses)
        self.handle_positions_state_index = self.DeclareDiscreteState(handle_positions(x0))
        self.handle_quaternions_state_index = self.DeclareDiscreteState(handle_quaternions(x0))
        self.handle_twists_state_index = self.DeclareDiscreteState(handle_twists(x0))
        self._device_groups = (
            self.handle_positions_state_index,
            self.handle_quaternions_state_index,
            self.handle_twists_state_index,
        )
        # The twists the robot follows (coupled_twists of the twists, the clutch and the fault
        # code), latched at each update: a state output port, no call into Python a step.
        self.coupled_twists_state_index = self.DeclareDiscreteState(np.zeros(12))
        self.fault_state_index = self.DeclareDiscreteState(np.zeros(2))
        self.DeclarePeriodicDiscreteUpdateEvent(self.time_step_s, 0.0, self._update)
        # The MasterConfig with the context's device parameters, rebuilt only when they change.
        self._model_config_cache = self.DeclareCacheEntry(
            description="master config with the device parameters",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make((config, MasterLaw(config))).Clone,
                calc=lambda context, value: value.set_value(self._calc_model_config(context)),
            ),
            prerequisites_of_calc={
                self.numeric_parameter_ticket(NumericParameterIndex(int(self.device_parameters_index)))
            },
        )

        self.handle_positions_output = self.DeclareStateOutputPort(
            "handle_positions", self.handle_positions_state_index
        )
        self.handle_quaternions_output = self.DeclareStateOutputPort(
            "handle_quaternions", self.handle_quaternions_state_index
        )
        self.handle_twists_output = self.DeclareStateOutputPort(
            "handle_twists", self.handle_twists_state_index
        )
        self.coupled_handle_twists_output = self.DeclareStateOutputPort(
            "coupled_handle_twists", self.coupled_twists_state_index
        )
        self.operator_fault_output = self.DeclareVectorOutputPort(
            "operator_fault",
            1,
            lambda context, out: out.SetFromVector(self.fault_state(context)[:1]),
            prerequisites_of_calc={self.discrete_state_ticket(self.fault_state_index)},
        )

    def device_state(self, context) -> np.ndarray:
        """The 26-vector state of master_step (per arm p, quaternion wxyz, w, v) in ``context``."""
        return master_state(*(context.get_discrete_state(index).get_value() for index in self._device_groups))

    def fault_state(self, context) -> np.ndarray:
        """[active fault code, time of the last fault event (s)] in ``context``."""
        return context.get_discrete_state(self.fault_state_index).get_value()

    def set_handle_poses(self, context, poses: dict[str, RigidTransform]) -> None:
        """Puts both handles at rest at ``poses`` in ``context``."""
        x = initial_master_state(poses)
        for index, part in zip(
            self._device_groups, (handle_positions(x), handle_quaternions(x), handle_twists(x)), strict=True
        ):
            context.SetDiscreteState(int(index), part)
        context.SetDiscreteState(int(self.coupled_twists_state_index), np.zeros(12))  # at rest

    def model_config(self, context) -> MasterConfig:
        """The MasterConfig with the device parameters in ``context`` (cached while they do not
        change; do not modify it)."""
        return self._model_config_cache.Eval(context)[0]

    def _calc_model_config(self, context) -> tuple[MasterConfig, MasterLaw]:
        """(the MasterConfig with the context's device parameters, its MasterLaw)."""
        values = context.get_numeric_parameter(int(self.device_parameters_index)).get_value()
        config = dataclasses.replace(
            self._config, **dict(zip(DEVICE_PARAMETERS, map(float, values), strict=True))
        )
        return config, MasterLaw(config)

    def _update(self, context, discrete_state):
        state = context.get_discrete_state()
        positions_index, quaternions_index, twists_index = self._device_groups
        t = context.get_time()
        code, last_event_s = state.get_vector(self.fault_state_index).get_value()
        # One packed result (master_update_parts_kernel's layout, PACKED): each group is set from
        # its view, the fault pair in one call.
        out = self._model_config_cache.Eval(context)[1].update_packed(
            state.get_vector(positions_index).get_value(),
            state.get_vector(quaternions_index).get_value(),
            state.get_vector(twists_index).get_value(),
            self.operator_force_input.EvalBasicVector(context).value(),
            self.haptic_force_input.EvalBasicVector(context).value(),
            self.time_step_s,
            t,
            t
            if self._operator_samples_every_step
            else float(self.operator_sample_time_input.EvalBasicVector(context).value()[0]),
            code,
            last_event_s,
            self.clutch_input.EvalBasicVector(context).value(),
        )
        discrete_state.set_value(positions_index, out[_POSITIONS])
        discrete_state.set_value(quaternions_index, out[_QUATERNIONS])
        discrete_state.set_value(twists_index, out[_TWISTS])
        discrete_state.set_value(self.coupled_twists_state_index, out[_COUPLED_TWISTS])
        discrete_state.set_value(self.fault_state_index, out[_FAULT])


_POSITIONS, _QUATERNIONS, _TWISTS, _COUPLED_TWISTS, _FAULT = (
    PACKED[name] for name in ("positions", "quaternions", "twists", "coupled_twists", "fault")
)
