"""The benchmark's instruments (teleop_drake.apps.bench): what they count is what Drake does."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from teleop_drake.apps.bench import (
    WARM_UP_S,
    WINDOW_S,
    StepProfiler,
    build_plant_alone,
    interleaved_real_time_factors,
    windowed_real_time_factors,
)
from teleop_drake.blocks.passivity_observer import PassivityObserver


def test_step_profiler_counts_every_callback_and_eval():
    """A passivity observer stepped N times under the profiler: its periodic update is called
    once per step; its output port's calc (a lambda: the old timer missed those) once for five
    Evals of the port (Drake caches it), while all five Evals are counted; each update Evals its
    two inputs; time is attributed to the block. Outside the ``with`` block the Evals are no longer
    counted (the callbacks wrapped when the block was built stay wrapped)."""
    with StepProfiler() as profiler:
        observer = PassivityObserver(size=3, time_step_s=0.001)
    context = observer.CreateDefaultContext()
    observer.port_force_input.FixValue(context, np.ones(3))
    observer.port_velocity_input.FixValue(context, np.ones(3))
    simulator = Simulator(observer, context)
    simulator.Initialize()
    steps = 20
    with profiler:
        simulator.AdvanceTo(steps * 0.001 + 1e-6)
        assert profiler.calls["PassivityObserver"] == steps + 1  # the updates at 0, 1, ..., 20 ms
        for _ in range(5):
            observer.port_active_output.Eval(context)
    assert profiler.calls["PassivityObserver"] == steps + 1 + 1
    assert profiler.evals >= 2 * (steps + 1) + 5
    assert profiler.seconds["PassivityObserver"] > 0.0
    evals = profiler.evals
    simulator.AdvanceTo(0.03 + 1e-6)  # the updates at 21, ..., 30 ms
    observer.port_active_output.Eval(context)
    assert profiler.evals == evals
    assert profiler.calls["PassivityObserver"] == steps + 1 + 1 + 10 + 1


def test_plant_alone_has_no_continuous_state():
    """The bench's baseline is the plant under a stateless C++ PD: no continuous state (so no
    integrator runs beside the plant's own discrete step), and it stands for 0.5 s."""
    diagram, plant = build_plant_alone()
    simulator = Simulator(diagram)
    assert simulator.get_context().num_continuous_states() == 0
    simulator.AdvanceTo(0.5)
    assert plant.GetPositions(plant.GetMyContextFromRoot(simulator.get_context()))[6] > 0.9


def test_windows_cover_the_run_after_the_warm_up():
    """The bench's windows: a 0.5 s run is timed as two windows of 0.25 s after the warm-up, each
    a positive real-time factor, and the simulation ends at warm-up + 2 windows."""
    diagram, plant = build_plant_alone()
    factors, pelvis_z, context = windowed_real_time_factors(diagram, plant, 0.5)
    assert len(factors) == round(0.5 / WINDOW_S) == 2
    assert all(f > 0.0 for f in factors)
    assert context.get_time() == pytest.approx(WARM_UP_S + 2 * WINDOW_S)
    assert pelvis_z > 0.9


def test_interleaved_windows_time_every_loop_alike():
    """Interleaved windows: two loops timed together each get the same number of positive windows
    and end at warm-up + their windows, as when timed alone."""
    loops = [build_plant_alone(), build_plant_alone()]
    measured = interleaved_real_time_factors(loops, 0.5)
    assert len(measured) == 2
    for factors, pelvis_z, context in measured:
        assert len(factors) == 2 and all(f > 0.0 for f in factors)
        assert context.get_time() == pytest.approx(WARM_UP_S + 2 * WINDOW_S)
        assert pelvis_z > 0.9


