"""``teleop-drake bench``: real-time factors of the simulation loops, measured in one run.

Each figure is simulated time divided by wall time (higher is faster; 1.0 is
real time), for the robot standing over the same simulated duration, without
Meshcat: the fastest of several windows of the run (these machines are noisy, and
another process only ever slows a window down), with the median beside it. The loops' windows
are taken in turn (interleaved_real_time_factors), so that a slow spell of the machine falls on
every loop alike and the ratios between loops compare like with like. The baseline, "plant alone", is the plant with a stateless joint PD made of
Drake's C++ systems (no Python in the loop, no continuous state); later loops are
compared with it. The floor is the full loop with every Python block's own work taken out
(CallbackReplayer: the same calls from Drake and Evals, each writing the result recorded for its
step in a run of the loop): what the loop costs for its structure alone, its blocks' maths free.
The foot-wrench QP's solve times are measured inside the balancer's loop and,
per solver, on one fixed set of random demands.
"""

from __future__ import annotations

import gc
import importlib
import pkgutil
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, LogVectorOutput, MatrixGain, Saturation

import teleop_drake.blocks
from teleop_drake.apps.huge_pages import malloc_pages
from teleop_drake.blocks.stand_in_controller import default_standing_gains, static_standing_torques
from teleop_drake.builders.plant import add_standing_systems
from teleop_drake.maths.kernels import warm_up as warm_up_kernels
from teleop_drake.robot.model import actuated_joint_indices


def build_plant_alone():
    """The plant standing under a stateless joint PD built from Drake's C++ primitives:
    u = sat(tau_ff + Kp q_d - [Kp Kd] x_joints), a MatrixGain and constant sources, so no
    continuous state and no integrator beside the plant's own step (a PidController keeps an
    integral state even with ki = 0, and its continuous state made an RK3 integrator run every
    step)."""
    builder = DiagramBuilder()
    systems = add_standing_systems(builder, controller="external")
    plant = systems.plant
    context = plant.CreateDefaultContext()
    q_idx, v_idx = actuated_joint_indices(plant)
    n, nq = len(q_idx), plant.num_positions()
    names = [plant.get_joint_actuator(i).joint().name() for i in plant.GetJointActuatorIndices()]
    kp, kd = default_standing_gains(names)
    # -Kp on the actuated positions, -Kd on their velocities, of the plant's whole state.
    gain = np.zeros((n, nq + plant.num_velocities()))
    gain[np.arange(n), q_idx] = -np.asarray(kp, float)
    gain[np.arange(n), nq + v_idx] = -np.asarray(kd, float)
    feedback = builder.AddSystem(MatrixGain(gain))
    tau_ff = static_standing_torques(plant, context, [plant.GetFrameByName(f"{s}_sole") for s in "rl"])
    offset = builder.AddSystem(
        ConstantVectorSource(tau_ff + np.asarray(kp, float) * plant.GetPositions(context)[q_idx])
    )
    adder = builder.AddSystem(Adder(2, n))
    limits = np.array([plant.get_joint_actuator(i).effort_limit() for i in plant.GetJointActuatorIndices()])
    saturation = builder.AddSystem(Saturation(-limits, limits))
    builder.Connect(plant.get_state_output_port(), feedback.get_input_port())
    builder.Connect(feedback.get_output_port(), adder.get_input_port(0))
    builder.Connect(offset.get_output_port(), adder.get_input_port(1))
    builder.Connect(adder.get_output_port(), saturation.get_input_port())
    builder.Connect(saturation.get_output_port(), plant.get_actuation_input_port())
    diagram = builder.Build()
    assert diagram.CreateDefaultContext().num_continuous_states() == 0
    return diagram, plant


def _build_stand_in():
    builder = DiagramBuilder()
    systems = add_standing_systems(builder, controller="stand_in")
    return builder.Build(), systems.plant


