"""Tests for teleop_drake.analysis.sweep: the grid, the fields, and runs on a Dask cluster on
loopback (the tests start the scheduler and two workers on 127.0.0.1 and stop them)."""

from __future__ import annotations

import os
import sys

import cloudpickle
import pytest

from teleop_drake.analysis.sweep import (
    SUMMARY_COLUMNS,
    parse_value,
    parse_vary,
    read_results_csv,
    run_sweep,
    run_variant,
    scenario_variant,
    set_field,
    variant_grid,
)
from teleop_drake.apps.cli import main
from teleop_drake.builders.scenario import load_scenario, scenario_to_dict
from teleop_drake.common.errors import UserError
from teleop_drake.simulation.run import RunOptions, run_scenario

# Figures that depend on the machine's speed, not on the simulation.
WALL_CLOCK_COLUMNS = {"real_time_factor"}


def test_values_are_yaml_with_its_1_2_numbers():
    """1e1 and 5e-1 are numbers (YAML 1.1 would read strings); lists and booleans are YAML's."""
    assert parse_value("1e1") == 10.0 and isinstance(parse_value("1e1"), float)
    assert parse_value("5e-1") == 0.5
    assert parse_value("[100,0,0]") == [100, 0, 0]
    assert parse_value("true") is True
    assert parse_value("pelvis") == "pelvis"


def test_vary_parses_field_and_values():
    """FIELD=V1;V2 gives the field and its values in order; a list value keeps its commas."""
    vary = parse_vary("pushes.0.force_N=[100,0,0];[250,0,0]")
    assert vary.field == "pushes.0.force_N"
    assert vary.values == ([100, 0, 0], [250, 0, 0])


@pytest.mark.parametrize("text", ["pushes.0.force_N", "=1;2", "duration_s=", "duration s=1"])
def test_a_bad_vary_is_a_user_error_naming_it(text):
    """A --vary without a field, without values or with a field that is no dotted path is refused."""
    with pytest.raises(UserError, match="--vary"):
        parse_vary(text)


def test_grid_is_every_combination_the_last_fastest():
    """Two fields of 2 and 3 values give 6 variants, the last field changing fastest."""
    grid = variant_grid([parse_vary("a=1;2"), parse_vary("b=x;y;z")])
    assert grid == [{"a": a, "b": b} for a in (1, 2) for b in ("x", "y", "z")]
    with pytest.raises(UserError, match="twice"):
        variant_grid([parse_vary("a=1"), parse_vary("a=2")])


@pytest.mark.parametrize(
    "field, message",
    [
        ("pushes.3.force_N", "index 3 out of range"),
        ("teleop.nullspace.no_such_gain", "no such field"),
        ("pushes.first.force_N", "give an index"),
        ("duration_s.x", "is a value"),
    ],
)
def test_unknown_fields_name_themselves(field, message):
    """A field the scenario lacks, or a list index beyond it, is a UserError naming the field."""
    data = scenario_to_dict(load_scenario("push_forward"))
    with pytest.raises(UserError, match=message) as info:
        set_field(data, field, 1.0)
    assert str(info.value).startswith(field.rsplit(".", 1)[0]) or str(info.value).startswith(field)


def test_a_variant_sets_its_fields_and_nothing_else():
    """The variant differs from its base in exactly the fields set; a value the schema refuses
    is a UserError naming the variant."""
    base = load_scenario("push_forward")
    variant = scenario_variant(
        base, {"pushes.0.force_N": [250.0, 0.0, 0.0], "teleop.human.reach_speed_m_s": 0.05}
    )
    assert variant.pushes[0].force_N == [250.0, 0.0, 0.0]
    assert variant.teleop.human.reach_speed_m_s == 0.05
    a, b = scenario_to_dict(base), scenario_to_dict(variant)
    b["pushes"][0]["force_N"] = a["pushes"][0]["force_N"]
    b["teleop"]["human"]["reach_speed_m_s"] = a["teleop"]["human"]["reach_speed_m_s"]
    assert a == b
    with pytest.raises(UserError, match="duration_s"):
        scenario_variant(base, {"duration_s": -1.0})


def test_sweep_rows_equal_single_runs(loopback_dask_scheduler, tmp_path, capsys):
    """Each row of a sweep run on the loopback cluster equals a single run of that variant in
    this process, figure for figure (wall-clock figures aside); results.csv holds the rows, and
    a line is printed per result as it arrives."""
    rows = run_sweep(
        "push_forward",
        [parse_vary("pushes.0.force_N=[100,0,0];[250,0,0]")],
        output_dir=tmp_path / "sweep",
        duration_s=1.5,
        scheduler=loopback_dask_scheduler,
    )
    out = capsys.readouterr().out
    assert "[1/2]" in out and "[2/2]" in out
    base = load_scenario("push_forward")
    for row, force in zip(rows, ([100, 0, 0], [250, 0, 0]), strict=True):
        assert row["status"] == "ok", row
        scenario = scenario_variant(base, {"pushes.0.force_N": force}, duration_s=1.5)
        single = run_scenario(
            scenario,
            RunOptions(output_dir=str(tmp_path / f"single_{force[0]}"), realtime_rate=0.0, meshcat=False),
            echo=False,
        ).summary
        for column in set(SUMMARY_COLUMNS) - WALL_CLOCK_COLUMNS:
            assert row[column] == single.get(column), column
    csv_rows = read_results_csv(tmp_path / "sweep" / "results.csv")
    assert [r["pushes.0.force_N"] for r in csv_rows] == ["[100, 0, 0]", "[250, 0, 0]"]
    assert [float(r["min_foot_normal_force_N"]) for r in csv_rows] == [
        r["min_foot_normal_force_N"] for r in rows
    ]
    # The harder push leaves less weight on the lighter foot.
    assert rows[1]["min_foot_normal_force_N"] < rows[0]["min_foot_normal_force_N"]


