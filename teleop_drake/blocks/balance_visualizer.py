"""Draws the robot's balance state (support polygon, CoM, activation) in Meshcat."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Cylinder, Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, EventStatus, LeafSystem

from teleop_drake.common.meshcat_lifetime import hold_meshcat

# Heights above the ground (m) of the flat markers; distinct so they do not z-fight.
POLYGON_FILL_Z = 0.001
POLYGON_OUTLINE_Z = 0.002
COM_PROJECTION_Z = 0.003

COM_SPHERE_RADIUS = 0.03
COM_PROJECTION_RADIUS = 0.025
COM_PROJECTION_THICKNESS = 0.001
COM_STEM_RADIUS = 0.004

# A vertex must move by more than this (m) before the polygon is sent to Meshcat again.
VERTEX_TOLERANCE_M = 1e-6
# A colour channel must change by more than this before the new colour is sent again.
COLOUR_TOLERANCE = 1e-4

POLYGON_OUTLINE_WIDTH_PX = 3.0
POLYGON_FILL_OPACITY = 0.6

_GREEN = np.array([0.0, 0.8, 0.0])
_YELLOW = np.array([1.0, 0.85, 0.0])
_RED = np.array([0.9, 0.0, 0.0])


def balance_colour(alpha: float) -> Rgba:
    """The colour for the balance-constraint activation ``alpha``.

    Linear from green (alpha = 0, safe) to yellow (alpha = 0.5) to red
    (alpha = 1, at the limit). ``alpha`` is clipped to [0, 1]; a non-finite
    alpha is drawn as 1 (red), the conservative reading.
    """
    a = float(alpha)
    a = 1.0 if not np.isfinite(a) else min(max(a, 0.0), 1.0)
    if a <= 0.5:
        rgb = _GREEN + (_YELLOW - _GREEN) * (a / 0.5)
    else:
        rgb = _YELLOW + (_RED - _YELLOW) * ((a - 0.5) / 0.5)
    return Rgba(float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)


def fan_triangulation(num_vertices: int) -> np.ndarray:
    """The faces (3 x (N - 2), int32) of a fan from vertex 0 over a convex N-gon."""
    if num_vertices < 3:
        return np.zeros((3, 0), dtype=np.int32)
    i = np.arange(1, num_vertices - 1, dtype=np.int32)
    return np.vstack([np.zeros_like(i), i, i + 1])


class BalanceVisualizer(LeafSystem):
    """Draws the support polygon, the centre of mass and its ground projection in Meshcat.

    .. pydrake_system::

        name: BalanceVisualizer
        input_ports:
        - support_polygon_W
        - com_position_W
        - alpha (optional)

    Ports:
        support_polygon_W: abstract, a numpy array of shape (N, 2): the support
            polygon's vertices, counter-clockwise, x-y in the world frame W (m).
            Fewer than 3 vertices hides the polygon; non-finite entries leave the
            last drawn polygon in place.
        com_position_W: 3, p_WCm (m), the robot's centre of mass in the world
            frame. A non-finite value skips that frame's CoM markers.
        alpha: 1, dimensionless in [0, 1], the balance-constraint activation
            (0 = safe, 1 = at the limit); colours the polygon green -> yellow ->
            red. Optional: when not connected, alpha is taken as 0.

    Drawing happens in a periodic publish event (every ``publish_period_s``) and
    on ForcedPublish(). The Meshcat objects are created once, on the first
    publish, and afterwards only moved (SetTransform / SetProperty, passing the
    context time as ``time_in_recording`` so that an active Meshcat recording
    captures the motion); the polygon geometry is sent again only when a vertex
    moved by more than 1e-6 m, and its colour is updated with a "color"
    property (live only; recordings do not animate the colour). All paths are under ``/{prefix}/``:

    - ``support_polygon/outline``: closed line loop at z = 0.002 m.
    - ``support_polygon/fill``: semi-transparent fan-triangulated mesh at z = 0.001 m.
    - ``com``: sphere (radius 0.03 m) at p_WCm.
    - ``com_projection``: flat disc (radius 0.025 m) at (x, y, 0.003 m).
    - ``com_stem``: thin vertical cylinder from the projection up to the CoM.
    """

    def __init__(self, meshcat: Meshcat, *, publish_period_s: float = 1.0 / 30.0, prefix: str = "balance"):
        """Constructs the visualizer.

        Args:
            meshcat: the Meshcat instance to draw in.
            publish_period_s: the period (s) of the drawing publish event; > 0.
            prefix: the top-level Meshcat path (without slashes) under which
                everything is drawn.
        """
        super().__init__()
        if not publish_period_s > 0.0:
            raise ValueError(f"publish_period_s must be > 0, got {publish_period_s!r}")
        prefix = prefix.strip("/")
        if not prefix:
            raise ValueError("prefix must be a non-empty Meshcat path name")
        # Held so that it is destroyed on its own thread, never by a collection elsewhere.
        self._meshcat = hold_meshcat(meshcat)
        self._prefix = prefix
        self.support_polygon_input = self.DeclareAbstractInputPort(
            "support_polygon_W", AbstractValue.Make(np.zeros((0, 2)))
        )
        self.com_position_input = self.DeclareVectorInputPort("com_position_W", 3)
        self.alpha_input = self.DeclareVectorInputPort("alpha", 1)
        self.DeclarePeriodicPublishEvent(publish_period_s, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)

        self.path = f"/{prefix}"
        self.polygon_path = f"{self.path}/support_polygon"
        self.outline_path = f"{self.polygon_path}/outline"
        self.fill_path = f"{self.polygon_path}/fill"
        self.com_path = f"{self.path}/com"
        self.projection_path = f"{self.path}/com_projection"
        self.stem_path = f"{self.path}/com_stem"
        # The stem's length is a scale on this child node (a SetTransform on the
        # stem's own node would reset its scale to 1).
        self._stem_scale_path = f"{self.stem_path}/length"
        self._stem_cylinder_path = f"{self._stem_scale_path}/cylinder"

        # Publish events must not modify the context, and this system keeps no
        # state. The memo below records only what has already been sent to
        # Meshcat (an external side effect), so that objects are created once
        # and the polygon geometry is re-sent only when it changed. It never
        # affects any output or any computed value of the system.
        self._reset_memo()

    def _reset_memo(self) -> None:
        self._sent_objects = False
        self._sent_vertices_W: np.ndarray | None = None
        self._sent_rgb: np.ndarray | None = None
        self._sent_polygon_visible: bool | None = None

    def Delete(self) -> None:
        """Deletes everything under ``/{prefix}`` from Meshcat; the next publish redraws it."""
        self._meshcat.Delete(self.path)
        self._reset_memo()

    def _create_objects(self) -> None:
        m = self._meshcat
        m.SetObject(self.com_path, Sphere(COM_SPHERE_RADIUS), Rgba(0.9, 0.1, 0.1, 1.0))
        m.SetObject(
            self.projection_path,
            Cylinder(COM_PROJECTION_RADIUS, COM_PROJECTION_THICKNESS),
            Rgba(0.6, 0.05, 0.05, 0.8),
        )
        # A unit-length cylinder from z = 0 to z = 1 in the stem frame, scaled to length.
        m.SetObject(self._stem_cylinder_path, Cylinder(COM_STEM_RADIUS, 1.0), Rgba(0.6, 0.05, 0.05, 0.8))
        m.SetTransform(self._stem_cylinder_path, RigidTransform([0.0, 0.0, 0.5]))
        self._sent_objects = True

    def _alpha(self, context: Context) -> float:
        if not self.alpha_input.HasValue(context):
            return 0.0
        return float(self.alpha_input.Eval(context)[0])

    def _publish(self, context: Context) -> EventStatus:
        t = context.get_time()
        if not self._sent_objects:
            self._create_objects()
        self._draw_polygon(context, t)
        self._draw_com(context, t)
        return EventStatus.Succeeded()

    def _draw_polygon(self, context: Context, t: float) -> None:
        m = self._meshcat
        raw = self.support_polygon_input.Eval(context)
        try:
            vertices = np.array(raw, dtype=float).reshape(-1, 2)
        except (TypeError, ValueError):
            return
        if not np.all(np.isfinite(vertices)):
            return
        visible = vertices.shape[0] >= 3
        if visible != self._sent_polygon_visible:
            m.SetProperty(self.polygon_path, "visible", visible, time_in_recording=t)
            self._sent_polygon_visible = visible
        if not visible:
            return

        rgba = balance_colour(self._alpha(context))
        rgb = np.array([rgba.r(), rgba.g(), rgba.b()])
        fill_rgba = Rgba(rgba.r(), rgba.g(), rgba.b(), POLYGON_FILL_OPACITY)

        sent = self._sent_vertices_W
        if (
            sent is None
            or sent.shape != vertices.shape
            or np.max(np.abs(sent - vertices)) > VERTEX_TOLERANCE_M
        ):
            n = vertices.shape[0]
            loop = np.vstack([vertices, vertices[:1]])
            outline = np.vstack([loop.T, np.full((1, n + 1), POLYGON_OUTLINE_Z)])
            m.SetLine(self.outline_path, outline, POLYGON_OUTLINE_WIDTH_PX, rgba)
            fill = np.vstack([vertices.T, np.full((1, n), POLYGON_FILL_Z)])
            m.SetTriangleMesh(self.fill_path, fill, fan_triangulation(n), fill_rgba)
            self._sent_vertices_W = vertices

        # Colour changes go through SetProperty("color"), which is cheap (no new
        # object). It is not passed time_in_recording: a ".color" track would be
        # bound to the path's three.js Group node, which has no colour, and that
        # has not been checked in a browser; so recordings do not animate the
        # colour (re-sending the line with SetLine would not either). Meshcat keeps the
        # last "color" property and re-applies it over a re-sent object, so it
        # is always kept current here.
        if self._sent_rgb is None or np.max(np.abs(self._sent_rgb - rgb)) > COLOUR_TOLERANCE:
            m.SetProperty(self.outline_path, "color", [*rgb, 1.0])
            m.SetProperty(self.fill_path, "color", [*rgb, POLYGON_FILL_OPACITY])
            self._sent_rgb = rgb

    def _draw_com(self, context: Context, t: float) -> None:
        m = self._meshcat
        p_WCm = np.asarray(self.com_position_input.Eval(context), dtype=float)
        if not np.all(np.isfinite(p_WCm)):
            return
        x, y, z = (float(v) for v in p_WCm)
        m.SetTransform(self.com_path, RigidTransform([x, y, z]), time_in_recording=t)
        m.SetTransform(self.projection_path, RigidTransform([x, y, COM_PROJECTION_Z]), time_in_recording=t)
        m.SetTransform(self.stem_path, RigidTransform([x, y, COM_PROJECTION_Z]), time_in_recording=t)
        length = max(z - COM_PROJECTION_Z, 1e-6)
        m.SetProperty(self._stem_scale_path, "scale", [1.0, 1.0, length], time_in_recording=t)