def _build_balancer():
    from teleop_drake.builders.balancing import add_balancing_systems
    from teleop_drake.builders.scenario import load_scenario

    builder = DiagramBuilder()
    systems = add_balancing_systems(builder, load_scenario("stand"))
    qp_log = LogVectorOutput(systems.balancer.qp_status_output, builder, 0.001)
    diagram = builder.Build()
    return diagram, systems.plant, qp_log


#: The LeafSystem methods whose callable argument Drake calls back (name, index of the callable
#: among the positional arguments, its keyword).
_DECLARATIONS = (
    ("DeclareVectorOutputPort", 2, "calc"),
    ("DeclareAbstractOutputPort", 2, "calc"),
    ("DeclarePeriodicDiscreteUpdateEvent", 2, "update"),
    ("DeclarePeriodicUnrestrictedUpdateEvent", 2, "update"),
    ("DeclarePeriodicPublishEvent", 2, "publish"),
    ("DeclareForcedPublishEvent", 0, "publish"),
    ("DeclareInitializationDiscreteUpdateEvent", 0, "update"),
    ("DeclareInitializationUnrestrictedUpdateEvent", 0, "update"),
    ("DeclareInitializationPublishEvent", 0, "publish"),
)
#: The ports' and cache entries' Eval methods a Python block calls (each a crossing into Drake).
_EVALS = (
    ("InputPort", ("Eval", "EvalBasicVector", "EvalAbstract")),
    ("OutputPort", ("Eval",)),
    ("CacheEntry", ("Eval", "EvalAbstract")),
)


class _CallbackPatcher:
    """Wraps the callbacks of teleop_drake's blocks as the blocks declare them (LeafSystem's
    Declare* methods of ``_KINDS`` and the blocks' ValueProducer), and the Evals Python makes
    (``_EVALS``), while inside ``with``; the callbacks stay wrapped after it. Subclasses give
    :meth:`_wrap_callback` and :meth:`_evaluate`."""

    #: The declaration methods whose callbacks are wrapped, each with the kind _wrap_callback gets
    #: (a ValueProducer's calc is "abstract"); here every declaration's, of one kind.
    _KINDS: dict[str, str] = {method: "callback" for method, _, _ in _DECLARATIONS}
    #: One patcher at a time: a second one inside a first would find the blocks' ValueProducer
    #: already replaced, and wrap no cache entry.
    _active = False

    def __init__(self):
        self._saved: list[tuple[object, str, object]] = []

    def _wrap_callback(self, function, kind: str, label: str):
        raise NotImplementedError

    def _evaluate(self, original, port, *args, **kwargs):
        return original(port, *args, **kwargs)

    def _patch(self, owner, name: str, replacement) -> None:
        self._saved.append((owner, name, getattr(owner, name)))
        setattr(owner, name, replacement)

    def __enter__(self):
        if _CallbackPatcher._active:
            raise RuntimeError("another StepProfiler or CallbackReplayer is active: use one at a time")
        try:
            self._install()
        except BaseException:
            self.__exit__()
            raise
        _CallbackPatcher._active = True
        return self

    def _install(self) -> None:
        import sys

        from pydrake.systems import framework

        patcher = self
        for method, index, keyword in _DECLARATIONS:
            if method not in self._KINDS:
                continue
            original = getattr(framework.LeafSystem, method)

            def declare(
                system, *args, _original=original, _index=index, _keyword=keyword, _kind=self._KINDS[method], **kwargs
            ):  # fmt: skip
                if type(system).__module__.startswith("teleop_drake"):
                    label = type(system).__name__
                    if _keyword in kwargs:
                        kwargs[_keyword] = patcher._wrap_callback(kwargs[_keyword], _kind, label)
                    elif len(args) > _index and callable(args[_index]):
                        wrapped = patcher._wrap_callback(args[_index], _kind, label)
                        args = (*args[:_index], wrapped, *args[_index + 1 :])
                return _original(system, *args, **kwargs)

            self._patch(framework.LeafSystem, method, declare)
        original_producer = framework.ValueProducer
        # Every block's module loaded first (teleop_drake imports its names on first use, and a
        # Diagram built inside the ``with`` would otherwise load some after the patch below).
        for info in pkgutil.iter_modules(teleop_drake.blocks.__path__):
            importlib.import_module(f"teleop_drake.blocks.{info.name}")

        def value_producer(*args, **kwargs):
            caller = sys._getframe(1).f_locals.get("self")
            if caller is not None and "calc" in kwargs:
                kwargs["calc"] = patcher._wrap_callback(kwargs["calc"], "abstract", type(caller).__name__)
            return original_producer(*args, **kwargs)

        # The blocks name ValueProducer from their own module's globals.
        for module in list(sys.modules.values()):
            if (
                getattr(module, "__name__", "").startswith("teleop_drake.")
                and getattr(module, "ValueProducer", None) is original_producer
            ):
                self._patch(module, "ValueProducer", value_producer)
        for class_name, methods in _EVALS:
            owner = getattr(framework, class_name)
            for method in methods:
                original = getattr(owner, method)

                def evaluate(port, *args, _original=original, **kwargs):
                    return patcher._evaluate(_original, port, *args, **kwargs)

                self._patch(owner, method, evaluate)

    def __exit__(self, *exc):
        for owner, name, original in reversed(self._saved):
            setattr(owner, name, original)
        self._saved.clear()
        _CallbackPatcher._active = False


