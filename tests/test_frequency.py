"""Frequency response of the closed loop (teleop_drake.analysis.frequency): linear model against sine sweeps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from teleop_drake.analysis.frequency import FrequencyOptions, check_frequency_options
from teleop_drake.analysis.frequency_response import (
    bandwidth_hz,
    check_frequencies,
    compare_gain,
    fit_sinusoid,
    frequency_grid,
    frequency_response,
    hermitian_min_eigenvalues,
)
from teleop_drake.analysis.linearize import DiscreteLinearModel, get_discrete_state
from teleop_drake.analysis.operating_points import (
    DEFAULT_SWEEP_AXIS,
    PATHS,
    linearize_loop,
    path_response,
    standing_point,
)
from teleop_drake.analysis.sine_sweeps import sweep_point
from teleop_drake.common.errors import UserError

DT = 0.001


def first_order_model(mass: float = 3.0, damping: float = 7.0) -> DiscreteLinearModel:
    """v+ = (m v + dt F) / (m + dt b): the master handle along one axis, as a 1-state model."""
    a = mass / (mass + DT * damping)
    b = DT / (mass + DT * damping)
    one = np.ones((1, 1))
    return DiscreteLinearModel(
        a * one, b * one, one, 0 * one, np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), DT
    )


# ---------------------------------------------------------------------------
# Pure functions


def test_frequency_response_of_a_damped_mass_matches_its_closed_form():
    """G(z) = b / (z - a) of the implicit damped mass, evaluated at z = e^{j w dt}, and its low-frequency
    limit 1 / damping (m/s per N)."""
    model = first_order_model()
    f = np.array([0.01, 1.0, 50.0])
    G = frequency_response(model, f)[:, 0, 0]
    z = np.exp(1j * 2 * np.pi * f * DT)
    a, b = model.A[0, 0], model.B[0, 0]
    np.testing.assert_allclose(G, b / (z - a), rtol=1e-12)
    assert abs(G[0]) == pytest.approx(1 / 7.0, rel=1e-3)


def test_held_pairing_of_a_damper_is_positive_real_and_the_sampled_one_is_not():
    """The damped mass is passive: with the held pairing (F_k with v_k+1, whose product is the step's
    work) Re Y > 0 at every frequency up to Nyquist; the sampled pairing (F_k with v_k) adds a one-step
    delay that makes Re Y < 0 at high frequencies."""
    model = first_order_model()
    f = frequency_grid(0.01, 499.0, 200, DT)
    held = hermitian_min_eigenvalues(frequency_response(model, f, pairing="held"))
    sampled = hermitian_min_eigenvalues(frequency_response(model, f, pairing="sampled"))
    assert np.all(held > 0)
    assert sampled.min() < 0


def test_hermitian_min_eigenvalue_of_a_known_matrix():
    """min eig of (G + G^H) / 2: for G = [[1, 2j], [0, 1]] the Hermitian part [[1, j], [-j, 1]] has
    eigenvalues 0 and 2."""
    G = np.array([[[1.0, 2j], [0.0, 1.0]]])
    assert hermitian_min_eigenvalues(G)[0] == pytest.approx(0.0, abs=1e-12)


def test_fit_sinusoid_recovers_amplitude_and_phase_despite_offset_and_drift():
    """The fitted phasor of 0.3 cos(w t + 0.4) + 2 + 0.1 t is 0.3 e^{0.4 j}."""
    t = np.arange(0, 3, DT)
    w = 2 * np.pi * 2.0
    P = fit_sinusoid(t, 0.3 * np.cos(w * t + 0.4) + 2 + 0.1 * t, 2.0)
    assert abs(P) == pytest.approx(0.3, rel=1e-9)
    assert np.angle(P) == pytest.approx(0.4, abs=1e-9)


def test_compare_gain_wraps_phase():
    """compare_gain gives the relative magnitude error and the phase error wrapped into (-180, 180]."""
    mag, phase = compare_gain(1.1 * np.exp(1j * math.radians(179.0)), np.exp(1j * math.radians(-179.0)))
    assert mag == pytest.approx(0.1)
    assert phase == pytest.approx(-2.0)


def test_bandwidth_of_a_first_order_low_pass():
    """The -3 dB frequency of 1 / (1 + j f / fc) is fc."""
    f = np.geomspace(0.01, 100, 400)
    assert bandwidth_hz(f, np.abs(1 / (1 + 1j * f / 3.0))) == pytest.approx(3.0, rel=0.01)
    assert bandwidth_hz(f, np.ones_like(f)) is None


@pytest.mark.parametrize(
    "frequencies, message",
    [
        ([], "empty"),
        ([10.0, 500.0], "Nyquist"),
        ([600.0], "Nyquist"),
        ([-1.0], "positive"),
        ([np.nan], "finite"),
    ],
)
def test_bad_frequency_ranges_are_errors(frequencies, message):
    """An empty range, a frequency at or above Nyquist (500 Hz at 1 ms), a negative or NaN one: an error
    that says which."""
    with pytest.raises(UserError, match=message):
        check_frequencies(frequencies, DT)


def test_bad_options_are_named():
    """Unknown operating points and paths, and an inverted range, are errors naming the field."""
    with pytest.raises(UserError, match="operating_points.*'sitting'"):
        check_frequency_options(FrequencyOptions(operating_points=["sitting"]))
    with pytest.raises(UserError, match="sweep_frequencies_hz.*'knee'"):
        check_frequency_options(FrequencyOptions(sweep_frequencies_hz={"knee": [1.0]}))
    with pytest.raises(UserError, match="empty range"):
        check_frequency_options(FrequencyOptions(min_frequency_hz=10.0, max_frequency_hz=1.0))


# ---------------------------------------------------------------------------
# The loop: linear model against the nonlinear simulation


@pytest.fixture(scope="module")
def standing():
    loop = standing_point()
    model, _ = linearize_loop(loop)
    return loop, model


def test_standing_admittance_at_low_frequency_is_one_over_the_total_damping(standing):
    """At standing (alpha = 0) the operator feels the handle's mass on friction b plus the cue's
    damping B: the translational admittance tends to 1 / (3 + 4) m/s per N, the rotational one to
    1 / (0.1 + 0.2) rad/s per N m."""
    loop, model = standing
    G = path_response(model, PATHS["admittance"], [0.01])[0]
    assert abs(G[3, 3]) == pytest.approx(1 / 7.0, rel=0.02)
    assert abs(G[0, 0]) == pytest.approx(1 / 0.3, rel=0.02)


@pytest.mark.parametrize(
    "path_name, frequencies",
    [("admittance", (0.5, 2.0, 8.0)), ("hand_tracking", (0.5, 2.0, 5.0)), ("pelvis_push", (2.0, 5.0, 10.0))],
)
def test_sine_sweep_agrees_with_the_linear_model(standing, path_name, frequencies):
    """For each path, at three frequencies, the gain measured on the nonlinear simulation matches the
    linearised model within 10 % in magnitude and 10 degrees in phase; the response is not trivial
    (the measured output moves)."""
    loop, model = standing
    path = PATHS[path_name]
    for frequency in frequencies:
        point = sweep_point(loop, model, path, DEFAULT_SWEEP_AXIS[path_name], frequency, settle_s=1.5)
        assert point.measured_magnitude > 0
        assert np.ptp(point.output) > 0
        assert abs(point.magnitude_error) < 0.10, (frequency, point.summary())
        assert abs(point.phase_error_deg) < 10.0, (frequency, point.summary())


def test_sweep_leaves_the_operating_point_as_it_was(standing):
    """A sweep point restores the loop's time, state and inputs."""
    loop, model = standing
    before = loop.context.Clone()
    force_before = np.array(loop.diagram.GetInputPort("operator_force").Eval(loop.context))
    sweep_point(loop, model, PATHS["admittance"], 3, 20.0, settle_s=0.1, min_fit_s=0.1)
    assert loop.context.get_time() == before.get_time()
    np.testing.assert_array_equal(
        loop.diagram.GetInputPort("operator_force").Eval(loop.context), force_before
    )
    np.testing.assert_array_equal(get_discrete_state(loop.context), get_discrete_state(before))
