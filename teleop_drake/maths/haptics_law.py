"""HapticsLaw: HapticFeedback's per-step path, compute_haptics (teleop_drake.maths.haptics) by its
compiled twins (teleop_drake.maths.kernels): haptics_step_kernel, the polygon's geometry and the law
in one call, and haptics_kernel, the law on a geometry given."""

from __future__ import annotations

import numpy as np

from teleop_drake.common.validation import all_finite
from teleop_drake.maths.command_limits import is_float_polygon
from teleop_drake.maths.haptics import HapticConfig, HapticResult, compute_haptics
from teleop_drake.maths.kernels import HAPTIC_SETTINGS, haptics_kernel, haptics_layout, haptics_step_kernel
from teleop_drake.robot.kinematics import FEET, HANDS, KinematicsResults

_NO_DESIRED_POSITIONS = np.zeros(9)
_FEET_THEN_HANDS = FEET + HANDS


class HapticsLaw:
    """compute_haptics with its settings as arrays, computed by its compiled twins (tested equal to
    it): :meth:`compute_from_polygon` (haptics_step_kernel, from the polygon's vertices) is the per-step
    path of HapticFeedback, :meth:`compute` (haptics_kernel) takes the geometry given. Where the
    kinematics carry no feet-then-hands stack, the polygon is not one the kernel takes, or the
    feet's Jacobian is singular (the reference then takes least squares), it is compute_haptics
    itself."""

    def __init__(self, config: HapticConfig):
        self.config = config
        self.settings = np.array([float(getattr(config, name)) for name in HAPTIC_SETTINGS])
        sign = -1.0 if config.damping_sign == "corrected" else 1.0
        # haptics_layout of each (packed length, nu_des length) met so far (the length: the polygon's edges).
        self._layouts: dict[tuple[int, int], dict] = {}
        self.damping = sign * np.array(
            [config.damping_rotational_N_m_s_per_rad, config.damping_translational_N_s_per_m], float
        )

    def _result(self, values: tuple, num_velocities: int) -> HapticResult | None:
        """The HapticResult of haptics_kernel's (or haptics_step_kernel's) tuple, its arrays views
        of the packed one (haptics_layout, nu_des of num_velocities); None where it is not ok (the
        caller then takes the references)."""
        H_b, packed, alpha, alpha_polygon, ok = values
        if not ok:
            return None
        key = (len(packed), num_velocities)
        layout = self._layouts.get(key)
        if layout is None:
            layout = self._layouts[key] = haptics_layout(key[0] - 50 - num_velocities, num_velocities)
        # The two hands' terms added as floats: np.sum of two is the same sum, 4 us more in the loop.
        return HapticResult.packed(
            packed,
            layout,
            H_b=H_b,
            H_d=float(packed[0]) + float(packed[1]),
            alpha=alpha,
            alpha_polygon=alpha_polygon,
        )

    def compute(
        self,
        kin: KinematicsResults,
        vertices: np.ndarray,
        handle_twists: np.ndarray,
        coupled_handle_twists: np.ndarray,
        desired_positions_W: np.ndarray | None,
        geometry: tuple[np.ndarray, np.ndarray, np.ndarray],
    ) -> HapticResult:
        """compute_haptics(kin, vertices, handle_twists, coupled_handle_twists, config,
        desired_positions_W, geometry)."""
        config = self.config
        stack = kin.stack
        if stack is not None and stack.names == _FEET_THEN_HANDS:
            use_desired = desired_positions_W is not None and all_finite(desired_positions_W)
            result = self._result(haptics_kernel(
                kin.p_WCm,
                np.ascontiguousarray(kin.pose_stack[3:5, :3, 3]),
                stack.J_nu,
                *geometry,
                desired_positions_W if use_desired else _NO_DESIRED_POSITIONS,
                use_desired,
                handle_twists,
                coupled_handle_twists,
                self.settings,
                config.guidance_enabled,
                self.damping,
            ), stack.J_nu.shape[1])  # fmt: skip
            if result is not None:
                return result
        return compute_haptics(
            kin, vertices, handle_twists, coupled_handle_twists, config, desired_positions_W, geometry
        )

    def compute_from_polygon(
        self,
        kin: KinematicsResults,
        vertices: np.ndarray,
        handle_twists: np.ndarray,
        coupled_handle_twists: np.ndarray,
        desired_positions_W: np.ndarray | None,
        geometry,
    ) -> HapticResult:
        """:meth:`compute` with the polygon's geometry in the same compiled call
        (haptics_step_kernel): HapticFeedback's step. geometry: a function of the vertices giving
        the (normals, offsets, distances) :meth:`compute` takes, called only where the kernel
        cannot take the polygon or the kinematics (then :meth:`compute`, and the references)."""
        stack = kin.stack
        if stack is not None and stack.names == _FEET_THEN_HANDS and is_float_polygon(vertices):
            result = self._result(haptics_step_kernel(
                kin.p_WCm,
                kin.pose_stack,
                stack.J_nu,
                vertices,
                _NO_DESIRED_POSITIONS if desired_positions_W is None else desired_positions_W,
                desired_positions_W is not None,
                handle_twists,
                coupled_handle_twists,
                self.settings,
                self.config.guidance_enabled,
                self.damping,
            ), stack.J_nu.shape[1])  # fmt: skip
            if result is not None:
                return result
        return self.compute(
            kin, vertices, handle_twists, coupled_handle_twists, desired_positions_W, geometry(vertices)
        )