class StepProfiler(_CallbackPatcher):
    """Counts and times every call from Drake into a Python block while active: its output ports'
    calcs (lambdas too), its cache entries' calcs and its event handlers; and counts the Evals of
    ports and cache entries the Python code makes (each a call from Python into Drake).

    Time is exclusive: when one block's callback evaluates another block's output, that time goes
    to the other block. Build the Diagram inside the ``with`` block: the callbacks are wrapped as
    the blocks declare them (LeafSystem's Declare* methods and the blocks' ValueProducer), and stay
    wrapped (clear the counts before the run to measure); the Evals are counted while inside.
    """

    def __init__(self):
        super().__init__()
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self.evals = 0
        self._stack: list[float] = []

    def _wrap_callback(self, function, kind: str, label: str):
        def timed(*args, **kwargs):
            self._stack.append(0.0)
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - start
                nested = self._stack.pop()
                self.seconds[label] = self.seconds.get(label, 0.0) + elapsed - nested
                self.calls[label] = self.calls.get(label, 0) + 1
                if self._stack:
                    self._stack[-1] += elapsed

        return timed

    def _evaluate(self, original, port, *args, **kwargs):
        self.evals += 1
        return original(port, *args, **kwargs)


_MISSING = object()
#: The full loop's Python blocks (class names), as the floor's per-block replays take them.
BLOCKS = (
    "ComplianceBalancer",
    "RobotKinematics",
    "NullSpaceIntegrator",
    "HugMaster",
    "HapticFeedback",
    "HumanOperator",
    "PassivityObserver",
    "SupportPolygon",
)


