"""The command line (teleop_drake.apps.cli): bad input is one line and exit 2; the README's main command runs."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys

import pytest

from teleop_drake.apps.cli import main
from teleop_drake.robot.model import REPO_ROOT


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


# ---------------------------------------------------------------------------
# teleop-drake analyze


@pytest.mark.parametrize(
    "args, needles",
    [
        (["frequency", "--frequency-range", "0.1,600"], ["Nyquist", "600"]),
        (["frequency", "--frequency-range", "5,1"], ["empty range"]),
        (["frequency", "--operating-points", "sitting"], ["operating_points", "sitting"]),
        (["frequency", "--sweep", "knee=1,2"], ["unknown path", "knee"]),
        (["frequency", "--sweep", "admittance=1,900"], ["Nyquist", "admittance"]),
        (["passivity", "--inputs", "sinus"], ["inputs", "sinus"]),
        (["passivity", "--duration", "0"], ["--duration", "0"]),
        (["robustness", "--push-tolerance-N", "0"], ["--push-tolerance-N", "0"]),
        (["robustness", "--directions-deg", "front"], ["--directions-deg", "front"]),
        (["robustness", "--push-scenario", "no_such"], ["no_such"]),
    ],
)
def test_analyze_bad_input_is_one_line(tmp_path, args, needles):
    """A frequency at or above Nyquist, an empty range, an unknown operating point, path or operator input,
    and a zero duration: a one-line error naming the field and the value, exit 2."""
    _assert_one_line_error(_run_cli("analyze", *args, "--output", str(tmp_path / "out")), *needles)


def test_analyze_frequency_writes_bode_plots_sweeps_and_summary(tmp_path):
    """`analyze frequency` at both operating points writes the Bode plots of the three paths, the MIMO
    singular values, the sweep figure, and frequency.json whose sweep agrees with the linear model; the
    reaching point has the hands further forward than standing."""
    out = tmp_path / "frequency"
    result = _run_cli(
        "analyze", "frequency", "--output", str(out), "--points", "30",
        "--sweep", "admittance=8", "--sweep", "hand_tracking=", "--sweep", "pelvis_push=", "--sweep-settle", "0.5",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "frequency.json").read_text())
    points = summary["operating_points"]
    assert set(points) == {"standing", "reaching"}
    assert points["reaching"]["hand_positions_W_m"][0] > points["standing"]["hand_positions_W_m"][0] + 0.08
    for name in ("standing", "reaching"):
        for path in ("admittance", "hand_tracking", "pelvis_push"):
            assert (out / f"bode_{name}_{path}.png").stat().st_size > 10000
        assert (out / f"singular_values_{name}_admittance.png").is_file()
    sweep = points["standing"]["paths"]["admittance"]["sweep"]
    assert len(sweep) == 1 and sweep[0]["within_tolerance"]
    assert (out / "sweep_standing_admittance_8Hz.png").is_file()


def test_analyze_passivity_writes_summary(tmp_path):
    """`analyze passivity` writes passivity.json with observer_min_energy_J and admittance_hermitian_min_eig
    (positive real for the corrected sign) and its two figures."""
    out = tmp_path / "passivity"
    result = _run_cli(
        "analyze",
        "passivity",
        "--output",
        str(out),
        "--duration",
        "0.3",
        "--inputs",
        "random",
        "--no-controller",
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "passivity.json").read_text())
    assert summary["observer_min_energy_J"] >= -1e-6
    assert summary["admittance_hermitian_min_eig"] >= 0
    assert (out / "observer_energy.png").is_file() and (out / "admittance_hermitian_min_eig.png").is_file()


def test_analyze_frequency_sweeps_at_standing_only_when_it_is_analysed():
    """By default the sweep runs at standing; asked for the reaching point alone, the options sweep
    nowhere (no error), and an explicit --sweep-at is kept."""
    from teleop_drake.apps.cli import frequency_options, make_parser

    def options(*args):
        return frequency_options(make_parser().parse_args(["analyze", "frequency", *args]))

    assert options().sweep_operating_points == ["standing"]
    assert options("--operating-points", "reaching").sweep_operating_points == []
    assert options("--sweep-at", "standing,reaching").sweep_operating_points == ["standing", "reaching"]


def test_run_exit_code_tells_a_fall(tmp_path):
    """``run fall`` (no controller) exits 3, the fall's code, and still writes its summary; a
    standing run exits 0."""
    from teleop_drake.simulation.run import EXIT_FELL

    common = ["--no-meshcat", "--realtime", "0", "--duration", "1.5"]
    assert main(["run", "fall", *common, "--output", str(tmp_path / "fall")]) == EXIT_FELL == 3
    assert json.loads((tmp_path / "fall" / "summary.json").read_text())["fell"] is True
    assert main(["run", "stand", *common, "--output", str(tmp_path / "stand")]) == 0


def test_exit_code_is_the_first_outcome_that_applies():
    """The exit code from a summary: a failed simulation over a fall over a lost balance over an
    operator fault; 0 for a balanced finish."""
    from teleop_drake.simulation import run

    base = {"ending": "finished", "fell": False, "lost_balance": False, "contact_lost": False}
    assert run.exit_code(base) == 0
    assert run.exit_code({**base, "contact_lost": True}) == run.EXIT_LOST_BALANCE
    assert run.exit_code({**base, "lost_balance": True, "fell": True}) == run.EXIT_FELL
    assert run.exit_code({**base, "ending": "operator_fault"}) == run.EXIT_OPERATOR_FAULT
    assert run.exit_code({**base, "ending": "non_finite_state", "fell": True}) == run.EXIT_SIMULATION_FAILED


def test_scenarios_lists_every_shipped_scenario_with_its_description(capsys):
    """``teleop-drake scenarios`` prints one line per file in scenarios/, its name then its
    one-line description, and no shipped scenario lacks a description."""
    from teleop_drake.builders.scenario import known_scenarios

    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    names = known_scenarios()
    assert [line.split()[0] for line in lines] == names
    assert all(len(line.split(maxsplit=1)) == 2 for line in lines)
