"""Meshcat's lifetime: a Meshcat is destroyed on the thread that made it, never by a garbage
collection on another thread (teleop_drake.common.meshcat_lifetime)."""

from __future__ import annotations

import gc
import subprocess
import sys
import textwrap
import threading
import weakref

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.math import RigidTransform

from teleop_drake.blocks.balance_visualizer import BalanceVisualizer
from teleop_drake.blocks.operator import MeshcatOperator
from teleop_drake.blocks.teleop_visualizer import TeleopVisualizer
from teleop_drake.common.meshcat_lifetime import (
    held_meshcats,
    hold_meshcat,
    is_meshcat_held,
    new_meshcat,
    release_unused_meshcats,
)
from teleop_drake.maths.human_arm import MeshcatOperatorConfig

# A Meshcat left in a reference cycle, then a full collection run on a second thread, as a Dask
# client's event loop or Jupyter's IOPub thread does when a collection falls due there. The
# Meshcat listens on a port the system gave out as free (not Meshcat's 7000 upward, where another
# test process may be listening); the script prints whether the port is still taken after the
# collection and after the release on the main thread.
_CYCLE_COLLECTED_ON_ANOTHER_THREAD = """
import gc, socket, threading
from pydrake.geometry import Meshcat, MeshcatParams
from teleop_drake.common.meshcat_lifetime import new_meshcat, release_unused_meshcats

def port_taken(port):
    probe = socket.socket()
    try:
        probe.bind(("127.0.0.1", port))
        return False
    except OSError:
        return True
    finally:
        probe.close()

probe = socket.socket()
probe.bind(("127.0.0.1", 0))
port = probe.getsockname()[1]
probe.close()

class Holder:
    pass

gc.disable()  # the collection runs on the thread below, not here
holder = Holder()
holder.cycle = holder
holder.meshcat = {make}(MeshcatParams(port=port))
del holder
thread = threading.Thread(target=gc.collect)
thread.start()
thread.join()
print("survived", flush=True)
print("taken_after_collection", port_taken(port), flush=True)
print("released", release_unused_meshcats(), flush=True)
print("taken_after_release", port_taken(port), flush=True)
"""


def _run_script(source: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(source)], capture_output=True, text=True, timeout=120
    )


def test_an_unheld_meshcat_collected_on_another_thread_aborts_the_process():
    """The hazard itself, as Drake 1.58 has it: a plain Meshcat in a cycle, collected on another
    thread, fails the destructor's thread check and aborts the process. (Should Drake lift the
    check, this test says so, and the hold is no longer needed.)"""
    result = _run_script(_CYCLE_COLLECTED_ON_ANOTHER_THREAD.format(make="Meshcat"))
    assert result.returncode != 0
    assert "survived" not in result.stdout
    assert "IsThread(main_thread_id_)" in result.stderr


def test_a_held_meshcat_collected_on_another_thread_survives_and_is_freed_on_its_own():
    """A Meshcat from new_meshcat in the same cycle outlives the collection on the other thread
    (its port stays taken); the release on the thread that made it then destroys it: its port is
    free again."""
    result = _run_script(_CYCLE_COLLECTED_ON_ANOTHER_THREAD.format(make="new_meshcat"))
    assert result.returncode == 0, result.stderr[-2000:]
    lines = dict(line.split(" ", 1) for line in result.stdout.splitlines() if " " in line)
    assert "survived" in result.stdout
    assert lines["taken_after_collection"] == "True"
    assert lines["released"] == "1"
    assert lines["taken_after_release"] == "False"


def test_a_meshcat_still_referred_to_is_not_released():
    """While anything else refers to a held Meshcat, a release keeps it; once nothing does, the
    release on its own thread destroys it; and a Meshcat is held once however often it is
    given."""
    meshcat = new_meshcat()
    alive = weakref.ref(meshcat)
    assert hold_meshcat(meshcat) is meshcat
    assert is_meshcat_held(meshcat)
    release_unused_meshcats(collect=True)
    assert is_meshcat_held(meshcat) and alive() is meshcat
    del meshcat
    assert alive() is not None  # the hold keeps it
    assert release_unused_meshcats() >= 1
    assert alive() is None


def test_another_thread_releases_none_of_this_threads_meshcats():
    """A release on a thread that made none of the held Meshcats drops none of them, even one
    that nothing refers to: only its own thread may destroy it."""
    meshcat = new_meshcat()
    alive = weakref.ref(meshcat)
    del meshcat
    # Collected here, not on the thread below: a collection there would free, on the wrong
    # thread, whatever cycles earlier tests in this process left (the hazard itself).
    gc.collect()
    released: list[int] = []
    thread = threading.Thread(target=lambda: released.append(release_unused_meshcats()))
    thread.start()
    thread.join()
    assert released == [0]
    assert alive() is not None and is_meshcat_held(alive())
    assert release_unused_meshcats() >= 1
    assert alive() is None


def test_the_blocks_hold_the_meshcat_they_are_given():
    """BalanceVisualizer, TeleopVisualizer and MeshcatOperator each hold a Meshcat made by hand
    (with Meshcat(), not new_meshcat), so a Diagram of them can be collected on any thread; a
    stand-in with Meshcat's methods is not held."""
    poses = {arm: RigidTransform(np.array([0.3, y, 1.0])) for arm, y in (("right", -0.2), ("left", 0.2))}
    makers = {
        "BalanceVisualizer": BalanceVisualizer,
        "TeleopVisualizer": TeleopVisualizer,
        "MeshcatOperator": lambda meshcat: MeshcatOperator(meshcat, poses, MeshcatOperatorConfig()),
    }
    for name, make in makers.items():
        meshcat = Meshcat(MeshcatParams())
        assert not is_meshcat_held(meshcat), name
        for _ in range(2):
            block = make(meshcat)
            assert is_meshcat_held(meshcat), name
            if name == "MeshcatOperator":
                block.delete_controls()  # its sliders, so that a second one can add them
        assert sum(held is meshcat for held in held_meshcats()) == 1, name

    class StandIn:
        def __getattr__(self, name):
            return getattr(meshcat, name)

    stand_in = StandIn()
    assert hold_meshcat(stand_in) is stand_in
    assert not any(held is stand_in for held in held_meshcats())


def test_the_standing_builder_holds_the_meshcat_of_its_drake_visualizer():
    """build_standing_diagram gives its Meshcat to Drake's MeshcatVisualizer only; its Diagram
    (with the Python stand-in controller in it) is in a cycle, so the builder holds the Meshcat
    too."""
    from teleop_drake.builders.plant import build_standing_diagram

    meshcat = Meshcat(MeshcatParams())
    setup = build_standing_diagram(meshcat=meshcat)
    assert setup.visualizer is not None
    assert is_meshcat_held(meshcat)


def test_a_meshcat_made_on_another_thread_does_not_abort_the_exit():
    """A Meshcat made (and held) on a thread that has ended cannot be destroyed anywhere: at the
    interpreter's exit it is left alone, and the process exits normally instead of aborting in
    the destructor's thread check."""
    result = _run_script(
        """
        import threading
        from teleop_drake.common.meshcat_lifetime import new_meshcat

        kept = []

        def make():
            meshcat = new_meshcat()
            kept.append((meshcat, meshcat.port()))  # a Meshcat answers its own thread only

        thread = threading.Thread(target=make)
        thread.start()
        thread.join()
        print("made", kept[0][1], flush=True)
        """
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "made" in result.stdout
