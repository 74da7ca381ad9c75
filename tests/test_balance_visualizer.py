"""Tests for the Meshcat balance visualizer (the scene is read back with tests/meshcat_scene.py)."""

from __future__ import annotations

import numpy as np
import pytest
from meshcat_scene import packed_transform, scene_messages, scene_property
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from teleop_drake.blocks.balance_visualizer import (
    COM_PROJECTION_Z,
    BalanceVisualizer,
    balance_colour,
    fan_triangulation,
)
from teleop_drake.common.meshcat_lifetime import new_meshcat

SQUARE_W = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]])


# --- fixtures -------------------------------------------------------------------


@pytest.fixture(scope="module")
def meshcat() -> Meshcat:
    """One Meshcat server for the whole module (it listens on localhost, port 7000 upward)."""
    return new_meshcat()


_prefix_counter = iter(range(1_000_000))


@pytest.fixture
def setup(meshcat):
    """A fresh visualizer under its own path prefix, with a context whose inputs are fixed."""
    prefix = f"balance_test_{next(_prefix_counter)}"
    system = BalanceVisualizer(meshcat, prefix=prefix)
    context = system.CreateDefaultContext()
    system.support_polygon_input.FixValue(context, SQUARE_W)
    system.com_position_input.FixValue(context, [0.02, -0.03, 0.9])
    system.alpha_input.FixValue(context, [0.0])
    yield system, context
    meshcat.Delete(f"/{prefix}")


# --- tests ----------------------------------------------------------------------


def test_ports_are_declared_by_name_with_sizes(meshcat):
    """The three input ports exist under their physical names, with sizes 3 and 1 for the vectors."""
    system = BalanceVisualizer(meshcat, prefix="balance_ports")
    assert system.num_input_ports() == 3
    assert system.GetInputPort("support_polygon_W") is not None
    assert system.GetInputPort("com_position_W").size() == 3
    assert system.GetInputPort("alpha").size() == 1
    assert system.support_polygon_input.get_index() == system.GetInputPort("support_polygon_W").get_index()
    with pytest.raises(ValueError):
        BalanceVisualizer(meshcat, publish_period_s=0.0)


def test_forced_publish_creates_all_paths(meshcat, setup):
    """After one ForcedPublish every marker path exists in Meshcat (and none existed before)."""
    system, context = setup
    paths = [system.outline_path, system.fill_path, system.com_path, system.projection_path, system.stem_path]
    assert not any(meshcat.HasPath(p) for p in paths)
    system.ForcedPublish(context)
    for p in paths:
        assert meshcat.HasPath(p), p


def test_com_marker_is_at_the_input_position(meshcat, setup):
    """The CoM sphere's transform is a pure translation equal to com_position_W."""
    system, context = setup
    system.ForcedPublish(context)
    X = packed_transform(meshcat, system.com_path)
    np.testing.assert_allclose(X[:3, 3], [0.02, -0.03, 0.9], atol=1e-12)
    np.testing.assert_allclose(X[:3, :3], np.eye(3), atol=1e-12)


def test_projection_is_on_the_ground_under_the_com(meshcat, setup):
    """The ground projection sits at (x, y) of the CoM and z = 0.003 m."""
    system, context = setup
    system.ForcedPublish(context)
    X = packed_transform(meshcat, system.projection_path)
    np.testing.assert_allclose(X[:3, 3], [0.02, -0.03, 0.003], atol=1e-12)
    assert COM_PROJECTION_Z == pytest.approx(0.003)


def test_moving_the_com_moves_the_markers(meshcat, setup):
    """A new com_position_W moves the sphere, the projection and the stem on the next publish."""
    system, context = setup
    system.ForcedPublish(context)
    system.com_position_input.FixValue(context, [-0.05, 0.07, 0.8])
    system.ForcedPublish(context)
    np.testing.assert_allclose(packed_transform(meshcat, system.com_path)[:3, 3], [-0.05, 0.07, 0.8])
    np.testing.assert_allclose(packed_transform(meshcat, system.projection_path)[:3, 3], [-0.05, 0.07, 0.003])
    np.testing.assert_allclose(packed_transform(meshcat, system.stem_path)[:3, 3], [-0.05, 0.07, 0.003])
    # The stem reaches from the projection up to the CoM.
    scale = scene_property(meshcat, f"{system.stem_path}/length", "scale")
    assert scale[2] == pytest.approx(0.8 - 0.003)


def test_non_finite_com_does_not_raise_and_keeps_last_pose(meshcat, setup):
    """A NaN/inf CoM is skipped: no exception, and the marker stays where it was last drawn."""
    system, context = setup
    system.ForcedPublish(context)
    for bad in ([np.nan, 0.0, 0.9], [0.0, np.inf, 0.9], [0.0, 0.0, -np.inf]):
        system.com_position_input.FixValue(context, bad)
        system.ForcedPublish(context)
        np.testing.assert_allclose(packed_transform(meshcat, system.com_path)[:3, 3], [0.02, -0.03, 0.9])


