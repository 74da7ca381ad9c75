"""The run's warm-up before its clock starts: the compiled kernels for the kinds of arrays the blocks
pass (teleop_drake.maths.kernels compiles a kernel once per kind)."""

from __future__ import annotations

from collections.abc import Iterator

from pydrake.systems.framework import Diagram


def warm_up_step(diagram: Diagram, context) -> None:
    """One discrete update of the built diagram, evaluated on a copy of its context (nothing is
    changed): numba compiles a kernel once per kind of array it is given (read-only, strided, ...),
    so this compiles, or loads from the cache, exactly the kinds the blocks pass, before the clock
    of a run paced at real time starts. The copy's cache entries are marked out of date first: the
    run's set-up has evaluated some of the blocks' outputs already, and a copy holds copies of
    those values (a read-only polygon's copy is writable), so the blocks' kernels would be compiled
    here for other kinds of arrays than the run's, and the run's kinds compiled in its first steps.
    Then every output of the project's blocks is evaluated on the copy too. A diagram without one
    common update period has no discrete update here."""
    clone = context.Clone()
    clone.SetAllCacheEntriesOutOfDate()
    try:
        diagram.EvalUniquePeriodicDiscreteUpdate(clone)
    except RuntimeError:
        pass
    # And every output of the project's blocks, which the logs and overlays read (the integrator's
    # com_velocity_command, for one, computes its step only for them). Best effort: an output that cannot be evaluated here (an input left unconnected in this
    # diagram, a reference path's UserError) is skipped; if the run reads it, the run says so.
    for system, system_context in project_blocks(diagram, clone):
        for i in range(system.num_output_ports()):
            try:
                system.get_output_port(i).Eval(system_context)
            except Exception:  # noqa: BLE001 - see above
                pass


def project_blocks(diagram: Diagram, context) -> Iterator[tuple[object, object]]:
    """(system, its context) for every teleop_drake LeafSystem in ``diagram`` and its sub-diagrams."""
    for system in diagram.GetSystems():
        if isinstance(system, Diagram):
            yield from project_blocks(system, context)
        elif type(system).__module__.startswith("teleop_drake"):
            yield system, system.GetMyContextFromRoot(context)
