"""Meshcat's lifetime: a Meshcat is destroyed on the thread that made it, never by a garbage
collection on another thread (teleop_drake.common.meshcat_lifetime)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import threading

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.math import RigidTransform

from teleop_drake.blocks.balance_visualizer import BalanceVisualizer
from teleop_drake.blocks.operator import MeshcatOperator
from teleop_drake.blocks.teleop_visualizer import TeleopVisualizer
from teleop_drake.common.meshcat_lifetime import (
    held_meshcat_count,
    hold_meshcat,
    new_meshcat,
    release_unused_meshcats,
)
from teleop_drake.maths.human_arm import MeshcatOperatorConfig

# A Meshcat left in a reference cycle, then a full collection run on a second thread, as a Dask
# client's event loop or Jupyter's IOPub thread does when a collection falls due there. The
# script prints the port once it survived.
_CYCLE_COLLECTED_ON_ANOTHER_THREAD = """
import gc, sys, threading
from pydrake.geometry import Meshcat
from teleop_drake.common.meshcat_lifetime import new_meshcat, release_unused_meshcats

class Holder:
    pass

holder = Holder()
holder.cycle = holder
holder.meshcat = {make}
port = holder.meshcat.port()
del holder
gc.disable()  # the collection runs on the thread below, not here
thread = threading.Thread(target=gc.collect)
thread.start()
thread.join()
print("survived", flush=True)
print("released", release_unused_meshcats(), flush=True)
print("port", port, flush=True)
"""


def _run_script(source: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(source)], capture_output=True, text=True, timeout=120
    )


def test_an_unheld_meshcat_collected_on_another_thread_aborts_the_process():
    """The hazard itself, as Drake 1.58 has it: a plain Meshcat in a cycle, collected on another
    thread, fails the destructor's thread check and aborts the process. (Should Drake lift the
    check, this test says so, and the hold is no longer needed.)"""
    result = _run_script(_CYCLE_COLLECTED_ON_ANOTHER_THREAD.format(make="Meshcat()"))
    assert result.returncode != 0
    assert "survived" not in result.stdout
    assert "IsThread(main_thread_id_)" in result.stderr


def test_a_held_meshcat_collected_on_another_thread_survives_and_is_freed_on_its_own():
    """A Meshcat from new_meshcat in the same cycle outlives the collection on the other thread;
    the release on the thread that made it then destroys it: its port is free again, so a new
    Meshcat can listen on exactly that port."""
    source = _CYCLE_COLLECTED_ON_ANOTHER_THREAD.format(make="new_meshcat()") + textwrap.dedent(
        """
        from pydrake.geometry import MeshcatParams
        again = Meshcat(MeshcatParams(port=port))
        print("again", again.port(), flush=True)
        """
    )
    result = _run_script(source)
    assert result.returncode == 0, result.stderr[-2000:]
    lines = dict(line.split(" ", 1) for line in result.stdout.splitlines() if " " in line)
    assert "survived" in result.stdout
    assert lines["released"] == "1"
    assert lines["again"] == lines["port"]


def test_a_meshcat_still_referred_to_is_not_released():
    """While anything else refers to a held Meshcat, a release keeps it; once nothing does, the
    release on its own thread lets it go, and a Meshcat is held once however often it is given."""
    before = held_meshcat_count()
    meshcat = new_meshcat()
    assert hold_meshcat(meshcat) is meshcat
    assert held_meshcat_count() == before + 1
    assert release_unused_meshcats() == 0
    assert held_meshcat_count() == before + 1
    del meshcat
    assert release_unused_meshcats() >= 1
    assert held_meshcat_count() <= before


def test_another_thread_releases_none_of_this_threads_meshcats():
    """A release on a thread that made none of the held Meshcats drops none of them, even one
    that nothing refers to: only its own thread may destroy it."""
    meshcat = new_meshcat()
    count = held_meshcat_count()
    del meshcat
    released: list[int] = []
    thread = threading.Thread(target=lambda: released.append(release_unused_meshcats(collect=True)))
    thread.start()
    thread.join()
    assert released == [0]
    assert held_meshcat_count() == count
    assert release_unused_meshcats() >= 1


def test_the_blocks_hold_the_meshcat_they_are_given():
    """BalanceVisualizer, TeleopVisualizer and MeshcatOperator each hold a Meshcat made by hand
    (with Meshcat(), not new_meshcat), so a Diagram of them can be collected on any thread; a
    stand-in with Meshcat's methods is not held."""
    meshcat = Meshcat(MeshcatParams())
    before = held_meshcat_count()
    BalanceVisualizer(meshcat)
    assert held_meshcat_count() == before + 1
    TeleopVisualizer(meshcat)
    poses = {arm: RigidTransform(np.array([0.3, y, 1.0])) for arm, y in (("right", -0.2), ("left", 0.2))}
    operator = MeshcatOperator(meshcat, poses, MeshcatOperatorConfig())
    operator.delete_controls()
    assert held_meshcat_count() == before + 1

    class StandIn:
        def __getattr__(self, name):
            return getattr(meshcat, name)

    stand_in = StandIn()
    assert hold_meshcat(stand_in) is stand_in
    assert held_meshcat_count() == before + 1
