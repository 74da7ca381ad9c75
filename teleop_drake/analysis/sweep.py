"""Sweeps: a grid of scenario variants, run on Dask distributed.

    teleop-drake sweep SCENARIO --vary FIELD=V1;V2;... [--vary ...] [--duration S] --output DIR
                       [--scheduler tcp://HOST:PORT | --workers N]

A variant is the scenario with some of its fields set: ``FIELD`` is a dotted path into the
scenario's YAML form, list indices allowed (``pushes.0.force_N``, ``teleop.human.
reach_speed_m_s``); each value is YAML (``1e1``, ``[100, 0, 0]``, ``true``). The grid is every
combination of the ``--vary`` values, in order, the last ``--vary`` changing fastest.

The variants run on a Dask cluster: the scheduler given, or a local cluster of N worker
processes (one thread each) on 127.0.0.1. Each variant writes its run (log, summary, figures)
under ``DIR/variants/NNNN/``; ``DIR/results.csv`` has one row per variant: its number, the
values varied (as YAML), ``status`` (``ok``, ``error``: the variant raised, ``worker_died``:
the worker running it died), ``error``, and its summary figures (SUMMARY_COLUMNS). A row is
printed as each result arrives; a failed variant does not stop the others.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import itertools
import math
import os
import re
import sys
import time
import traceback
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import yaml

from teleop_drake.common.errors import UserError

#: The summary figures a row carries (teleop_drake.simulation.run's summary.json; blank where a
#: run has none, such as the reach of a run without teleoperation).
SUMMARY_COLUMNS = (
    "ending",
    "balanced",
    "fell",
    "lost_balance",
    "contact_lost",
    "operator_faults",
    "max_reach_right_m",
    "max_reach_left_m",
    "min_edge_distance_m",
    "peak_cue_force_N",
    "alpha_max",
    "min_foot_normal_force_N",
    "simulated_s",
    "real_time_factor",
)
ROW_COLUMNS = ("variant", "status", "error", *SUMMARY_COLUMNS, "output_dir")


class _Yaml12Loader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2's floats: ``1e1`` and ``5e-1`` are numbers (YAML 1.1,
    PyYAML's default, reads them as strings)."""