class CallbackReplayer(_CallbackPatcher):
    """The loop's floor: every call from Drake into a Python block, with the block's own work
    taken out.

    Build the Diagram inside ``with replayer:`` (as for StepProfiler, the callbacks are wrapped as
    the blocks declare them: their vector and abstract output ports' calcs, cache entries' calcs
    and periodic discrete updates) and simulate it there: while ``recording``, each callback runs
    and its result is kept by the context's time, with the Evals it made then (the input ports,
    output ports and cache entries it read, in order: a block may read an input only from some
    time on). Then set ``recording`` to False and simulate the same Diagram again from its start:
    each callback makes the Evals of its recorded call at that time and writes the result kept for
    it, and the blocks' maths do not run. ``evals`` counts the Evals the wrapped callbacks make
    (recorded, then replayed: a replay makes as many as the run it replays). The loop is
    deterministic, so the replay follows the recorded run step for step (the plant gets the same
    torques: a check is that its state ends the same); ``misses`` counts the callbacks that found
    no result for their time (those run their own code instead). ``replaying_blocks`` (class
    names; None for all) picks the blocks that replay; the others run their own code.
    """

    _KINDS = {
        "DeclareVectorOutputPort": "vector",
        "DeclareAbstractOutputPort": "abstract",
        "DeclarePeriodicDiscreteUpdateEvent": "discrete",
    }

    def __init__(self):
        super().__init__()
        self.recording = True
        self.replaying_blocks: set[str] | None = None
        self.misses = 0
        self.evals = 0
        self._stack: list[list] = []
        self._patterns: dict[tuple, tuple] = {}  # each distinct Eval sequence, kept once

    def _evaluate(self, original, port, *args, **kwargs):
        if self.recording and self._stack:
            self._stack[-1].append((original, port))
            self.evals += 1
        return original(port, *args, **kwargs)

    def _wrap_callback(self, function, kind: str, label: str):
        results: dict[int, tuple[object, tuple]] = {}
        replayer = self

        def replayed(context, out):
            key = round(context.get_time() * 1e9)
            if replayer.recording:
                reads: list = []
                replayer._stack.append(reads)
                try:
                    function(context, out)
                finally:
                    replayer._stack.pop()
                pattern = tuple(reads)
                pattern = replayer._patterns.setdefault(pattern, pattern)
                if kind == "vector":
                    results[key] = (np.array(out.get_value()), pattern)
                elif kind == "discrete":
                    results[key] = ([np.array(out.get_value(i)) for i in range(out.num_groups())], pattern)
                else:
                    results[key] = (out.get_value(), pattern)
                return None
            if replayer.replaying_blocks is not None and label not in replayer.replaying_blocks:
                return function(context, out)
            recorded = results.get(key, _MISSING)
            if recorded is _MISSING:
                replayer.misses += 1
                return function(context, out)
            value, pattern = recorded
            for evaluate, owner in pattern:
                evaluate(owner, context)
                replayer.evals += 1
            if kind == "vector":
                out.SetFromVector(value)
            elif kind == "discrete":
                for i, group in enumerate(value):
                    out.set_value(i, group)
            else:
                out.set_value(value)
            return None

        return replayed


def replayed_teleop(
    duration_s: float, freeze_garbage: bool = False
) -> tuple[object, object, CallbackReplayer, np.ndarray]:
    """(the full loop's diagram, its plant, the CallbackReplayer, the plant's state at the end of
    the recorded run): the loop built and simulated for ``duration_s`` while recording, then set to
    replay; a Simulator of the diagram from its start then runs the loop's floor. With
    ``freeze_garbage`` (the bench) the recording, some hundred thousand objects for 5 s, is moved
    out of the garbage collector's way (gc.freeze), so that its full passes over them do not fall
    in timed windows."""
    replayer = CallbackReplayer()
    with replayer:
        diagram, plant = _build_teleop()
        simulator = Simulator(diagram)
        simulator.Initialize()
        simulator.AdvanceTo(duration_s)
    x_end = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(simulator.get_context())).copy()
    replayer.recording = False
    if freeze_garbage:
        gc.collect()
        gc.freeze()
    return diagram, plant, replayer, x_end


def _build_teleop():
    from teleop_drake.builders.scenario import load_scenario
    from teleop_drake.builders.teleop import build_teleop_diagram

    diagram, systems = build_teleop_diagram(load_scenario("experiment3"))
    return diagram, systems.balancing.plant


