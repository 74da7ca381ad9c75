"""The standing keyframe for any stance: solved by inverse kinematics, cached by content.

A scenario's stance puts each sole centre at (x, y) on the ground, turned by a yaw. The shipped
keyframe (``models/toro/standing_keyframe.yaml``) stands in the default stance; for another,
:func:`solve_stance_keyframe` solves for the configuration closest to that keyframe's posture
(every joint, and the pelvis orientation; its height is free) with

- each sole frame S at (x_m, y_m, 0) with R_WS = R_z(yaw_rad): the feet flat where the stance
  puts them;
- the CoM's ground projection at the centroid of the stance's support polygon (its CoP
  rectangles and f_min, teleop_drake.maths.polygon.support_polygon): the same margin to every
  edge the default stance has;
- the joint limits.

Drake's InverseKinematics, SNOPT (or the default solver): about 0.1 s. :func:`stance_keyframe`
keeps each solution in a cache folder, keyed by the content it was solved from (the model file,
the nominal keyframe file, the stance and f_min), so a stance is solved once:
``$TELEOP_DRAKE_CACHE`` or ``~/.cache/teleop-drake``, ``keyframes/<sha256>.yaml``.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
from pydrake.math import RotationMatrix
from pydrake.multibody.inverse_kinematics import ComPositionConstraint, InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import Solve

from teleop_drake.builders.scenario import FootConfig, StanceConfig
from teleop_drake.common.errors import UserError
from teleop_drake.maths.compliance import GRAVITY_M_S2
from teleop_drake.maths.polygon import FootContact, polygon_centroid, support_polygon
from teleop_drake.robot.model import (
    DEFAULT_KEYFRAME,
    DEFAULT_URDF,
    Keyframe,
    add_toro,
    load_keyframe,
    set_keyframe,
)

#: Bump when the solve changes, so that cached keyframes from another version are not reused.
SOLVER_VERSION = 1

#: How far (m, rad) a solved sole may be from the stance's pose.
SOLVED_FOOT_TOLERANCE = 1e-4


def _contacts(stance: StanceConfig) -> list[FootContact]:
    return [
        FootContact(f.x_m, f.y_m, f.yaw_rad, f.cop_x_min_m, f.cop_x_max_m, f.cop_y_min_m, f.cop_y_max_m)
        for f in (stance.right_foot, stance.left_foot)
    ]


def solve_stance_keyframe(
    stance: StanceConfig,
    f_min_N: float,
    nominal: Keyframe | None = None,
    urdf: Path | str = DEFAULT_URDF,
) -> Keyframe:
    """The keyframe that stands in ``stance`` (module docstring), closest to ``nominal``'s posture
    (default: the shipped keyframe). UserError naming the stance when no such pose exists (feet
    too far apart for the legs, a polygon the CoM cannot reach)."""
    plant = MultibodyPlant(0.0)
    add_toro(plant, urdf)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    set_keyframe(plant, context, nominal if nominal is not None else load_keyframe(DEFAULT_KEYFRAME))
    q_nominal = plant.GetPositions(context).copy()
    weight_N = plant.CalcTotalMass(context) * GRAVITY_M_S2
    polygon = support_polygon(_contacts(stance), f_min_N, weight_N)
    if len(polygon) < 3:
        raise UserError(
            f"stance: its support polygon (f_min_N = {f_min_N}) has no area; no keyframe stands in it"
        )
    centroid = polygon_centroid(polygon)

    ik = InverseKinematics(plant, context, with_joint_limits=True)
    q = ik.q()
    prog = ik.get_mutable_prog()
    world = plant.world_frame()
    for foot, side in ((stance.right_foot, "r"), (stance.left_foot, "l")):
        sole = plant.GetFrameByName(f"{side}_sole")
        p = [foot.x_m, foot.y_m, 0.0]
        ik.AddPositionConstraint(sole, np.zeros(3), world, p, p)
        ik.AddOrientationConstraint(
            sole, RotationMatrix(), world, RotationMatrix.MakeZRotation(foot.yaw_rad), 0.0
        )
    p_WCm = prog.NewContinuousVariables(3, "p_WCm")
    prog.AddConstraint(ComPositionConstraint(plant, None, world, ik.context()), np.concatenate([q, p_WCm]))
    prog.AddBoundingBoxConstraint(
        [centroid[0], centroid[1], -np.inf], [centroid[0], centroid[1], np.inf], p_WCm
    )
    # The nominal posture: every joint and the pelvis orientation (the position is set by the feet).
    weights = np.ones(len(q_nominal))
    weights[4:7] = 0.0
    prog.AddQuadraticErrorCost(np.diag(weights), q_nominal, q)
    prog.SetInitialGuess(q, q_nominal)
    prog.SetInitialGuess(p_WCm, plant.CalcCenterOfMassPositionInWorld(context))
    result = Solve(prog)
    where = (
        f"stance right_foot ({stance.right_foot.x_m}, {stance.right_foot.y_m}, {stance.right_foot.yaw_rad}), "
        f"left_foot ({stance.left_foot.x_m}, {stance.left_foot.y_m}, {stance.left_foot.yaw_rad})"
    )
    if not result.is_success():
        raise UserError(f"{where}: no standing keyframe found ({result.get_solution_result().name})")
    q_solved = result.GetSolution(q)
    plant.SetPositions(context, q_solved)
    for foot, side in ((stance.right_foot, "r"), (stance.left_foot, "l")):
        X = plant.CalcRelativeTransform(context, world, plant.GetFrameByName(f"{side}_sole"))
        error = np.linalg.norm(X.translation() - [foot.x_m, foot.y_m, 0.0])
        tilt = (X.rotation().inverse() @ RotationMatrix.MakeZRotation(foot.yaw_rad)).ToAngleAxis().angle()
        if error > SOLVED_FOOT_TOLERANCE or tilt > SOLVED_FOOT_TOLERANCE:
            raise UserError(f"{where}: the solved feet are {error:.1e} m and {tilt:.1e} rad off; no keyframe")
    quaternion = q_solved[:4] / np.linalg.norm(q_solved[:4])
    joints = {}
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_positions() == 1:
            joints[joint.name()] = round(float(q_solved[joint.position_start()]), 9)
    return Keyframe(
        [round(float(v), 9) for v in q_solved[4:7]],
        [round(float(v), 12) for v in quaternion],
        joints,
    )


def cache_dir() -> Path:
    """The cache folder: ``$TELEOP_DRAKE_CACHE``, else ``~/.cache/teleop-drake``."""
    return Path(os.environ.get("TELEOP_DRAKE_CACHE") or Path.home() / ".cache" / "teleop-drake")


def _foot_key(foot: FootConfig) -> list[float]:
    return [
        foot.x_m,
        foot.y_m,
        foot.yaw_rad,
        foot.cop_x_min_m,
        foot.cop_x_max_m,
        foot.cop_y_min_m,
        foot.cop_y_max_m,
    ]


def stance_key(stance: StanceConfig, f_min_N: float, nominal_file: Path, urdf: Path) -> str:
    """The cache key: a sha256 of what the keyframe is solved from (the files' bytes, the stance,
    f_min, SOLVER_VERSION)."""
    digest = hashlib.sha256()

    def add(data: bytes) -> None:  # each part length-prefixed, so parts cannot run together
        digest.update(len(data).to_bytes(8, "little") + data)

    add(Path(urdf).read_bytes())
    add(Path(nominal_file).read_bytes())
    fields = {
        "right_foot": _foot_key(stance.right_foot),
        "left_foot": _foot_key(stance.left_foot),
        "f_min_N": f_min_N,
        "version": SOLVER_VERSION,
    }
    add(json.dumps(fields, sort_keys=True).encode())
    return digest.hexdigest()


def keyframe_text(keyframe: Keyframe, note: str) -> str:
    """A keyframe file's text (the shipped files' layout), headed by a comment ``note``."""
    lines = [f"# {line}" for line in note.splitlines()]
    lines += [
        f"pelvis_position_m: [{', '.join(repr(float(v)) for v in keyframe.pelvis_position_m)}]",
        f"pelvis_quaternion_wxyz: [{', '.join(repr(float(v)) for v in keyframe.pelvis_quaternion_wxyz)}]",
        "joint_positions_rad:",
    ]
    lines += [f"  {name}: {value!r}" for name, value in keyframe.joint_positions_rad.items()]
    return "\n".join(lines) + "\n"


def stance_keyframe(
    stance: StanceConfig,
    f_min_N: float,
    nominal_file: Path | str = DEFAULT_KEYFRAME,
    urdf: Path | str = DEFAULT_URDF,
) -> Path:
    """The path of the keyframe solved for ``stance`` (solve_stance_keyframe from the keyframe in
    ``nominal_file``), from the cache, or solved and written there first."""
    key = stance_key(stance, f_min_N, Path(nominal_file), Path(urdf))
    path = cache_dir() / "keyframes" / f"{key}.yaml"
    if path.is_file():
        return path
    keyframe = solve_stance_keyframe(stance, f_min_N, load_keyframe(nominal_file), urdf)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(f".{os.getpid()}.tmp")
    temporary.write_text(
        keyframe_text(
            keyframe,
            f"Standing keyframe solved for a stance (teleop_drake.builders.stance_keyframe).\nkey {key}",
        )
    )
    temporary.replace(path)  # atomic: a concurrent run reads the old file or the new one
    return path
