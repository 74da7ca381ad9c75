"""The command line (teleop_drake.cli): bad input is one line and exit 2; the README's main command runs."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys

import pytest

from teleop_drake.cli import main
from teleop_drake.model import REPO_ROOT


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "teleop_drake", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO_ROOT,
    )


def _assert_one_line_error(result: subprocess.CompletedProcess, *needles: str) -> None:
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def test_help_lists_subcommands():
    """--help exits 0 and names the run and bench subcommands."""
    result = _run_cli("--help")
    assert result.returncode == 0
    assert "run" in result.stdout and "bench" in result.stdout


@pytest.mark.parametrize("value", ["-1", "abc", "0", "nan"])
def test_bad_duration(value):
    """A negative, zero, NaN or non-numeric duration is a one-line error naming --duration and the value."""
    _assert_one_line_error(_run_cli("run", "--no-meshcat", "--duration", value), "--duration", value)


def test_unwritable_output_folder(tmp_path):
    """An output folder that cannot be created is a one-line error naming it."""
    blocker = tmp_path / "file"
    blocker.write_text("")
    target = blocker / "out"
    _assert_one_line_error(
        _run_cli("run", "--no-meshcat", "--duration", "0.01", "--output", str(target)), str(target)
    )


def test_missing_model_file(tmp_path):
    """A missing model file is a one-line error naming it."""
    path = tmp_path / "missing.urdf"
    _assert_one_line_error(
        _run_cli(
            "run", "--no-meshcat", "--duration", "0.01", "--output", str(tmp_path / "o"), "--model", str(path)
        ),
        str(path),
    )


def test_malformed_model_file(tmp_path):
    """A model file that is not valid URDF is a one-line error naming it."""
    path = tmp_path / "broken.urdf"
    path.write_text("<robot name='x'><link name='a'></robot")
    _assert_one_line_error(
        _run_cli(
            "run", "--no-meshcat", "--duration", "0.01", "--output", str(tmp_path / "o"), "--model", str(path)
        ),
        str(path),
    )


def test_unknown_joint_in_keyframe_file(tmp_path):
    """A keyframe naming an unknown joint is a one-line error naming the joint."""
    path = tmp_path / "kf.yaml"
    path.write_text("joint_positions_rad:\n  l_elbw: -1.0\n")
    _assert_one_line_error(
        _run_cli(
            "run",
            "--no-meshcat",
            "--duration",
            "0.01",
            "--output",
            str(tmp_path / "o"),
            "--keyframe",
            str(path),
        ),
        "l_elbw",
    )


def test_malformed_keyframe_file(tmp_path):
    """A keyframe file that is not YAML of the right shape is a one-line error naming the file."""
    path = tmp_path / "kf.yaml"
    path.write_text("pelvis_position_m: oops\n")
    _assert_one_line_error(
        _run_cli(
            "run",
            "--no-meshcat",
            "--duration",
            "0.01",
            "--output",
            str(tmp_path / "o"),
            "--keyframe",
            str(path),
        ),
        str(path),
    )


def test_main_returns_2_on_user_error(tmp_path, capsys):
    """main() itself turns a UserError into exit code 2 and one line on stderr."""
    code = main(["run", "--no-meshcat", "--duration", "0.01", "--keyframe", str(tmp_path / "none.yaml")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none.yaml" in err[0]


def _readme_commands() -> list[str]:
    text = (REPO_ROOT / "README.md").read_text()
    block = re.search(r"```(?:sh|bash)?\n(.*?)```", text, re.S)
    assert block, "README has no code block"
    return [line.strip() for line in block.group(1).splitlines() if line.strip() and not line.startswith("#")]


def test_readme_starts_with_the_two_commands():
    """The README's first code block holds the two commands: the main job and the tests."""
    commands = _readme_commands()
    assert commands[:2] == ["make run", "make test"]


def test_readme_main_command_runs(tmp_path):
    """The README's main command, shortened, runs in a subprocess and writes its output folder."""
    main_command = _readme_commands()[0]
    out = tmp_path / "main"
    args = f"--duration 0.3 --realtime 0 --output {out}"
    result = subprocess.run(
        [*shlex.split(main_command), f"RUN_ARGS={args}"],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Meshcat: http://" in result.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ending"] == "finished"
    assert (out / "recording.html").is_file()
