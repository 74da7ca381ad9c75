"""Scenarios as files: documented dataclasses with units, loaded from YAML.

A scenario file (``scenarios/*.yaml``) holds a :class:`Scenario`. Every field
has a default, so a file need only say what differs; an unknown or mistyped
field is an error that names it. Load with :func:`load_scenario`.
"""

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.multibody.plant import MultibodyPlantConfig

from teleop_drake.builders.plant import default_plant_config
from teleop_drake.common.errors import UserError
from teleop_drake.maths.compliance import BalancerConfig, validate_balancer_config
from teleop_drake.maths.haptics import HapticConfig, validate_haptic_config
from teleop_drake.maths.human_arm import (
    HumanOperatorConfig,
    MeshcatOperatorConfig,
    ScriptedOperatorConfig,
    validate_human_operator_config,
    validate_meshcat_operator_config,
    validate_scripted_operator_config,
)
from teleop_drake.maths.master import MasterConfig, validate_master_config
from teleop_drake.maths.null_space import NullSpaceConfig, validate_nullspace_config
from teleop_drake.maths.operator_disturbance import (
    OperatorDisturbanceConfig,
    validate_operator_disturbance_config,
)
from teleop_drake.maths.passivity import PassivityConfig, validate_passivity_config
from teleop_drake.robot.model import DEFAULT_URDF, REPO_ROOT, model_body_names

SCENARIO_DIR = REPO_ROOT / "scenarios"


@dataclass
class FootConfig:
    """One foot of the stance.

    Fields:
        x_m, y_m, yaw_rad: the sole centre's planar pose in the world (m, rad). The
            simulated robot starts from its keyframe; these must match where the
            keyframe puts the feet (checked when the diagram is built).
        cop_x_min_m, cop_x_max_m, cop_y_min_m, cop_y_max_m: the CoP rectangle S_k
            in the sole frame (m): where the balancer lets the CoP go. x: the paper's
            (the polygon from -3 to +7 cm). y: +-4 cm, 1 cm inside the 10 cm wide sole (the
            paper gives no y extent): a CoP at the sole's edge leaves the foot on the verge
            of rolling over that edge, with no moment left to stop it.
    """

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    cop_x_min_m: float = -0.03
    cop_x_max_m: float = 0.07
    cop_y_min_m: float = -0.04
    cop_y_max_m: float = 0.04


@dataclass
class StanceConfig:
    """Both feet flat on the ground. The default is the paper's stance: CoP rectangles
    that make the support polygon span x = -3 cm to +7 cm."""

    right_foot: FootConfig = field(default_factory=lambda: FootConfig(y_m=-0.10))
    left_foot: FootConfig = field(default_factory=lambda: FootConfig(y_m=0.10))


@dataclass
class TargetMove:
    """A move of a desired pose's position by ``offset_m`` (world, m), a smooth
    (minimum-jerk) ramp from ``start_s`` over ``duration_s`` (0: a step).

    target: "com", "right_hand" or "left_hand".
    """

    target: str = "com"
    start_s: float = 0.0
    duration_s: float = 0.0
    offset_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


@dataclass
class PushConfig:
    """An external push: ``force_N`` (world, N) at the origin of ``body`` from
    ``start_s`` for ``duration_s``."""

    body: str = "pelvis"
    force_N: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    start_s: float = 1.0
    duration_s: float = 0.1


@dataclass
class TeleopConfig:
    """The teleoperation loop (paper Fig. 2, upper block).

    Fields:
        enabled: run the loop (False: the balancer's targets follow target_moves).
        operator: "human" (the paper's user: one model of a person told to reach as far as
            possible along x, reacting to what it feels and sees; the experiments' operator),
            "scripted" (a compliant human arm following a script), "interactive"
            (Meshcat sliders and gamepad), "replay" (an operator log of an earlier run)
            "external" (the diagram exports an operator_force input port) or "disturbance"
            (forces straight on the handles, no human: random, constant, spikes, NaN).
        human: the human operator model (HumanOperatorConfig; its defaults are the experiments').
        scripted: the scripted human. interactive: the browser controls. disturbance: the
            forces of operator "disturbance".
        replay_file: the operator log (operator_log.npz of an earlier run) for "replay".
        master: the HUG master device. haptics: cues and command scaling (eq. 20-23).
        nullspace: the null-space CoM law (eq. 19).
        passivity: the passivity observer (always on) and controller (off by default) on
            the operator port.
    """

    enabled: bool = False
    operator: str = "scripted"
    human: HumanOperatorConfig = field(default_factory=HumanOperatorConfig)
    scripted: ScriptedOperatorConfig = field(default_factory=ScriptedOperatorConfig)
    interactive: MeshcatOperatorConfig = field(default_factory=MeshcatOperatorConfig)
    disturbance: OperatorDisturbanceConfig = field(default_factory=OperatorDisturbanceConfig)
    replay_file: str = ""
    master: MasterConfig = field(default_factory=MasterConfig)
    haptics: HapticConfig = field(default_factory=HapticConfig)
    nullspace: NullSpaceConfig = field(default_factory=NullSpaceConfig)
    passivity: PassivityConfig = field(default_factory=PassivityConfig)