def _dies_on_a_pelvis_push_of_666(base_yaml, assignments, duration_s, output_dir):
    """A runner whose worker process dies (no exception: the process exits) on one variant."""
    if assignments["pushes.0"]["force_N"] == [666, 0, 0]:
        os._exit(17)
    return run_variant(base_yaml, assignments, duration_s, output_dir)


def test_a_dead_worker_and_a_raising_variant_give_rows_and_the_sweep_goes_on(
    loopback_dask_scheduler, tmp_path
):
    """One variant kills its worker, one names a body the model lacks: their rows say
    worker_died and error (naming the body), and the other variant still runs and is balanced."""
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        rows = run_sweep(
            "push_forward",
            [
                parse_vary(
                    "pushes.0={body: pelvis, force_N: [666, 0, 0]};{body: pelvis, force_N: [100, 0, 0]};"
                    "{body: no_such_body, force_N: [100, 0, 0]}"
                )
            ],
            output_dir=tmp_path,
            duration_s=1.2,
            scheduler=loopback_dask_scheduler,
            runner=_dies_on_a_pelvis_push_of_666,
            echo=False,
        )
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    statuses = [r["status"] for r in rows]
    assert statuses[0] == "worker_died"
    assert statuses[1] == "ok" and rows[1]["balanced"] is True
    assert statuses[2] == "error" and "no_such_body" in rows[2]["error"]
    assert len(read_results_csv(tmp_path / "results.csv")) == 3


def test_command_on_its_own_local_cluster(tmp_path, capsys):
    """``teleop-drake sweep --workers 2`` starts its own cluster, writes results.csv and exits 1
    when a variant failed; a field the scenario lacks exits 2 before anything runs."""
    code = main(
        [
            "sweep",
            "push_forward",
            "--vary",
            "pushes.0.duration_s=0.1;-1",
            "--duration",
            "1.2",
            "--output",
            str(tmp_path),
            "--workers",
            "2",
        ]
    )
    rows = read_results_csv(tmp_path / "results.csv")
    assert code == 1
    assert [r["status"] for r in rows] == ["ok", "error"]
    assert "duration_s" in rows[1]["error"]
    code = main(["sweep", "push_forward", "--vary", "pushes.0.mass=1;2", "--output", str(tmp_path / "x")])
    assert code == 2
    assert "pushes.0.mass: no such field" in capsys.readouterr().err
    assert not (tmp_path / "x" / "results.csv").exists()


def _slower_for_lower_f_min(base_yaml, assignments, duration_s, output_dir):
    """A runner that makes the grid's first variant the last to finish: it starts only once the
    last one has finished (a marker file beside the variants' folders; at most 120 s), so the order
    does not hang on how long each worker takes to start (a fresh clone's workers compile the
    kernels first, and a fixed sleep was once not enough)."""
    import time
    from pathlib import Path

    marker = Path(output_dir).parent / "last_variant_done"
    f_min = assignments["balancer.f_min_N"]
    if f_min == 5:
        deadline = time.monotonic() + 120.0
        while not marker.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
    row = run_variant(base_yaml, assignments, duration_s, output_dir)
    if f_min == 15:
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.touch()
    return row


def test_rows_keep_the_grid_order_whatever_order_they_arrive(loopback_dask_scheduler, tmp_path, capsys):
    """Variants made to finish in reverse: they arrive out of the grid's order (as the progress
    lines show), yet the rows and results.csv are in the grid's order, numbered from 0."""
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        rows = run_sweep(
            "stand",
            [parse_vary("balancer.f_min_N=5;10;15")],
            output_dir=tmp_path,
            duration_s=0.2,
            scheduler=loopback_dask_scheduler,
            runner=_slower_for_lower_f_min,
        )
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    arrived = [int(line.split()[2]) for line in capsys.readouterr().out.splitlines() if line.startswith("[")]
    assert arrived != [0, 1, 2] and sorted(arrived) == [0, 1, 2]
    assert [r["variant"] for r in rows] == [0, 1, 2]
    assert [r["balancer.f_min_N"] for r in rows] == ["5", "10", "15"]
    assert [r["variant"] for r in read_results_csv(tmp_path / "results.csv")] == ["0", "1", "2"]
    assert all(r["status"] == "ok" for r in rows)


def test_a_failed_variant_leaves_its_traceback(tmp_path):
    """A variant that raises writes its traceback to its output folder's error.txt."""
    from pydrake.common.yaml import yaml_dump_typed

    out = tmp_path / "variant"
    row = run_variant(
        yaml_dump_typed(load_scenario("push_forward")), {"pushes.0.body": "no_such_body"}, 1.2, str(out)
    )
    assert row["status"] == "error"
    assert (
        "no_such_body" in (out / "error.txt").read_text() and "Traceback" in (out / "error.txt").read_text()
    )
