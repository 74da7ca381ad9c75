"""Shared fixtures: simulations that several tests inspect are run once per session."""

from __future__ import annotations

import gc
import os
import threading

# As the command line does (teleop_drake/apps/cli.py): no OpenBLAS threads contending with the loops.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from teleop_drake.blocks.contact_force_monitor import contact_force_on_robot_W
from teleop_drake.builders.plant import build_standing_diagram


def pytest_addoption(parser):
    parser.addoption(
        "--collect-on-another-thread",
        action="store_true",
        help=(
            "after each test, run a full garbage collection on a new thread: every cycle the test "
            "left is then freed off the main thread, as a Dask or Jupyter thread may free it (a "
            "Drake object that must die on its own thread, a Meshcat, aborts the worker)"
        ),
    )


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    yield
    if item.config.getoption("--collect-on-another-thread"):
        collector = threading.Thread(target=gc.collect, name="collect-on-another-thread")
        collector.start()
        collector.join()


@pytest.fixture(scope="session")
def standing_5s():
    """The robot under the stand-in controller after 5 s, with pelvis samples every 10 ms."""
    setup = build_standing_diagram()
    simulator = Simulator(setup.diagram)
    root = simulator.get_mutable_context()
    plant = setup.plant
    plant_context = plant.GetMyContextFromRoot(root)
    pelvis = plant.GetBodyByName("pelvis")
    p_WP0 = plant.EvalBodyPoseInWorld(plant_context, pelvis).translation().copy()
    heights, states = [], []
    for t in np.arange(0.01, 5.0 + 1e-9, 0.01):
        simulator.AdvanceTo(t)
        heights.append(plant.EvalBodyPoseInWorld(plant_context, pelvis).translation().copy())
        states.append(plant.GetPositionsAndVelocities(plant_context).copy())
    f_W = contact_force_on_robot_W(plant, plant.get_contact_results_output_port().Eval(plant_context))
    return {
        "setup": setup,
        "p_WP0": p_WP0,
        "p_WP": np.array(heights),
        "states": np.array(states),
        "f_W": f_W,
        "weight_N": plant.CalcTotalMass(plant_context) * 9.81,
    }


@pytest.fixture(scope="session")
def loopback_dask_scheduler():
    """A Dask scheduler and two worker processes on 127.0.0.1, shared by the sweep and robustness
    tests and stopped after the session. A task whose worker dies is not retried, as on the
    sweep's own local cluster (LOCAL_CLUSTER_CONFIG)."""
    import dask
    from distributed import LocalCluster

    from teleop_drake.analysis.sweep import LOCAL_CLUSTER_CONFIG

    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        cluster = LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
        )
    assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
    yield cluster.scheduler_address
    cluster.close()