def qp_solve_times(num_problems: int = 2000, seed: int = 0) -> dict[str, tuple[float, float]]:
    """Median and 99th percentile solve time (us) of the foot-wrench QP per solver, on the
    same random demands around standing (some beyond what the feet can give)."""
    from teleop_drake.maths.wrench_distribution import (
        CopRectangle,
        WrenchDistributionQP,
        foot_wrench_map,
        gravity_compensation_wrench,
    )

    rng = np.random.default_rng(seed)
    cops = [CopRectangle(-0.03, 0.07, -0.05, 0.05)] * 2
    A = np.hstack([foot_wrench_map(np.eye(3), np.array([0.0, y, -0.94])) for y in (-0.1, 0.1)])
    weight = 76.4 * 9.81
    demands = [
        gravity_compensation_wrench(76.4) + rng.normal(0, 1, 6) * np.array([20, 20, 5, 30, 30, 50])
        for _ in range(num_problems)
    ]
    out = {}
    for solver in ("daqp", "osqp", "clarabel"):
        qp = WrenchDistributionQP(cops, solver=solver)
        F_def = qp.default_wrenches(weight)
        times = [qp.solve(A, b, F_def).solve_us for b in demands]
        out[solver] = (float(np.median(times)), float(np.percentile(times, 99)))
    return out


def real_time_factor(diagram, plant, duration_s: float):
    """(real-time factor, final pelvis height in m, final context) of simulating ``duration_s``."""
    simulator = Simulator(diagram)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration_s)
    wall = time.perf_counter() - start
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    return duration_s / wall, float(plant.GetPositions(plant_context)[6]), simulator.get_context()


#: The bench's windows: after WARM_UP_S, the simulated time is cut into windows of WINDOW_S.
WARM_UP_S = 0.2
WINDOW_S = 0.25


def windowed_real_time_factors(diagram, plant, duration_s: float) -> tuple[list[float], float, object]:
    """(the real-time factor of each window, final pelvis height in m, final context): the
    simulation after WARM_UP_S timed in windows of WINDOW_S (at least one). The fastest window
    is the figure least disturbed by the rest of the machine (these machines are noisy: what
    another process takes only ever slows a window down)."""
    ((factors, pelvis_z, context),) = interleaved_real_time_factors([(diagram, plant)], duration_s)
    return factors, pelvis_z, context


def interleaved_real_time_factors(
    loops: list[tuple], duration_s: float
) -> list[tuple[list[float], float, object]]:
    """windowed_real_time_factors of several (diagram, plant) loops at once, their windows taken in
    turn (the first loop's first window, the second's, ..., then every loop's second window, ...):
    a slow spell of the machine then falls on every loop alike, not on whichever ran during it, so
    that ratios between loops compare like with like. A loop given as (diagram, plant, setup) has
    ``setup()`` called before its warm-up and before each of its windows (the floor's loops set what
    their CallbackReplayer replays)."""
    simulators, setups = [], []
    for loop in loops:
        setup = loop[2] if len(loop) > 2 else None
        if setup is not None:
            setup()
        simulator = Simulator(loop[0])
        simulator.Initialize()
        simulator.AdvanceTo(WARM_UP_S)
        simulators.append(simulator)
        setups.append(setup)
    factors: list[list[float]] = [[] for _ in loops]
    for _ in range(max(1, round(duration_s / WINDOW_S))):
        for k, simulator in enumerate(simulators):
            if setups[k] is not None:
                setups[k]()
            t0 = simulator.get_context().get_time()
            start = time.perf_counter()
            simulator.AdvanceTo(t0 + WINDOW_S)
            factors[k].append(WINDOW_S / (time.perf_counter() - start))
    out = []
    for loop, simulator, own in zip(loops, simulators, factors, strict=True):
        plant, context = loop[1], simulator.get_context()
        out.append((own, float(plant.GetPositions(plant.GetMyContextFromRoot(context))[6]), context))
    return out