def test_polygon_outline_is_a_closed_loop_on_the_ground(meshcat, setup):
    """The outline is one line object through the vertices, closed, at z = 0.002 m."""
    system, context = setup
    system.ForcedPublish(context)
    objs = [
        m for m in scene_messages(meshcat) if m["type"] == "set_object" and m["path"] == system.outline_path
    ]
    assert len(objs) == 1
    position = objs[0]["object"]["geometries"][0]["data"]["attributes"]["position"]
    # A typed array: ext type carrying little-endian float32 xyz triples.
    data = position["array"]
    raw = data[2] if isinstance(data, tuple) else data
    xyz = np.frombuffer(raw, dtype="<f4").reshape(-1, 3)
    expected = np.vstack([SQUARE_W, SQUARE_W[:1]])
    np.testing.assert_allclose(xyz[:, :2], expected, atol=1e-6)
    np.testing.assert_allclose(xyz[:, 2], 0.002, atol=1e-6)


def test_polygon_colour_follows_alpha(meshcat, setup):
    """alpha = 0 draws green, alpha = 1 red; the colour property on the outline follows alpha."""
    system, context = setup
    system.ForcedPublish(context)
    g = scene_property(meshcat, system.outline_path, "color")
    assert g[1] > 0.5 and g[0] < 0.1
    system.alpha_input.FixValue(context, [1.0])
    system.ForcedPublish(context)
    r = scene_property(meshcat, system.outline_path, "color")
    assert r[0] > 0.5 and r[1] < 0.1


def test_unconnected_alpha_counts_as_zero(meshcat):
    """With the alpha port left unconnected the polygon is drawn in the alpha = 0 colour."""
    system = BalanceVisualizer(meshcat, prefix="balance_no_alpha")
    context = system.CreateDefaultContext()
    system.support_polygon_input.FixValue(context, SQUARE_W)
    system.com_position_input.FixValue(context, [0.0, 0.0, 0.9])
    try:
        system.ForcedPublish(context)
        c = balance_colour(0.0)
        np.testing.assert_allclose(
            scene_property(meshcat, system.outline_path, "color"), [c.r(), c.g(), c.b(), 1.0], atol=1e-12
        )
    finally:
        meshcat.Delete("/balance_no_alpha")


def test_unchanged_polygon_is_not_resent(meshcat, setup):
    """Publishes with vertices moved by <= 1e-6 m do not re-send the polygon; a 1 mm move does."""
    system, context = setup
    recorder = _CallRecorder(meshcat)
    system._meshcat = recorder
    system.ForcedPublish(context)
    system.ForcedPublish(context)
    system.support_polygon_input.FixValue(context, SQUARE_W + 1e-8)
    system.ForcedPublish(context)
    assert recorder.names().count("SetLine") == 1 and recorder.names().count("SetTriangleMesh") == 1
    system.support_polygon_input.FixValue(context, SQUARE_W + 1e-3)
    system.ForcedPublish(context)
    assert recorder.names().count("SetLine") == 2 and recorder.names().count("SetTriangleMesh") == 2
    assert recorder.names().count("SetObject") == 3  # sphere, disc, stem: created once


def test_unchanged_alpha_does_not_resend_colour(meshcat, setup):
    """The colour property is sent once per colour change, not every frame."""
    system, context = setup
    recorder = _CallRecorder(meshcat)
    system._meshcat = recorder

    def colour_sets():
        return [c for c in recorder.calls if c[0] == "SetProperty" and c[1][1] == "color"]

    system.ForcedPublish(context)
    system.ForcedPublish(context)
    assert len(colour_sets()) == 2  # outline and fill, once
    system.alpha_input.FixValue(context, [0.7])
    system.ForcedPublish(context)
    assert len(colour_sets()) == 4


def test_degenerate_polygon_is_hidden(meshcat, setup):
    """Fewer than 3 vertices hides the polygon group; a valid polygon shows it again."""
    system, context = setup
    system.ForcedPublish(context)
    assert scene_property(meshcat, system.polygon_path, "visible") is True
    system.support_polygon_input.FixValue(context, np.zeros((0, 2)))
    system.ForcedPublish(context)
    assert scene_property(meshcat, system.polygon_path, "visible") is False
    system.support_polygon_input.FixValue(context, SQUARE_W)
    system.ForcedPublish(context)
    assert scene_property(meshcat, system.polygon_path, "visible") is True


