"""The package's layout (teleop_drake's subpackages): imports point one way, from the pure maths
up to the applications, with no cycle and no private name taken from another module."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import teleop_drake

PACKAGE_DIR = Path(teleop_drake.__file__).parent

#: The layers, lowest first: a module may import its own layer's modules and those below.
LAYERS = ("common", "robot", "maths", "blocks", "builders", "simulation", "analysis", "apps")


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE_DIR.rglob("*.py"))}


def _imports(path: Path) -> list[tuple[str, list[str], int]]:
    """(module imported, names taken from it, line) for every teleop_drake import of a file,
    also those inside functions."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.split(".")[0] == "teleop_drake":
                out.append((node.module, [a.name for a in node.names], node.lineno))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "teleop_drake":
                    out.append((alias.name, [], node.lineno))
    return out


def _layer(module: str) -> int | None:
    """The layer's rank of a module (None for the package's top level, which is the public API)."""
    parts = module.split(".")
    if len(parts) < 2 or parts[1] in ("__main__",):
        return None
    return LAYERS.index(parts[1])


def _resolve(module: str, names: list[str], modules: dict[str, Path]) -> list[str]:
    """The package's modules an import statement loads: ``from a.b import c`` is a.b, or a.b.c
    where c is a module."""
    targets = [f"{module}.{n}" for n in names if f"{module}.{n}" in modules]
    if module in modules and (len(targets) < len(names) or not names):
        targets.append(module)
    return targets


def test_every_module_is_in_a_layer():
    """Every module but the package's own __init__ and __main__ lives in one of the layers."""
    for module in _modules():
        if module in ("teleop_drake", "teleop_drake.__main__"):
            continue
        assert module.split(".")[1] in LAYERS, module


def test_imports_point_down():
    """No module imports from a higher layer, nor from the package's top level (the public API,
    which imports everything)."""
    modules = _modules()
    wrong = []
    for module, path in modules.items():
        rank = _layer(module)
        if rank is None:
            continue
        for imported, names, line in _imports(path):
            for target in _resolve(imported, names, modules):
                target_rank = _layer(target)
                if target_rank is None or target_rank > rank:
                    wrong.append(f"{path.relative_to(PACKAGE_DIR.parent)}:{line} imports {target}")
    assert not wrong, "\n".join(wrong)


def test_no_import_cycles():
    """The graph of module imports (inside functions too) has no cycle."""
    modules = _modules()
    graph = {
        m: {t for imported, names, _ in _imports(p) for t in _resolve(imported, names, modules) if t != m}
        for m, p in modules.items()
        if m != "teleop_drake"
    }
    state: dict[str, int] = {}
    cycles = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if nxt == "teleop_drake" or nxt not in graph:
                continue
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(stack[stack.index(nxt) :] + [nxt]))
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, "\n".join(cycles)


def test_no_private_names_across_modules():
    """No module takes a private name (leading underscore) from another module of the package,
    nor from numpy's private modules."""
    wrong = []
    for module, path in _modules().items():
        for imported, names, line in _imports(path):
            private = [n for n in names if n.startswith("_")]
            if private:
                wrong.append(f"{module}:{line} takes {private} from {imported}")
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("numpy"):
                if any(part.startswith("_") for part in node.module.split(".")):
                    wrong.append(f"{module}:{node.lineno} imports numpy's private {node.module}")
    assert not wrong, "\n".join(wrong)


def test_public_api_at_the_top_level():
    """The public API is importable from teleop_drake itself and listed in __all__: the scenario
    loader, the builders, the runner and every block class."""
    for name in (
        "load_scenario",
        "Scenario",
        "build_teleop_diagram",
        "build_balancing_diagram",
        "run_scenario",
        "RunOptions",
        "HugMaster",
        "HapticFeedback",
        "NullSpaceIntegrator",
        "ComplianceBalancer",
        "RobotKinematics",
        "SupportPolygon",
        "HumanOperator",
        "PassivityObserver",
    ):
        assert name in teleop_drake.__all__, name
        assert getattr(teleop_drake, name) is not None
    for name in teleop_drake.__all__:
        assert hasattr(teleop_drake, name), name


@pytest.mark.parametrize("module", sorted(m for m in _modules() if m.startswith("teleop_drake.blocks.")))
def test_each_block_module_is_named_as_its_system(module):
    """Each block module defines a LeafSystem class named as the module in CamelCase
    (hug_master: HugMaster), or, for the operator, the operator models."""
    from pydrake.systems.framework import LeafSystem

    stem = module.rsplit(".", 1)[1]
    if stem == "__init__" or module == "teleop_drake.blocks":
        return
    loaded = importlib.import_module(module)
    expected = "".join(part.capitalize() for part in stem.split("_"))
    if stem == "operator":
        names = ["HumanOperator", "ScriptedOperator", "MeshcatOperator", "ReplayOperator"]
    else:
        names = [expected]
    for name in names:
        cls = getattr(loaded, name, None)
        assert isinstance(cls, type) and issubclass(cls, LeafSystem), f"{module} has no LeafSystem {name}"


def test_no_module_much_over_600_lines():
    """No module is much over 600 lines (650)."""
    long = {m: len(p.read_text().splitlines()) for m, p in _modules().items()}
    assert not {m: n for m, n in long.items() if n > 650}


def _snapshot(system) -> dict:
    """A system's attributes, with numpy arrays copied and other objects by identity and, for the
    plain values, by value."""
    import numpy as np

    out = {}
    for key, value in vars(system).items():
        if isinstance(value, np.ndarray):
            out[key] = value.copy()
        elif isinstance(value, bool | int | float | str | tuple | type(None)):
            out[key] = value
        else:
            out[key] = id(value)
    return out


def test_blocks_keep_their_state_in_the_context():
    """Stepping experiment III's loop (no Meshcat) for 50 ms changes no attribute of any block: the
    state and the scratch (the plant context, the foot-wrench QP) live in the Context;
    two Contexts of the balancer have their own QP."""
    import numpy as np
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import LeafSystem

    scenario = teleop_drake.load_scenario("experiment3")
    diagram, systems = teleop_drake.build_teleop_diagram(scenario)
    leaves = [
        s
        for s in diagram.GetSystems()
        if isinstance(s, LeafSystem) and type(s).__module__.startswith("teleop_drake")
    ]
    assert len(leaves) >= 8
    before = {s.get_name(): _snapshot(s) for s in leaves}
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.05)
    for s in leaves:
        after = _snapshot(s)
        for key, value in before[s.get_name()].items():
            same = np.array_equal(value, after[key]) if isinstance(value, np.ndarray) else value == after[key]
            assert same, f"{s.get_name()}.{key} changed"
    balancer = systems.balancing.balancer
    context = balancer.CreateDefaultContext()
    clone = context.Clone()
    entry = balancer.wrench_qp_scratch
    a = entry.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()
    b = entry.get_mutable_cache_entry_value(clone).GetMutableValueOrThrow()
    assert a is not b
