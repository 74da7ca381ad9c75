"""Builds the simulation Diagram: plant, scene graph, ground, robot, controller, Meshcat."""

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    AddContactMaterial,
    Box,
    Meshcat,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    ProximityProperties,
    Role,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from teleop_drake.blocks.stand_in_controller import (
    StandInController,
    default_standing_gains,
    static_standing_torques,
)
from teleop_drake.common.errors import UserError
from teleop_drake.common.meshcat_lifetime import hold_meshcat
from teleop_drake.robot.model import (
    DEFAULT_KEYFRAME,
    DEFAULT_URDF,
    Keyframe,
    actuated_joint_indices,
    add_toro,
    load_keyframe,
    set_keyframe,
)

GROUND_STIFFNESS_N_PER_M = 1.0e6
GROUND_FRICTION = 1.0


def default_plant_config() -> MultibodyPlantConfig:
    """The simulated plant, as Drake's MultibodyPlantConfig (a scenario's ``plant:`` holds one):

    - time_step: the discrete period of the plant, and of every block (the builders pass it on),
      0.001 s (1 kHz, as TORO);
    - contact_model "point", discrete_contact_approximation "sap";
    - use_sampled_output_ports false: the plant's state is advanced by a periodic *discrete*
      update, like every block's, and its outputs are computed from the current state. So one
      step of the whole Diagram is one set of simultaneous updates from the same sample (what a
      sampled-data controller does, and what linearisation through
      ``EvalUniquePeriodicDiscreteUpdate`` needs: teleop_drake.analysis.linearize), and each
      block's outputs are computed once a step. Drake's default (true) advances the plant by an
      *unrestricted* update, which the Simulator applies before the discrete ones: the blocks
      then update from the plant's new state, and everything that reads both is computed twice
      a step. The two agree closely, not bit for bit (about 2e-6 m/s in the pelvis velocity
      after 0.3 s of standing).
    """
    return MultibodyPlantConfig(
        time_step=0.001,
        contact_model="point",
        discrete_contact_approximation="sap",
        use_sampled_output_ports=False,
    )


def add_ground(plant: MultibodyPlant) -> None:
    """A flat ground: a half space z <= 0, with mu = 1 and the robot's contact stiffness."""
    props = ProximityProperties()
    AddContactMaterial(
        dissipation=20.0,
        point_stiffness=GROUND_STIFFNESS_N_PER_M,
        friction=CoulombFriction(GROUND_FRICTION, GROUND_FRICTION),
        properties=props,
    )
    props.AddProperty("material", "relaxation_time", 0.002)
    # A thick box rather than a HalfSpace: Drake 1.58 warns that half spaces
    # cannot take part in deformable contact.
    plant.RegisterCollisionGeometry(
        plant.world_body(), RigidTransform([0.0, 0.0, -0.5]), Box(20.0, 20.0, 1.0), "ground", props
    )
    plant.RegisterVisualGeometry(
        plant.world_body(),
        RigidTransform([0.0, 0.0, -0.005]),
        Box(4.0, 4.0, 0.01),
        "ground_visual",
        np.array([0.55, 0.58, 0.55, 1.0]),
    )


def make_plant(
    builder: DiagramBuilder, config: MultibodyPlantConfig, urdf: Path | str
) -> tuple[MultibodyPlant, SceneGraph]:
    """The robot and the ground in a MultibodyPlant (with its SceneGraph) made from ``config``."""
    if not config.time_step > 0:
        raise UserError(f"plant.time_step must be positive (a discrete plant), got {config.time_step!r}")
    plant, scene_graph = AddMultibodyPlant(config, builder)
    add_toro(plant, urdf)
    add_ground(plant)
    plant.Finalize()
    return plant, scene_graph


@dataclass
class StandingSystems:
    """Handles to the systems :func:`add_standing_systems` adds to a builder."""

    plant: MultibodyPlant
    scene_graph: SceneGraph
    controller: StandInController | None
    visualizer: MeshcatVisualizer | None
    keyframe: Keyframe