_Yaml12Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+][0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def parse_value(text: str) -> object:
    """One ``--vary`` value: YAML, with 1.2's numbers (``1e1`` is 10.0)."""
    try:
        return yaml.load(text, Loader=_Yaml12Loader)
    except yaml.YAMLError as e:
        raise UserError(f"not a YAML value: {text!r} ({str(e).splitlines()[0]})") from None


def value_text(value: object) -> str:
    """A value as one line of YAML flow text (how results.csv shows what was varied)."""
    return yaml.safe_dump(value, default_flow_style=True, width=10_000).strip().removesuffix("...").strip()


@dataclass(frozen=True)
class Vary:
    """One swept field: its dotted path in the scenario and the values it takes."""

    field: str
    values: tuple


def parse_vary(text: str) -> Vary:
    """``FIELD=V1;V2;...`` as a Vary (values as YAML)."""
    field, sep, rest = text.partition("=")
    field = field.strip()
    if not sep or not field:
        raise UserError(f"--vary {text!r}: must be FIELD=V1;V2;... (for example duration_s=1;2)")
    if not re.fullmatch(r"[A-Za-z_]\w*(\.(\w+))*", field):
        raise UserError(f"--vary {text!r}: field {field!r} is not a dotted path such as pushes.0.force_N")
    parts = [p for p in rest.split(";") if p.strip()]
    if not parts:
        raise UserError(f"--vary {field}: no values (give V1;V2;...)")
    try:
        values = tuple(parse_value(p.strip()) for p in parts)
    except UserError as e:
        raise UserError(f"--vary {field}: {e}") from None
    return Vary(field, values)


def variant_grid(varies: Sequence[Vary]) -> list[dict[str, object]]:
    """Every combination of the values, in order (the last Vary changing fastest)."""
    fields = [v.field for v in varies]
    if len(set(fields)) != len(fields):
        raise UserError(f"--vary: a field is given twice ({', '.join(fields)})")
    return [dict(zip(fields, combo, strict=True)) for combo in itertools.product(*(v.values for v in varies))]


def set_field(data: dict, dotted: str, value: object) -> None:
    """Sets ``dotted`` (keys and list indices) in the scenario's plain-data form, in place.
    Raises UserError naming the field when a key is unknown or an index out of range."""
    keys = dotted.split(".")
    node: object = data
    for depth, key in enumerate(keys):
        here = ".".join(keys[: depth + 1])
        last = depth == len(keys) - 1
        if isinstance(node, list):
            if not key.isdigit():
                raise UserError(f"{here}: {'.'.join(keys[:depth])} is a list; give an index, not {key!r}")
            index = int(key)
            if index >= len(node):
                raise UserError(
                    f"{here}: index {index} out of range ({'.'.join(keys[:depth])} has {len(node)} entries)"
                )
            if last:
                node[index] = value
            else:
                node = node[index]
        elif isinstance(node, dict):
            if key not in node:
                known = ", ".join(sorted(str(k) for k in node))
                raise UserError(f"{here}: no such field (the fields here are {known})")
            if last:
                node[key] = value
            else:
                node = node[key]
        else:
            raise UserError(f"{here}: {'.'.join(keys[:depth])} is a value, not a list or mapping")


def scenario_variant(base, assignments: dict[str, object], duration_s: float | None = None):
    """The scenario ``base`` with ``assignments`` (dotted field -> value) set, read back through
    the scenario schema and checked as a file would be (a bad value raises UserError naming the
    field)."""
    from pydrake.common.yaml import yaml_load_typed

    from teleop_drake.builders.scenario import Scenario, check_scenario, scenario_to_dict

    data = scenario_to_dict(base)
    for field, value in assignments.items():
        set_field(data, field, value)
    if duration_s is not None:
        data["duration_s"] = float(duration_s)
    where = ", ".join(f"{k}={value_text(v)}" for k, v in assignments.items()) or "the base scenario"
    try:
        scenario = yaml_load_typed(schema=Scenario, data=yaml.safe_dump(data), defaults=Scenario())
    except Exception as e:
        raise UserError(f"variant {where}: {str(e).splitlines()[0]}") from None
    check_scenario(scenario, source=f"variant {where}")
    return scenario


def _error_text(e: BaseException) -> str:
    """An exception as one line: its type and its message's first line."""
    text = str(e).strip()
    return f"{type(e).__name__}: {text.splitlines()[0]}" if text else type(e).__name__


def summary_row(summary: dict) -> dict[str, object]:
    """The SUMMARY_COLUMNS of a run's summary (None where it has none)."""
    return {name: summary.get(name) for name in SUMMARY_COLUMNS}


def run_variant(
    base_yaml: str, assignments: dict[str, object], duration_s: float | None, output_dir: str
) -> dict[str, object]:
    """Runs one variant (on a worker): the scenario in ``base_yaml`` (its YAML form) with
    ``assignments`` set. Returns its row: status ``ok`` with the summary figures, or ``error``
    with the exception's type and the first line of its message (its traceback in
    ``output_dir/error.txt``). Nothing is printed."""
    started = time.perf_counter()
    row: dict[str, object] = {"status": "ok", "error": "", "output_dir": output_dir}
    try:
        from pydrake.common.yaml import yaml_load_typed

        from teleop_drake.builders.scenario import Scenario
        from teleop_drake.simulation.run import RunOptions, run_scenario

        base = yaml_load_typed(schema=Scenario, data=base_yaml, defaults=Scenario())
        scenario = scenario_variant(base, assignments, duration_s)
        options = RunOptions(output_dir=output_dir, realtime_rate=0.0, meshcat=False, progress=False)
        with contextlib.redirect_stdout(io.StringIO()):
            summary = run_scenario(scenario, options, echo=False).summary
        row.update(summary_row(summary))
    except Exception as e:  # a variant's failure is its row's, not the sweep's
        row.update(status="error", error=_error_text(e))
        with contextlib.suppress(OSError):
            Path(output_dir).mkdir(parents=True, exist_ok=True)
            (Path(output_dir) / "error.txt").write_text(traceback.format_exc())
    row["wall_s"] = time.perf_counter() - started
    return row


#: The local cluster's scheduler settings: a variant that kills its worker is not tried again on
#: another (allowed-failures 0: it would kill that one too).
LOCAL_CLUSTER_CONFIG = {"distributed.scheduler.allowed-failures": 0}


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int = 2) -> Iterator[object]:
    """A Dask client: on the scheduler at ``scheduler`` (tcp://HOST:PORT), or on a local cluster
    of ``workers`` processes (one thread each) on 127.0.0.1, closed on exit. On the local
    cluster (LOCAL_CLUSTER_CONFIG) a task whose worker dies is not retried: its row says
    worker_died. (A scheduler given keeps its own settings: Dask's default tries such a task
    on three more workers.) Workers start with OPENBLAS_NUM_THREADS=1, as the command line
    does."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as e:
            raise UserError(f"--scheduler {scheduler}: cannot reach it ({e})") from None
        try:
            try:
                client.wait_for_workers(1, timeout=60)
            except TimeoutError:
                raise UserError(f"--scheduler {scheduler}: no worker joined it within 60 s") from None
            yield client
        finally:
            client.close()
        return
    if workers < 1:
        raise UserError(f"--workers must be at least 1, got {workers}")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import logging

    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            silence_logs=logging.ERROR,
        )
    with cluster, Client(cluster) as client:
        yield client


def run_variants(
    client,
    base,
    variants: Sequence[dict[str, object]],
    *,
    output_dir: Path,
    duration_s: float | None = None,
    first_index: int = 0,
    on_result: Callable[[dict[str, object], int, int], None] | None = None,
    runner: Callable = run_variant,
) -> list[dict[str, object]]:
    """Runs ``variants`` of scenario ``base`` on ``client``'s cluster; returns their rows in the
    variants' order. Row ``variant`` numbers start at ``first_index``; each variant writes to
    ``output_dir/variants/NNNN``. ``on_result(row, done, total)`` is called as each arrives.

    Only as many variants are submitted as the cluster has threads; the next goes when one
    returns. So a worker that dies takes its own variant with it and, at most, one that the
    scheduler had just given it to run next."""
    from distributed import KilledWorker, as_completed
    from pydrake.common.yaml import yaml_dump_typed

    base_yaml = yaml_dump_typed(base)

    # As many variants in flight as the cluster has threads, the rest held here: a worker then
    # holds only the variant it runs, and its death costs no other.
    def slots() -> int:  # the cluster's threads now (workers may join or leave)
        return max(1, sum(client.nthreads().values()))

    output_dir = Path(output_dir).resolve()  # workers elsewhere write where the client means
    pending = list(enumerate(variants))
    futures: dict = {}
    stream = as_completed()

    def submit_next() -> None:
        k, assignments = pending.pop(0)
        index = first_index + k
        out = str(Path(output_dir) / "variants" / f"{index:04d}")
        key = f"variant-{index}-{uuid.uuid4().hex[:8]}"
        future = client.submit(runner, base_yaml, assignments, duration_s, out, key=key, pure=False)
        futures[future] = (index, assignments, out)
        stream.add(future)

    in_flight = 0
    while pending and in_flight < slots():
        submit_next()
        in_flight += 1
    rows: dict[int, dict[str, object]] = {}
    for done, future in enumerate(stream, start=1):
        index, assignments, out = futures[future]
        try:
            row = dict(future.result())
        except Exception as e:
            status = "worker_died" if isinstance(e, KilledWorker) else "error"
            row = {"status": status, "error": _error_text(e), "output_dir": out}
        row = {"variant": index, **{f: value_text(v) for f, v in assignments.items()}, **row}
        rows[index] = row
        future.release()
        in_flight -= 1
        while pending and in_flight < slots():
            submit_next()
            in_flight += 1
        if on_result is not None:
            on_result(row, done, len(variants))
    return [rows[first_index + k] for k in range(len(variants))]


def write_results_csv(rows: Sequence[dict[str, object]], fields: Sequence[str], path: Path) -> Path:
    """One row per variant: ``variant``, the varied ``fields``, then ROW_COLUMNS' rest; floats
    written with repr (exact)."""
    columns = ["variant", *fields, *[c for c in ROW_COLUMNS if c != "variant"], "wall_s"]
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, columns, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({c: _cell(row.get(c)) for c in columns})
    return path


def _cell(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    return str(value)


def read_results_csv(path: Path) -> list[dict[str, str]]:
    """results.csv's rows, as text."""
    with Path(path).open(newline="") as f:
        return list(csv.DictReader(f))