@dataclass
class Scenario:
    """One simulated scenario.

    Fields:
        name: a label for logs.
        description: what the scenario shows, one line (``teleop-drake scenarios`` lists them).
        duration_s: simulated time, s.
        controller: "balancer" (the compliance balancer), "stand_in" (joint PD) or "none".
        stance: feet and CoP rectangles.
        balancer: the balancer's gains and contact model.
        target_moves: scripted moves of the desired CoM and hand positions.
        pushes: external pushes.
        plant: the simulated plant, Drake's MultibodyPlantConfig (its field names: time_step, s,
            contact_model, ...; teleop_drake.builders.plant.default_plant_config).
        model, keyframe: files (empty: the defaults in models/toro/).
        stop_on_fall: end the run when the robot falls.
        stop_on_lost_balance: end the run when the CoM's ground projection leaves the
            support polygon or a foot loses contact (as the paper's experiment I did).
        teleop: the teleoperation loop.
    """

    name: str = "stand"
    description: str = ""
    duration_s: float = 5.0
    controller: str = "balancer"
    stance: StanceConfig = field(default_factory=StanceConfig)
    balancer: BalancerConfig = field(default_factory=BalancerConfig)
    target_moves: list[TargetMove] = field(default_factory=list)
    pushes: list[PushConfig] = field(default_factory=list)
    plant: MultibodyPlantConfig = field(default_factory=default_plant_config)
    model: str = ""
    keyframe: str = ""
    stop_on_fall: bool = True
    stop_on_lost_balance: bool = False
    teleop: TeleopConfig = field(default_factory=TeleopConfig)


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def known_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def resolve_scenario_path(name_or_path: str) -> Path:
    """A scenario name (``stand``) or a path to a YAML file."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        if not path.is_file():
            raise UserError(f"scenario file not found: {path}")
        return path
    candidate = SCENARIO_DIR / f"{name_or_path}.yaml"
    if not candidate.is_file():
        raise UserError(f"unknown scenario {name_or_path!r} (known: {', '.join(known_scenarios())})")
    return candidate


def _yaml_nodes(text: str, path: Path):
    """The file's YAML node tree (PyYAML's composer: marks with lines), or a UserError naming the
    file and the line of a syntax error."""
    try:
        return yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        where = f":{mark.line + 1}" if mark is not None else ""
        raise UserError(
            f"scenario file {path}{where}: not valid YAML: {e.problem or _first_line(e)}"
        ) from None


def _fields(node, prefix: str = ""):
    """Every field of a node tree, depth first: (dotted path, its key node, its value node). A list
    item's path ends in its index, and it has no key node (None)."""
    if isinstance(node, yaml.MappingNode):
        items = [(f"{prefix}.{k.value}" if prefix else str(k.value), k, v) for k, v in node.value]
    elif isinstance(node, yaml.SequenceNode):
        items = [(f"{prefix}.{i}", None, item) for i, item in enumerate(node.value)]
    else:
        return
    for path, key, value in items:
        yield path, key, value
        yield from _fields(value, path)


def _find_key(nodes, key: str):
    """(dotted field path, 1-based line) of the first mapping key ``key``, or None."""
    for path, k, _ in _fields(nodes):
        if k is not None and k.value == key:
            return path, k.start_mark.line + 1
    return None


def _find_value(nodes, value: str):
    """(dotted field path, 1-based line) of the first scalar value ``value``, or None."""
    for path, _, v in _fields(nodes):
        if isinstance(v, yaml.ScalarNode) and v.value == value:
            return path, v.start_mark.line + 1
    return None


def _locate(error: Exception, nodes) -> str:
    """Where in the file a yaml_load_typed error is: ``line N, field a.b.c: ...``."""
    text = _first_line(error)
    found = None
    unknown = re.search(r"The fields \[(.*?)\] were unknown", text)
    if unknown:
        names = [n.strip().strip("'\"") for n in unknown.group(1).split(",")]
        found = _find_key(nodes, names[0])
        if found:
            return f"line {found[1]}: unknown field {found[0]!r}"
    quoted = re.search(r"for '([^']+)'", text)
    if quoted:
        found = _find_key(nodes, quoted.group(1))
    else:
        bad = re.search(r"could not convert string to \w+: '(.*)'", text)
        if bad:
            found = _find_value(nodes, bad.group(1))
    if found:
        return f"line {found[1]}, field {found[0]}: {text}"
    return text