def _with_line(message: str, path: Path) -> str:
    """``message`` (``keyframe: joint_positions_rad.NAME ...``) with the line of NAME in the file."""
    match = re.search(r"joint_positions_rad\.(\w+)", message)
    if match:
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            if re.match(rf"\s+{match.group(1)}\s*:", line):
                return f"line {number}: {message.removeprefix('keyframe: ')}"
    return message


def add_standing_systems(
    builder: DiagramBuilder,
    *,
    controller: str = "stand_in",
    plant_config: MultibodyPlantConfig | None = None,
    urdf: Path | str = DEFAULT_URDF,
    keyframe: Keyframe | Path | str = DEFAULT_KEYFRAME,
    meshcat: Meshcat | None = None,
    visualizer_period_s: float = 1.0 / 30.0,
) -> StandingSystems:
    """Adds the robot standing on the ground at its keyframe to ``builder``.

    Args:
        controller: "stand_in" (joint PD + static feedforward, until the
            compliance balancer lands), "none" (zero torques: the robot falls)
            or "external" (the caller connects the actuation input).
        meshcat: when given, a MeshcatVisualizer draws the illustration geometry.

    The plant's default state is the keyframe, so a fresh context starts there.
    """
    plant_config = plant_config or default_plant_config()
    source = None
    if not isinstance(keyframe, Keyframe):
        source = Path(keyframe)
        keyframe = load_keyframe(keyframe)
    plant, scene_graph = make_plant(builder, plant_config, urdf)
    plant_context = plant.CreateDefaultContext()
    try:
        set_keyframe(plant, plant_context, keyframe)
    except UserError as e:
        if source is None:
            raise
        raise UserError(f"{source}: {_with_line(str(e), source)}") from None
    plant.SetDefaultPositions(plant.GetPositions(plant_context))

    stand_in = None
    if controller == "stand_in":
        q_idx, _ = actuated_joint_indices(plant)
        sole_frames = [plant.GetFrameByName("r_sole"), plant.GetFrameByName("l_sole")]
        tau_ff = static_standing_torques(plant, plant_context, sole_frames)
        names = [plant.get_joint_actuator(i).joint().name() for i in plant.GetJointActuatorIndices()]
        kp, kd = default_standing_gains(names)
        stand_in = builder.AddNamedSystem(
            "stand_in_controller",
            StandInController(plant, plant.GetPositions(plant_context)[q_idx], tau_ff, kp, kd),
        )
        builder.Connect(plant.get_state_output_port(), stand_in.robot_state_input)
        builder.Connect(stand_in.joint_torques_output, plant.get_actuation_input_port())
    elif controller == "external":
        pass  # the caller connects the plant's actuation input
    elif controller == "none":
        zero = builder.AddNamedSystem("zero_torques", ConstantVectorSource(np.zeros(plant.num_actuators())))
        builder.Connect(zero.get_output_port(), plant.get_actuation_input_port())
    else:
        raise ValueError(f"controller must be 'stand_in', 'none' or 'external', got {controller!r}")

    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder,
            scene_graph,
            # Held: the Diagram (with Python LeafSystems in it) may be collected on any thread.
            hold_meshcat(meshcat),
            MeshcatVisualizerParams(publish_period=visualizer_period_s, role=Role.kIllustration),
        )
    return StandingSystems(plant, scene_graph, stand_in, visualizer, keyframe)


@dataclass
class StandingSetup(StandingSystems):
    """What :func:`build_standing_diagram` returns: the handles to the parts, and the diagram."""

    diagram: Diagram


def build_standing_diagram(**kwargs) -> StandingSetup:
    """The robot standing at its keyframe, as a built Diagram (see :func:`add_standing_systems`)."""
    builder = DiagramBuilder()
    systems = add_standing_systems(builder, **kwargs)
    diagram = builder.Build()
    diagram.set_name("teleop_drake_standing")
    return StandingSetup(**vars(systems), diagram=diagram)