def print_row(row: dict[str, object], done: int, total: int, *, stream=None) -> None:
    """One line per arrived result: ``[done/total] variant N field=value ...: outcome``."""
    stream = stream or sys.stdout
    varied = " ".join(
        f"{k}={v}" for k, v in row.items() if k not in ROW_COLUMNS and k not in ("traceback", "wall_s")
    )
    if row.get("status") == "ok":
        outcome = f"{row.get('ending')}, {'balanced' if row.get('balanced') else 'not balanced'}"
    else:
        outcome = f"{row.get('status')}: {row.get('error')}"
    print(f"[{done}/{total}] variant {row['variant']} {varied}: {outcome}", file=stream, flush=True)


def run_sweep(
    scenario_name: str,
    varies: Sequence[Vary],
    *,
    output_dir: str | Path,
    duration_s: float | None = None,
    scheduler: str | None = None,
    workers: int = 2,
    echo: bool = True,
    runner: Callable = run_variant,
) -> list[dict[str, object]]:
    """``teleop-drake sweep``: runs the grid and writes ``output_dir/results.csv``; returns the
    rows. The fields are checked before anything runs (a field the scenario lacks is a
    UserError); a value is checked where its variant runs (one the schema or the scenario's
    checks refuse is that variant's error row, naming the field)."""
    from teleop_drake.builders.scenario import load_scenario, scenario_to_dict

    base = load_scenario(scenario_name)
    if duration_s is not None:
        base = dataclasses.replace(base, duration_s=float(duration_s))
    variants = variant_grid(varies)
    for vary in varies:  # raises for a field the scenario lacks (each on its own copy)
        set_field(scenario_to_dict(base), vary.field, None)
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    if echo:
        print(f"sweep: {len(variants)} variants of {scenario_name}", flush=True)
    with dask_client(scheduler, workers) as client:
        rows = run_variants(
            client,
            base,
            variants,
            output_dir=output_dir,
            on_result=print_row if echo else None,
            runner=runner,
        )
    path = write_results_csv(rows, [v.field for v in varies], output_dir / "results.csv")
    if echo:
        failed = sum(r["status"] != "ok" for r in rows)
        print(f"wrote {path} ({len(rows)} rows, {failed} failed)", flush=True)
    return rows
