"""Meshcat's lifetime: each Meshcat is destroyed on the thread that made it, never by a garbage
collection in another thread.

Drake's ``Meshcat`` must be destroyed on the thread that constructed it: its destructor checks
this with ``DRAKE_DEMAND``, and a failed check aborts the whole process ("Fatal Python error:
Aborted"). From Python that thread is not ours to choose. A Meshcat held by a LeafSystem
written in Python (``BalanceVisualizer``, ``TeleopVisualizer``, ``MeshcatOperator``) lies in a
reference cycle with the Diagram, and Python's cycle collector frees such a cycle on whichever
thread happens to allocate when the collection falls due: a Dask client's event loop, Jupyter's
IOPub thread, a pytest-xdist worker's execnet thread. This is how the test suite's worker
aborted (in a Dask thread, twice, a few runs apart).

So every Meshcat this package makes or is given is also held here, with the thread that made
it. A collection elsewhere can then only drop a reference to it, never the last one. The last
one is dropped by :func:`release_unused_meshcats`, on the thread that made the Meshcat, once
nothing else refers to it: each new Meshcat made or held here calls it, and so does the
interpreter's exit (on the main thread).
"""

from __future__ import annotations

import atexit
import ctypes
import gc
import sys
import threading

from pydrake.geometry import Meshcat, MeshcatParams

# (the ident of the thread that made it, the Meshcat), oldest first.
_held: list[tuple[int, Meshcat]] = []
# Re-entrant: a collection while it is held may run a finaliser that holds a Meshcat.
_lock = threading.RLock()


def hold_meshcat(meshcat: Meshcat) -> Meshcat:
    """Holds ``meshcat`` (once, however often it is given) until nothing else refers to it and
    :func:`release_unused_meshcats` runs on the thread that calls this, which must be the thread
    that made ``meshcat``: Drake's Meshcat accepts no other, and cannot tell which it was, so a
    Meshcat made on one thread and first held on another is later destroyed on the wrong one.

    Returns ``meshcat``. Anything that is not a Drake Meshcat (a stand-in with its methods, as
    tests use) is returned as it is, not held."""
    if not isinstance(meshcat, Meshcat):
        return meshcat
    release_unused_meshcats()
    with _lock:
        if not is_meshcat_held(meshcat):
            _held.append((threading.get_ident(), meshcat))
    return meshcat


def new_meshcat(params: MeshcatParams | None = None) -> Meshcat:
    """A new Meshcat (``MeshcatParams`` as given, else Drake's defaults: the first free port from
    7000, on localhost), held as :func:`hold_meshcat` says: on this thread it is destroyed, and
    only here."""
    return hold_meshcat(Meshcat() if params is None else Meshcat(params))


def held_meshcats() -> list[Meshcat]:
    """The Meshcats held here now (made on any thread), oldest first."""
    with _lock:
        return [meshcat for _, meshcat in _held]


def is_meshcat_held(meshcat: Meshcat) -> bool:
    """Whether ``meshcat`` itself is held here."""
    with _lock:
        return any(held is meshcat for _, held in _held)


def release_unused_meshcats(*, collect: bool = False) -> int:
    """Drops the hold on each Meshcat made on this thread that nothing else refers to, so that
    it is destroyed here and now; with ``collect``, first runs a full garbage collection (here)
    so that cycles no longer in use let theirs go. Returns how many were released."""
    if collect:
        gc.collect()
    me = threading.get_ident()
    with _lock:
        candidates = [i for i, (thread, _) in enumerate(_held) if thread == me]
        released = []
        for i in reversed(candidates):
            # Referred to by the list's pair and getrefcount's argument only: nothing else holds
            # it (references from C++, a Drake system's shared_ptr, count here too).
            if sys.getrefcount(_held[i][1]) <= 2:
                released.append(_held.pop(i))
    count = len(released)
    # The last references go here, on this thread, outside the lock (the destructor joins
    # Meshcat's websocket thread).
    released.clear()
    return count


def _release_at_exit() -> None:
    """At the interpreter's exit (on the main thread): collects the cycles still pending, then
    releases every Meshcat made on this thread, used or not; what still refers to one is being
    torn down with the interpreter, on this thread. A Meshcat made on another thread cannot be
    destroyed here (nor, its thread gone, anywhere): it is leaked on purpose, one reference more
    that nothing drops, and the process's exit reclaims it."""
    release_unused_meshcats(collect=True)
    me = threading.get_ident()
    with _lock:
        mine = [pair for pair in _held if pair[0] == me]
        others = [pair for pair in _held if pair[0] != me]
        _held.clear()
    for _, meshcat in others:
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(meshcat))
    others.clear()
    mine.clear()


atexit.register(_release_at_exit)
