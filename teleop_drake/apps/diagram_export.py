"""``teleop-drake diagram``: the block diagrams, as Graphviz source and SVG, in ``diagrams/``.

The whole teleoperation Diagram (the paper's Fig. 2) and each of its blocks, and the analysis
Diagram (operator force, hand command offset and pelvis push as inputs; passivity controller on).
Graphviz node names carry Drake's run-time system ids; :func:`normalized_graphviz`
renames them in order of appearance so that the committed files compare equal
to what the code builds (a test checks this).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

from teleop_drake.builders.scenario import load_scenario
from teleop_drake.common.errors import UserError
from teleop_drake.common.files import prepare_output_dir
from teleop_drake.robot.model import REPO_ROOT

DIAGRAM_DIR = REPO_ROOT / "diagrams"
#: The blocks drawn one by one (names in the Diagram).
BLOCKS = (
    "operator",
    "hug_master",
    "haptic_feedback",
    "null_space_integrator",
    "robot_kinematics",
    "support_polygon",
    "compliance_balancer",
    "passivity_observer",
    "plant",
)
#: The blocks only the analysis Diagram has (scenario ``analysis`` with the passivity controller on).
ANALYSIS_BLOCKS = ("passivity_controller", "hand_command_offset", "pelvis_push")

_ID_PATTERN = re.compile(r"(?<![A-Za-z0-9])(_|s|cluster|clusters)(\d+)(?=[a-z]|\b)")


def normalized_graphviz(text: str) -> str:
    """Graphviz text with Drake's system ids renumbered 0, 1, ... in order of first appearance,
    and the edges sorted."""
    mapping: dict[str, str] = {}

    def rename(match: re.Match) -> str:
        number = match.group(2)
        if number not in mapping:
            mapping[number] = str(len(mapping))
        return f"{match.group(1)}{mapping[number]}"

    lines = _ID_PATTERN.sub(rename, text).splitlines()
    # Drake lists edges in an order that changes from build to build: sort them in place.
    edge_rows = [i for i, line in enumerate(lines) if " -> " in line]
    for i, line in zip(edge_rows, sorted(lines[i] for i in edge_rows), strict=True):
        lines[i] = line
    return "\n".join(lines) + "\n"


def build_graphviz() -> dict[str, str]:
    """{file stem: normalized Graphviz text} for the whole Diagram and each block."""
    from teleop_drake.builders.teleop import build_teleop_diagram

    diagram, _ = build_teleop_diagram(load_scenario("experiment3"))  # the experiments' loop
    out = {"teleop_diagram": normalized_graphviz(diagram.GetGraphvizString(max_depth=1))}
    for name in BLOCKS:
        system = diagram.GetSubsystemByName(name)
        out[f"block_{name}"] = normalized_graphviz(system.GetGraphvizString(max_depth=1))
    analysis = load_scenario("analysis")
    analysis.teleop.passivity.controller_enabled = True
    diagram, _ = build_teleop_diagram(analysis, analysis_ports=True)
    out["analysis_diagram"] = normalized_graphviz(diagram.GetGraphvizString(max_depth=1))
    for name in ANALYSIS_BLOCKS:
        system = diagram.GetSubsystemByName(name)
        out[f"block_{name}"] = normalized_graphviz(system.GetGraphvizString(max_depth=1))
    return out


def export_diagrams(out_dir: Path | str = DIAGRAM_DIR, *, svg: bool = True) -> list[Path]:
    """Writes <stem>.dot (and <stem>.svg with Graphviz's dot) for every diagram; returns the paths."""
    out_dir = prepare_output_dir(out_dir)
    dot = shutil.which("dot")
    if svg and dot is None:
        raise UserError("Graphviz's dot is not installed (Debian: apt-get install graphviz); use --no-svg")
    written = []
    for stem, text in build_graphviz().items():
        source = out_dir / f"{stem}.dot"
        source.write_text(text)
        written.append(source)
        if svg:
            target = out_dir / f"{stem}.svg"
            subprocess.run([dot, "-Tsvg", str(source), "-o", str(target)], check=True)
            written.append(target)
    return written
