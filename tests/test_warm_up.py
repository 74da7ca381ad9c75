"""Tests of the run's warm-up (teleop_drake.simulation.warm_up): it compiles what the run needs."""

from __future__ import annotations


def test_a_run_compiles_nothing_after_its_warm_up_step(monkeypatch):
    """Every kernel call in 0.6 s of experiment III (past the operator's start) passes the kinds of
    values (numba's types: read-only or not, contiguous or strided, ...) of a call the run's warm-up
    step made (one discrete update on a copy of the context), so the warm-up compiled what the run
    needs and no compile stalls a run at real time. The set-up evaluates the polygon and the
    kinematics first, as the run's does: a copy of a context keeps such values as copies (a
    read-only polygon becomes a writable one), which is why the warm-up marks the copy's cache
    entries out of date. The types are compared, not numba's signature counts, which other tests in
    the same process may have raised already. Every block's outputs are evaluated in both, as the
    run's logs read them."""
    import sys

    import numba
    from numba.core.registry import CPUDispatcher
    from pydrake.systems.analysis import Simulator

    from teleop_drake.builders.scenario import load_scenario
    from teleop_drake.builders.teleop import build_teleop_diagram
    from teleop_drake.simulation.warm_up import project_blocks, warm_up_step

    seen: dict[str, set] = {"warm-up": set(), "run": set()}
    phase = ["set-up"]
    for module_name, module in list(sys.modules.items()):
        if not module_name.startswith("teleop_drake.") or module_name.startswith(
            "teleop_drake.maths.kernels"
        ):
            continue
        for name, value in list(vars(module).items()):
            if isinstance(value, CPUDispatcher):

                def typed(*args, _kernel=value, _name=name):
                    if phase[0] in seen:
                        seen[phase[0]].add((_name, tuple(str(numba.typeof(a)) for a in args)))
                    return _kernel(*args)

                monkeypatch.setattr(module, name, typed)
    diagram, systems = build_teleop_diagram(load_scenario("experiment3"))
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    balancing = systems.balancing
    balancing.support_polygon.support_polygon_output.Eval(
        balancing.support_polygon.GetMyContextFromRoot(context)
    )
    balancing.kinematics.com_position_output.Eval(balancing.kinematics.GetMyContextFromRoot(context))
    phase[0] = "warm-up"
    warm_up_step(diagram, context)
    phase[0] = "run"
    for t in (0.2, 0.4, 0.6):
        simulator.AdvanceTo(t)
        for system, system_context in project_blocks(diagram, context):  # as the logs read them
            for i in range(system.num_output_ports()):
                try:
                    system.get_output_port(i).Eval(system_context)
                except RuntimeError:
                    pass
    assert seen["run"], "no kernel call was seen"
    assert seen["run"] <= seen["warm-up"], sorted(seen["run"] - seen["warm-up"])