def test_kernels_benchmark_times_every_row(capsys):
    """benchmarks/kernels_against_references.py (not part of the package, so nothing else imports
    it) runs on the loop's own state with one call per row: every row's reference and kernel run
    and take a positive, finite time (one call may include a kernel's first compile), so the script cannot break unseen when a block changes."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "kernels_against_references.py"
    spec = importlib.util.spec_from_file_location("kernels_against_references", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main(["--calls", "1", "--repeats", "1"])
    lines = capsys.readouterr().out.splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("function"))
    rows = [line for line in lines[header + 1 :] if line.strip()]
    assert len(rows) == 10
    for row in rows:
        reference_us, kernel_us, ratio = (float(x) for x in row.split()[-3:])
        assert 0 < reference_us < np.inf and 0 < kernel_us < np.inf and ratio >= 0, row
    with pytest.raises(SystemExit):
        module.main(["--calls", "0"])


def test_replayed_loop_follows_the_recorded_run_without_the_blocks_maths(monkeypatch):
    """The floor's replay (CallbackReplayer): after 0.6 s of the full loop recorded (past the
    operator's start at 0.5 s, from which on it reads its haptic input), a second run of the same diagram from its start, with every
    block's maths made to raise (the balancer's, haptics', master's and operator's laws, the
    kinematics', polygon's, integrator's, observer's and arm force's compiled calls), finds a
    recorded result for every callback, makes exactly as many Evals as the recorded run (each
    call the Evals of its own step) and ends in the recorded run's plant state bit for bit."""
    import teleop_drake.blocks.null_space_integrator as integrator_module
    import teleop_drake.blocks.operator as operator_module
    import teleop_drake.blocks.passivity_observer as observer_module
    import teleop_drake.blocks.robot_kinematics as kinematics_module
    import teleop_drake.blocks.support_polygon as polygon_module
    from teleop_drake.apps.bench import replayed_teleop
    from teleop_drake.maths.compliance import BalancerLaw
    from teleop_drake.maths.haptics_law import HapticsLaw
    from teleop_drake.maths.human_arm import ScriptedOperatorLaw
    from teleop_drake.maths.master import MasterLaw

    duration_s = 0.6
    diagram, plant, replayer, recorded_x = replayed_teleop(duration_s)
    recorded_evals = replayer.evals

    def not_in_a_replay(*args, **kwargs):
        raise AssertionError("a block's maths ran in the replay")

    for owner, name in (
        (BalancerLaw, "step"),
        (BalancerLaw, "step_from_vectors"),
        (HapticsLaw, "compute_from_polygon"),
        (MasterLaw, "update_packed"),
        (ScriptedOperatorLaw, "step"),
        (kinematics_module, "compute_robot_kinematics_prepared"),
        (polygon_module, "support_polygon_kernel"),
        (integrator_module, "integrator_update_kernel"),
        (observer_module, "passivity_observer_state_kernel"),
        (operator_module, "human_arm_force_kernel"),
    ):
        monkeypatch.setattr(owner, name, not_in_a_replay)
    replayer.evals = 0
    simulator = Simulator(diagram)
    simulator.Initialize()
    simulator.AdvanceTo(duration_s)
    x = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(simulator.get_context()))
    assert replayer.misses == 0
    assert replayer.evals == recorded_evals > 0
    np.testing.assert_array_equal(x, recorded_x)
    assert x[6] > 0.9  # standing: the pelvis at its height


_FRESH_REPLAY = """
import sys
from teleop_drake.apps.bench import replayed_teleop
early = {"teleop_drake.blocks.haptic_feedback", "teleop_drake.blocks.compliance_balancer"} & set(sys.modules)
assert not early, f"loaded before the replayer: {early}"
diagram, plant, replayer, recorded_x = replayed_teleop(0.6)
from pydrake.systems.analysis import Simulator
from teleop_drake.maths.compliance import BalancerLaw
from teleop_drake.maths.haptics_law import HapticsLaw
from teleop_drake.maths.human_arm import ScriptedOperatorLaw
from teleop_drake.maths.master import MasterLaw
def not_in_a_replay(*args, **kwargs):
    raise AssertionError("a block's maths ran in the replay")
for owner, name in ((BalancerLaw, "step"), (BalancerLaw, "step_from_vectors"),
                    (HapticsLaw, "compute_from_polygon"), (MasterLaw, "update_packed"),
                    (ScriptedOperatorLaw, "step")):
    setattr(owner, name, not_in_a_replay)
simulator = Simulator(diagram)
simulator.Initialize()
simulator.AdvanceTo(0.6)
x = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(simulator.get_context()))
assert replayer.misses == 0 and (x == recorded_x).all()
print("replayed")
"""


def test_the_replay_wraps_blocks_loaded_after_it_started():
    """In a fresh process, where no block's module is loaded before the replayer starts
    (teleop_drake imports its names on first use, and the bench builds the loop inside the
    replayer), every block's cache entries are still replayed: the second run makes no call into
    the balancer's, haptics', master's or operator's laws and ends in the recorded state."""
    result = subprocess.run(
        [sys.executable, "-c", _FRESH_REPLAY], capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip().endswith("replayed")


def test_the_floors_blocks_are_the_full_loops_python_blocks():
    """The bench's per-block replays (BLOCKS) name every Python block of the full loop, once, so
    that the own-work table leaves none out."""
    from teleop_drake.apps.bench import BLOCKS, _build_teleop

    diagram, _ = _build_teleop()
    python_blocks = [
        type(system).__name__
        for system in diagram.GetSystems()
        if type(system).__module__.startswith("teleop_drake")
    ]
    assert sorted(BLOCKS) == sorted(python_blocks)


def test_one_callback_patcher_at_a_time():
    """A StepProfiler or CallbackReplayer entered inside another raises (the inner one would find the
    blocks' ValueProducer replaced and wrap no cache entry), and leaves the outer one's patches as
    they were; after the outer one exits, a new one can be entered."""
    from pydrake.systems import framework

    from teleop_drake.apps.bench import CallbackReplayer

    original = framework.InputPort.Eval
    with StepProfiler():
        patched = framework.InputPort.Eval
        assert patched is not original
        with pytest.raises(RuntimeError, match="one at a time"):
            with CallbackReplayer():
                pass
        assert framework.InputPort.Eval is patched
    assert framework.InputPort.Eval is original
    with CallbackReplayer():
        assert framework.InputPort.Eval is not original
    assert framework.InputPort.Eval is original