def _line_of(nodes, dotted: str) -> int | None:
    """The 1-based line of a field path (``teleop.haptics.max_force_N``, ``pushes[0].force_N``)
    in a node tree, or None where the file does not set it."""
    wanted = ".".join(re.findall(r"[A-Za-z_]\w*|\d+", dotted))
    for path, key, value in _fields(nodes):
        if path == wanted:
            return (key or value).start_mark.line + 1
    return None


#: A top-level ``base: NAME`` line (read without parsing the file: Drake's loader parses it once).
_BASE_LINE = re.compile(r"^base:[ \t]*(?P<name>[^#\s]*)[ \t]*(#.*)?$")


def _read_scenario(path: Path, seen: tuple[Path, ...] = ()) -> Scenario:
    """The scenario of a file, on top of its base's (``base: NAME``) or the defaults: Drake's
    yaml_load_typed with the base as its defaults, the file parsed once. Only when that fails is
    the file composed again (PyYAML's node tree, with lines) to say where: errors name the file,
    the line and the field."""
    if path.resolve() in seen:
        chain = " -> ".join(str(p) for p in (*seen, path.resolve()))
        raise UserError(f"scenario file {path}: its bases make a cycle ({chain})")
    text = path.read_text()
    defaults = Scenario()
    lines = text.splitlines(keepends=True)
    for number, line in enumerate(lines):
        match = _BASE_LINE.match(line)
        if not match:
            continue
        name = match.group("name")
        where = f"scenario file {path}:{number + 1}"
        if not name:
            raise UserError(f"{where}: base must name a scenario or a file")
        try:
            base_path = (
                path.parent / name if name.endswith((".yaml", ".yml")) else resolve_scenario_path(name)
            )
        except UserError as e:
            raise UserError(f"{where}: base: {e}") from None
        if not base_path.is_file():
            raise UserError(f"{where}: base file not found: {base_path}")
        defaults = _read_scenario(base_path, (*seen, path.resolve()))
        # The base line is the loader's, not the schema's: blanked, so that lines keep their numbers.
        lines[number] = "\n"
        break
    try:
        return yaml_load_typed(schema=Scenario, data="".join(lines) or "{}", defaults=defaults)
    except Exception as e:
        nodes = _yaml_nodes(text, path)  # a syntax error is raised from here, with its line
        if nodes is not None and not isinstance(nodes, yaml.MappingNode):
            raise UserError(
                f"scenario file {path}: must be a mapping of fields, got {nodes.tag.rsplit(':', 1)[-1]}"
            ) from None
        raise UserError(f"scenario file {path}: {_locate(e, nodes)}") from None


def scenario_to_dict(scenario: Scenario) -> dict:
    """The scenario as plain data (its YAML form: what a file holding it would say)."""
    return yaml.safe_load(yaml_dump_typed(scenario))


def load_scenario(name_or_path: str) -> Scenario:
    """Loads and validates a scenario (a name in scenarios/ or a YAML file); a file may start from
    another with ``base: NAME``. Errors name the file, the line and the field."""
    path = resolve_scenario_path(name_or_path)
    scenario = _read_scenario(path)
    try:
        check_scenario(scenario, source=str(path))
    except UserError as e:
        # The line of the field the message names, where this file sets it.
        message = str(e)
        rest = message[len(str(path)) + 2 :] if message.startswith(f"{path}: ") else None
        field_path = re.match(r"[A-Za-z_][\w.\[\]]*", rest) if rest else None
        line = _line_of(_yaml_nodes(path.read_text(), path), field_path.group(0)) if field_path else None
        if line is None:
            raise
        raise UserError(f"{path}: line {line}: {rest}") from None
    return scenario


def check_scenario(scenario: Scenario, source: str = "scenario") -> None:
    """Every check a scenario file gets: its values (validate_scenario), its times
    (validate_scenario_times) and its push bodies (validate_scenario_bodies)."""
    validate_scenario(scenario, source=source)
    validate_scenario_times(scenario, source=source)
    validate_scenario_bodies(scenario, source=source)


def validate_scenario_bodies(scenario: Scenario, source: str = "scenario") -> None:
    """Checks that every push acts on a body of the scenario's model (its URDF's links)."""
    if not scenario.pushes:
        return
    model = Path(scenario.model) if scenario.model else DEFAULT_URDF
    if scenario.model and not model.is_absolute() and not model.exists():
        model = REPO_ROOT / model
    bodies = model_body_names(model)
    for i, push in enumerate(scenario.pushes):
        if push.body not in bodies:
            raise UserError(
                f"{source}: pushes[{i}].body must be a body of the model {model.name}, got {push.body!r} "
                f"(its bodies: {', '.join(bodies)})"
            )


