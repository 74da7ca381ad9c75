"""``teleop-drake analyze passivity`` on the whole loop (teleop_drake.analysis.passivity_analysis)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from teleop_drake.analysis.passivity_analysis import (
    PassivityOptions,
    analyze_passivity,
    check_passivity_options,
    master_energy_terms,
    scripted_force,
)
from teleop_drake.common.errors import UserError
from teleop_drake.maths.master import MasterConfig
from teleop_drake.maths.operator_disturbance import band_limited_force

#: The loop's time step (s): every block steps with the plant.
DT = 0.001


@pytest.fixture(scope="module")
def analysis(tmp_path_factory):
    output = tmp_path_factory.mktemp("passivity")
    summary = analyze_passivity(
        PassivityOptions(output_dir=str(output), duration_s=2.0, points=60), echo=False
    )
    return output, summary


def test_band_limited_force_has_the_asked_rms_and_band():
    """The random intent has the requested rms per axis and little power above 4x its bandwidth."""
    force = band_limited_force(20000, 0.001, bandwidth_hz=2.0, force_rms_N=10.0, torque_rms_N_m=0.3)
    np.testing.assert_allclose(force.std(axis=0), [0.3] * 3 + [10.0] * 3 + [0.3] * 3 + [10.0] * 3, rtol=1e-9)
    spectrum = np.abs(np.fft.rfft(force[:, 3])) ** 2
    f = np.fft.rfftfreq(20000, 0.001)
    assert spectrum[f > 8.0].sum() < 0.05 * spectrum.sum()


def test_master_energy_terms_close_the_implicit_step_exactly():
    """For a handle stepped by the master's implicit law, the work of the held forces equals the
    kinetic energy change plus friction, rendered-force and integration losses, to round-off."""
    config = MasterConfig()
    dt = DT
    mass = np.array(([config.rotational_inertia_kg_m2] * 3 + [config.translational_mass_kg] * 3) * 2)
    friction = np.array(
        ([config.rotational_friction_N_m_s_per_rad] * 3 + [config.translational_friction_N_s_per_m] * 3) * 2
    )
    F_h = scripted_force(500, dt) + band_limited_force(500, dt, seed=3)
    F_m = band_limited_force(500, dt, seed=4) * 0.2
    v = np.zeros((500, 12))
    for k in range(499):
        v[k + 1] = (mass / dt * v[k] + F_h[k] + F_m[k]) / (mass / dt + friction)
    terms = master_energy_terms(F_h, F_m, v, config, DT)
    work_in = dt * np.einsum("ij,ij->", F_h[:-1], v[1:])
    stored = terms["kinetic_energy_J"][-1] - terms["kinetic_energy_J"][0]
    balance = stored + terms["friction_J"] + terms["rendered_force_J"] + terms["integration_J"]
    assert work_in == pytest.approx(balance, rel=1e-10)


def test_observer_flags_the_printed_sign_and_passes_the_corrected_on_the_same_input(analysis):
    """On the same scripted and random operator inputs, the damping-only loop with the corrected sign
    keeps E >= 0 (passive) and the printed + B v_m makes it negative (active)."""
    _, summary = analysis
    for input_name in ("scripted", "random"):
        corrected = summary["runs"][f"{input_name}/corrected"]
        printed = summary["runs"][f"{input_name}/printed"]
        assert corrected["observer_min_energy_J"] >= -1e-6 and not corrected["port_active"]
        assert printed["observer_min_energy_J"] < -1e-3 and printed["port_active"]
    assert summary["observer_min_energy_J"] >= -1e-6
    assert summary["printed_observer_min_energy_J"] < 0


def test_energy_balance_at_the_operator_port_closes(analysis):
    """In every run the operator's energy in equals the handles' kinetic energy change plus what the
    friction, the rendered force and the implicit integration took out, to 1e-9 of the energy
    exchanged (it is the master's energy identity: a log whose forces or velocities were one step
    off, or missed a force the device applied, would miss it by 0.2 % or more)."""
    _, summary = analysis
    for label, run in summary["runs"].items():
        assert run["energy_exchanged_J"] > 0.01, label
        assert abs(run["relative_closure"]) < 1e-9, label


def test_passivity_controller_shrinks_the_deficit(analysis):
    """Switched on, the passivity controller keeps the printed variant's energy deficit (-min E) at
    less than half of what it is without it, on both inputs."""
    _, summary = analysis
    for input_name in ("scripted", "random"):
        runs = summary["runs"]
        with_controller = runs[f"{input_name}/printed+controller"]["observer_min_energy_J"]
        without = runs[f"{input_name}/printed"]["observer_min_energy_J"]
        assert without < 0
        assert with_controller > 0.5 * without


def test_the_corrected_loop_keeps_the_robot_up(analysis):
    """Under both operator inputs the corrected loop runs to the end with the robot standing."""
    _, summary = analysis
    for input_name in ("scripted", "random"):
        run = summary["runs"][f"{input_name}/corrected"]
        assert run["stopped"] is None and run["min_pelvis_height_m"] > 0.9


def test_admittance_is_positive_real_with_the_corrected_sign_only(analysis):
    """The smallest eigenvalue of the Hermitian part of the linearised admittance (held pairing) is
    >= 0 at every frequency with the corrected sign and negative with the printed one."""
    _, summary = analysis
    assert summary["admittance_hermitian_min_eig"] >= 0
    assert summary["printed_admittance_hermitian_min_eig"] < 0
    assert summary["corrected_passive"] and summary["printed_flagged"]


def test_outputs_are_written(analysis):
    """passivity.json has the two headline numbers, and both figures are written."""
    output, summary = analysis
    written = json.loads((output / "passivity.json").read_text())
    assert written["observer_min_energy_J"] == summary["observer_min_energy_J"]
    assert "admittance_hermitian_min_eig" in written
    assert (output / "observer_energy.png").stat().st_size > 10000
    assert (output / "admittance_hermitian_min_eig.png").stat().st_size > 10000


def test_bad_options_are_named():
    """Unknown or no operator inputs, a non-positive or too short duration and a range above Nyquist:
    errors naming them."""
    with pytest.raises(UserError, match="inputs: unknown operator input 'sinus'"):
        check_passivity_options(PassivityOptions(inputs=["sinus"]))
    with pytest.raises(UserError, match="duration_s must be positive"):
        check_passivity_options(PassivityOptions(duration_s=0.0))
    with pytest.raises(UserError, match="Nyquist"):
        check_passivity_options(PassivityOptions(max_frequency_hz=700.0))
    with pytest.raises(UserError, match="inputs: name at least one"):
        check_passivity_options(PassivityOptions(inputs=[]))
    with pytest.raises(UserError, match="duration_s must be at least"):
        check_passivity_options(PassivityOptions(duration_s=0.0004))