def analysis_costs(full_loop_rtf: float | None = None) -> dict[str, float]:
    """Wall time of one linearisation of the full loop and of one sine-sweep point (admittance, 8 Hz,
    2 s settle + 1 s fit), printed with ratios measured in this run."""
    from teleop_drake.analysis.operating_points import (
        DEFAULT_SWEEP_AXIS,
        PATHS,
        linearize_loop,
        standing_point,
    )
    from teleop_drake.analysis.sine_sweeps import sweep_point

    loop = standing_point()
    model, linearize_s = linearize_loop(loop)
    point = sweep_point(loop, model, PATHS["admittance"], DEFAULT_SWEEP_AXIS["admittance"], 8.0)
    print(f"analysis of the full loop ({model.A.shape[0]} discrete states, {model.B.shape[1]} inputs):")
    line = f"  one linearisation (central differences, {2 * (model.A.shape[0] + model.B.shape[1]) + 1} steps)"
    print(f"{line:58s} {linearize_s:6.2f} s wall")
    print(
        f"  {'one sine-sweep point (' + f'{point.simulated_s:g} s simulated)':56s} {point.wall_s:6.2f} s wall, "
        f"{point.simulated_s / point.wall_s:.2f}x real time"
    )
    if full_loop_rtf:
        print(
            f"  one linearisation costs as much as {linearize_s * full_loop_rtf:.2f} s of simulating the loop "
            "(measured in this run)"
        )
    return {
        "linearization_wall_s": linearize_s,
        "sweep_point_wall_s": point.wall_s,
        "sweep_point_simulated_s": point.simulated_s,
    }