def validate_scenario_times(scenario: Scenario, source: str = "scenario") -> None:
    """Checks that the file's timed events fall within its run: a push starts at or after 0 and
    before the end (one that starts later never acts), and a target move ends by the end (one
    longer than the run is cut short). A run shortened on purpose (``--duration``) is not
    checked against these."""
    end = scenario.duration_s
    for i, push in enumerate(scenario.pushes):
        if not (math.isfinite(push.start_s) and push.start_s >= 0.0):
            raise UserError(f"{source}: pushes[{i}].start_s must be >= 0 s, got {push.start_s!r}")
        if push.start_s >= end:
            raise UserError(
                f"{source}: pushes[{i}].start_s = {push.start_s!r} s is at or after the end of the run "
                f"(duration_s = {end!r} s): the push would never act"
            )
    for i, move in enumerate(scenario.target_moves):
        if move.start_s + move.duration_s > end + 1e-9:
            raise UserError(
                f"{source}: target_moves[{i}].duration_s: the move ends at "
                f"{move.start_s + move.duration_s!r} s, after the end of the run (duration_s = {end!r} s)"
            )


def validate_scenario(scenario: Scenario, source: str = "scenario") -> None:
    """Checks values the types cannot: signs, sizes, names, rectangles."""
    if not (math.isfinite(scenario.duration_s) and scenario.duration_s > 0):
        raise UserError(f"{source}: duration_s must be positive, got {scenario.duration_s!r}")
    if scenario.controller not in ("balancer", "stand_in", "none"):
        raise UserError(
            f"{source}: controller must be balancer, stand_in or none, got {scenario.controller!r}"
        )
    for side in ("right_foot", "left_foot"):
        foot = getattr(scenario.stance, side)
        for axis in ("x", "y"):
            lo, hi = getattr(foot, f"cop_{axis}_min_m"), getattr(foot, f"cop_{axis}_max_m")
            if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
                raise UserError(
                    f"{source}: stance.{side}.cop_{axis}_max_m ({hi}) must exceed cop_{axis}_min_m ({lo}): "
                    "the CoP rectangle has zero area"
                )
    validate_balancer_config(scenario.balancer, weight_N=None, prefix=f"{source}: balancer")
    for i, move in enumerate(scenario.target_moves):
        if move.target not in ("com", "right_hand", "left_hand"):
            raise UserError(
                f"{source}: target_moves[{i}].target must be com, right_hand or left_hand, got {move.target!r}"
            )
        if len(move.offset_m) != 3 or not all(math.isfinite(v) for v in move.offset_m):
            raise UserError(
                f"{source}: target_moves[{i}].offset_m must be 3 finite numbers, got {move.offset_m!r}"
            )
        if move.duration_s < 0 or move.start_s < 0:
            raise UserError(f"{source}: target_moves[{i}] start_s and duration_s must be >= 0")
    teleop = scenario.teleop
    if teleop.operator not in ("human", "scripted", "interactive", "replay", "external", "disturbance"):
        raise UserError(
            f"{source}: teleop.operator must be human, scripted, interactive, replay, external or disturbance, "
            f"got {teleop.operator!r}"
        )
    if teleop.enabled:
        if scenario.controller != "balancer":
            raise UserError(
                f"{source}: teleop.enabled needs controller: balancer, got {scenario.controller!r}"
            )
        if teleop.operator == "replay" and not teleop.replay_file:
            raise UserError(f"{source}: teleop.replay_file must name an operator log for operator: replay")
        validate_human_operator_config(teleop.human, prefix=f"{source}: teleop.human")
        validate_scripted_operator_config(teleop.scripted, prefix=f"{source}: teleop.scripted")
        validate_meshcat_operator_config(teleop.interactive, prefix=f"{source}: teleop.interactive")
        validate_operator_disturbance_config(teleop.disturbance, prefix=f"{source}: teleop.disturbance")
        validate_master_config(teleop.master, prefix=f"{source}: teleop.master")
        validate_haptic_config(teleop.haptics, prefix=f"{source}: teleop.haptics")
        validate_nullspace_config(teleop.nullspace, prefix=f"{source}: teleop.nullspace")
        validate_passivity_config(teleop.passivity, prefix=f"{source}: teleop.passivity")
        if teleop.human.lag_time_constant_s < scenario.plant.time_step:
            raise UserError(
                f"{source}: teleop.human.lag_time_constant_s must be at least plant.time_step "
                f"({scenario.plant.time_step!r} s), got {teleop.human.lag_time_constant_s!r}"
            )
    for i, push in enumerate(scenario.pushes):
        if len(push.force_N) != 3 or not all(math.isfinite(v) for v in push.force_N):
            raise UserError(f"{source}: pushes[{i}].force_N must be 3 finite numbers, got {push.force_N!r}")
        if push.duration_s <= 0:
            raise UserError(f"{source}: pushes[{i}].duration_s must be positive, got {push.duration_s!r}")