def test_moves_are_recorded_at_context_time(meshcat, setup):
    """With a Meshcat recording active, the CoM moves land in the animation (time_in_recording is passed)."""
    system, context = setup
    meshcat.StartRecording(frames_per_second=10.0)
    try:
        for t, x in ((0.0, 0.1), (0.5, 0.2), (1.0, 0.3)):
            context.SetTime(t)
            system.com_position_input.FixValue(context, [x, 0.0, 0.9])
            system.ForcedPublish(context)
        meshcat.StopRecording()
        meshcat.PublishRecording()
        anims = [m for m in scene_messages(meshcat) if m["type"] == "set_animation"]
        assert anims
        clips = [a for a in anims[-1]["animations"] if a["path"] == system.com_path]
        assert clips
        tracks = {tr["name"]: tr for tr in clips[0]["clip"]["tracks"]}
        keys = tracks[".position"]["keys"]
        frames = {k["time"]: k["value"] for k in keys}
        assert frames[0][0] == pytest.approx(0.1)
        assert frames[5][0] == pytest.approx(0.2)
        assert frames[10][0] == pytest.approx(0.3)
    finally:
        meshcat.StopRecording()
        meshcat.DeleteRecording()


def test_simulator_fires_periodic_publishes(meshcat):
    """In a Diagram fed by constant sources, AdvanceTo(0.1) publishes at 30 Hz (4 draws: t = 0, 1/30, 2/30, 3/30)."""
    builder = DiagramBuilder()
    prefix = "balance_sim"
    viz = builder.AddSystem(BalanceVisualizer(meshcat, prefix=prefix))
    polygon = builder.AddSystem(ConstantValueSource(AbstractValue.Make(SQUARE_W)))
    com = builder.AddSystem(ConstantVectorSource([0.01, 0.02, 0.85]))
    alpha = builder.AddSystem(ConstantVectorSource([0.4]))
    builder.Connect(polygon.get_output_port(), viz.support_polygon_input)
    builder.Connect(com.get_output_port(), viz.com_position_input)
    builder.Connect(alpha.get_output_port(), viz.alpha_input)
    diagram = builder.Build()

    recorder = _CallRecorder(meshcat)
    viz._meshcat = recorder
    simulator = Simulator(diagram)
    try:
        simulator.AdvanceTo(0.1)
        # The CoM's SetTransform calls, with the time_in_recording each one carried.
        times = [
            c[2]["time_in_recording"]
            for c in recorder.calls
            if c[0] == "SetTransform" and c[1][0] == viz.com_path
        ]
        assert len(times) >= 3
        np.testing.assert_allclose(times[:3], [0.0, 1 / 30, 2 / 30])
        assert meshcat.HasPath(viz.com_path)
        np.testing.assert_allclose(packed_transform(meshcat, viz.com_path)[:3, 3], [0.01, 0.02, 0.85])
        c = balance_colour(0.4)
        np.testing.assert_allclose(
            scene_property(meshcat, viz.outline_path, "color"), [c.r(), c.g(), c.b(), 1.0], atol=1e-12
        )
    finally:
        meshcat.Delete(f"/{prefix}")


def test_fan_triangulation_covers_the_polygon():
    """A fan over N vertices has N - 2 triangles, all containing vertex 0, with consecutive others."""
    f = fan_triangulation(5)
    assert f.shape == (3, 3) and f.dtype == np.int32
    np.testing.assert_array_equal(f, [[0, 0, 0], [1, 2, 3], [2, 3, 4]])
    assert fan_triangulation(2).shape == (3, 0)


def test_balance_colour_runs_green_yellow_red():
    """balance_colour(0) is green, (0.5) yellow, (1) red, clips outside [0, 1] and reads NaN as red."""
    g, y, r = balance_colour(0.0), balance_colour(0.5), balance_colour(1.0)
    assert g.g() > 0.5 and g.r() < 0.1
    assert y.r() > 0.9 and y.g() > 0.8
    assert r.r() > 0.5 and r.g() < 0.1
    assert balance_colour(-1.0).g() == pytest.approx(g.g())
    assert balance_colour(2.0).r() == pytest.approx(r.r())
    assert balance_colour(float("nan")).r() == pytest.approx(r.r())


class _CallRecorder:
    """Forwards to a Meshcat, recording each method call as (name, args, kwargs)."""

    def __init__(self, meshcat: Meshcat):
        self._meshcat = meshcat
        self.calls: list[tuple[str, tuple, dict]] = []

    def names(self) -> list[str]:
        return [c[0] for c in self.calls]

    def __getattr__(self, name):
        target = getattr(self._meshcat, name)

        def call(*args, **kwargs):
            self.calls.append((name, args, kwargs))
            return target(*args, **kwargs)

        return call