def run_benchmarks(duration_s: float = 5.0, analysis: bool = True) -> dict[str, object]:
    """Prints and returns the real-time factors of the loops, measured in this one run (each the
    fastest of its windows, see windowed_real_time_factors; the median beside it); then the cost
    per step of each block of the full loop, from a second, profiled run of it; with
    ``analysis`` also the cost of a linearisation and of a sine-sweep point (analysis_costs)."""
    balancer_loop = _build_balancer()
    loops = {
        "plant alone (stateless C++ joint PD)": build_plant_alone,
        "plant + stand-in controller (Python)": _build_stand_in,
        "plant + kinematics + balancer QP": lambda: balancer_loop,
        "full teleoperation loop (experiment3)": _build_teleop,
    }
    full = "full teleoperation loop (experiment3)"
    floor = "full loop, blocks' work replayed (floor)"
    results: dict[str, float] = {}
    warm_up_kernels()  # compiled (or loaded from the cache) before any timing
    windows = max(1, round(duration_s / WINDOW_S))
    floor_diagram, floor_plant, replayer, recorded_x = replayed_teleop(
        WARM_UP_S + windows * WINDOW_S, freeze_garbage=True
    )
    print(f"malloc on {malloc_pages()} (teleop_drake.apps.huge_pages)")
    print(
        f"real-time factor over {duration_s:g} s of simulated standing (1 ms steps; higher is faster): "
        f"the fastest of {windows} windows of {WINDOW_S:g} s, the median beside it; "
        "the loops' windows taken in turn"
    )

    def replaying(blocks):
        return lambda: setattr(replayer, "replaying_blocks", blocks)

    # On the replayed diagram: the floor (every block replayed); nothing replayed (the reference
    # for the blocks' own work, with the replay's wrappers too); and each block replayed alone.
    replays = {floor: None, "nothing replayed": set(), **{block: {block} for block in BLOCKS}}
    built_loops = [build()[:2] for build in loops.values()]
    built_loops += [(floor_diagram, floor_plant, replaying(blocks)) for blocks in replays.values()]
    measured = interleaved_real_time_factors(built_loops, duration_s)
    in_loop_qp = balancer_loop[2].FindLog(measured[2][2]).data()[2]
    for name, (factors, pelvis_z, _) in zip([*loops, floor], measured[: len(loops) + 1], strict=True):
        results[name] = max(factors)
        results[name + " (median)"] = float(np.median(factors))
        print(
            f"  {name:40s} {max(factors):6.2f}x real time  (median {np.median(factors):.2f}x; "
            f"pelvis at {pelvis_z:.3f} m at the end)"
        )
    base = results["plant alone (stateless C++ joint PD)"]
    for name in [*loops, floor]:
        print(f"  {name:40s} {results[name] / base:6.3f} of plant alone")
    replayed = dict(zip(replays, measured[len(loops) :], strict=True))
    followed = replayer.misses == 0 and all(
        np.array_equal(floor_plant.GetPositionsAndVelocities(floor_plant.GetMyContextFromRoot(c)), recorded_x)
        for _, _, c in replayed.values()
    )
    print(
        "  the floor: the full loop with every Python block's calls from Drake and its Evals kept, each "
        "writing the result recorded for that step in a run of the loop (its own work taken out); "
        + (
            "the replays followed the recorded run (the plant's final state equal)"
            if followed
            else f"a replay left the recorded run ({replayer.misses} callbacks without a recorded result)"
        )
    )
    results["floor_followed_recording"] = bool(followed)
    step_us = {name: 1e3 / max(factors) for name, (factors, _, _) in replayed.items()}
    own_us = {block: step_us["nothing replayed"] - step_us[block] for block in BLOCKS}
    print(
        "each block's own work in the loop: the step with nothing replayed "
        f"({step_us['nothing replayed']:.0f} us) less the step with that block's work alone replayed:"
    )
    for block, us in sorted(own_us.items(), key=lambda item: -item[1]):
        print(f"  {block:28s} {us:7.1f} us  {us / (1e3 / base):5.2f}x plant alone")
    print(
        f"  {'in all':28s} {sum(own_us.values()):7.1f} us  (the step less the floor's: "
        f"{step_us['nothing replayed'] - step_us[floor]:.1f} us)"
    )
    results["own_work_us"] = own_us
    # The blocks' costs, from a profiled run of the full loop (the profiler's own cost is in it,
    # so its step is slower than the figure above).
    profiler = StepProfiler()
    with profiler:
        built = _build_teleop()
    profiler.seconds.clear()
    profiler.calls.clear()
    profiler.evals = 0
    with profiler:
        profiled_rtf, _, _ = real_time_factor(built[0], built[1], duration_s)
    steps = duration_s / 0.001
    block_us = {label: seconds / steps * 1e6 for label, seconds in profiler.seconds.items()}
    block_calls = {label: count / steps for label, count in profiler.calls.items()}
    evals_per_step = profiler.evals / steps
    step_us = 1e6 * 0.001 / profiled_rtf
    base_step_us = 1e6 * 0.001 / base
    print(
        f"cost per 1 ms step in a profiled run of the full loop ({step_us:.0f} us in all, "
        f"{step_us / base_step_us:.1f}x the plant alone's {base_step_us:.0f} us), by block (its output "
        "ports, cache entries and events):"
    )
    for label, us in sorted(block_us.items(), key=lambda item: -item[1]):
        print(
            f"  {label:28s} {us:7.1f} us  {us / base_step_us:5.2f}x plant alone  "
            f"{block_calls[label]:4.1f} calls from Drake per step"
        )
    rest = step_us - sum(block_us.values())
    print(f"  {'plant, framework and rest':28s} {rest:7.1f} us  {rest / base_step_us:5.2f}x plant alone")
    print(
        f"  calls from Drake into Python: {sum(block_calls.values()):.1f} per step; Evals from Python "
        f"into Drake: {evals_per_step:.1f} per step"
    )
    results["calls_from_drake_per_step"] = sum(block_calls.values())
    results["evals_per_step"] = evals_per_step
    results["block_us"] = block_us
    print(
        f"foot-wrench QP inside the balancer loop ({len(in_loop_qp)} solves): "
        f"median {np.median(in_loop_qp):.1f} us, 99th percentile {np.percentile(in_loop_qp, 99):.1f} us"
    )
    print("foot-wrench QP on 2000 random demands around standing, per solver (same problems):")
    for solver, (median, p99) in qp_solve_times().items():
        print(f"  {solver:10s} median {median:7.1f} us   99th percentile {p99:7.1f} us")
    if analysis:
        results.update(analysis_costs(results.get(full)))
    return results
