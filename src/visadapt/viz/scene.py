"""The Meshcat scene of a visual-servoing run (:mod:`visadapt.viz.viewer` records and plays it):
the arm, the true and the estimated camera frustums, the feature points, the rays through the
desired pixels and the image plane with the current and desired points."""

from __future__ import annotations

import contextlib
import html
import io
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin


def _nice(v: float) -> float:
    """The 1-2-5 number nearest below v (floor grid steps)."""
    e = 10.0 ** np.floor(np.log10(v))
    return float(max(m for m in (1.0, 2.0, 2.5, 5.0) if m * e <= v + 1e-12) * e)


def _frames(t, fps) -> np.ndarray:
    """Indices of the samples shown at ``fps`` (last sample at or before each frame time)."""
    t = np.asarray(t, dtype=float)
    grid = t[0] + np.arange(int(np.floor((t[-1] - t[0]) * fps + 1e-9)) + 1) / fps
    return np.clip(np.searchsorted(t, grid + 1e-12, side="right") - 1, 0, len(t) - 1)


COLORS = {
    "camera": 0x202020,
    "estimated": 0xFF8C00,
    "current": 0xD62728,
    "desired": 0x2CA02C,
    "plane": 0xC8D6E8,
    "floor": 0xB0B4BA,
}


#: the key of the scene's colours, drawn over every recorded HTML page (:func:`legend_text`
#: gives it as text, e.g. for a live viewer)
LABELS = {
    "camera": "true camera (frustum, image plane)",
    "estimated": "camera where the estimates put it",
    "current": "feature points, current image points",
    "desired": "desired image points and their rays",
}


def _meshcat():
    """Import meshcat (lazily), without pyzmq's warning about meshcat's server module."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "zmq.eventloop.ioloop", DeprecationWarning)
        import meshcat
        import meshcat.servers.zmqserver  # noqa: F401
    return meshcat


def _camera_pose(camera) -> np.ndarray:
    """Camera frame -> base frame (4x4)."""
    T = np.eye(4)
    T[:3, :3] = camera.rotation.T
    T[:3, 3] = camera.position
    return T


def _rays(camera, pixels) -> np.ndarray:
    """Camera-frame directions K^-1 [u, v, 1] (third component 1) of pixels ``(..., 2)``."""
    pixels = np.asarray(pixels, dtype=float)
    h = np.concatenate([pixels, np.ones(pixels.shape[:-1] + (1,))], axis=-1)
    return h @ np.linalg.inv(camera.K).T


def _image_size(camera) -> tuple[float, float]:
    w = camera.width if camera.width else 2 * camera.u0 or 640.0
    h = camera.height if camera.height else 2 * camera.v0 or 480.0
    return float(w), float(h)


def _translation(p) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _z_towards(d) -> np.ndarray:
    """A rotation (4x4) whose z axis points along d."""
    z = d / np.linalg.norm(d)
    x = np.cross([0.0, 1.0, 0.0], z)
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([1.0, 0.0, 0.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    return T


def _line(mg, points, color, segments=False):
    pts = mg.PointsGeometry(np.asarray(points, dtype=np.float32).T)
    cls = mg.LineSegments if segments else mg.Line
    return cls(pts, mg.LineBasicMaterial(color=color))


def _sphere(mg, radius, color):
    return mg.Mesh(mg.Sphere(radius), mg.MeshLambertMaterial(color=color))


class _HtmlWindow:
    """A meshcat window without a server: keeps the commands, builds the static page.

    The page is built like the meshcat server's ``static_html()`` (same viewer bundle, same
    command encoding), by replaying the commands in the order they were sent.
    """

    def __init__(self):
        self.commands: list[bytes] = []
        #: (colour 0xRRGGBB, text) rows of the key drawn over the page (set by :class:`Scene`)
        self.legend: list[tuple[int, str]] = []

    def send(self, command):
        import umsgpack

        self.commands.append(umsgpack.packb(command.lower()))

    def get_scene(self) -> str:
        _meshcat()
        from meshcat.servers.zmqserver import VIEWER_ROOT, create_command

        js = Path(VIEWER_ROOT, "main.min.js").read_text(encoding="utf-8")
        commands = "".join(create_command(c) for c in self.commands)
        rows = "".join(f'<div><span style="color:#{c:06x}">&#9632;</span> {html.escape(text)}</div>'
                       for c, text in self.legend)
        key = (f'<div id="visadapt-legend" style="position:absolute; left:8px; bottom:8px; '
               f'font:12px sans-serif; background:rgba(255,255,255,0.8); padding:4px 6px; '
               f'pointer-events:none">{rows}</div>\n') if rows else ""
        return (
            "<!DOCTYPE html>\n<html><head><meta charset=utf-8><title>visadapt</title>"
            "<style>body {margin: 0;} #meshcat-pane {width: 100vw; height: 100vh; "
            "overflow: hidden;}</style></head>\n<body><div id=\"meshcat-pane\"></div>\n"
            f"{key}"
            f"<script>{js}</script>\n<script>\n"
            'var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));\n'
            f"{commands}</script></body></html>\n"
        )


class Scene:
    """Meshcat scene of one arm, its true camera and (optionally) the estimated camera.

    Args:
        robot: a :class:`visadapt.model.robot.RobotModel` with a URDF (for its meshes).
        camera: the true :class:`visadapt.camera.pinhole.PinholeCamera`.
        camera_estimated: where the estimates put the camera (drawn in orange), or None.
        viewer: a ``meshcat.Visualizer``; default: an offline one (see :meth:`html`).
        plane_distance: distance [m] of the image plane (the frustum's base) from the
            camera; default: a third of the depth of the robot base.
        point_radius: radius [m] of the feature-point spheres; default 2 % of the arm's reach.
        ray_length: length [m] of the desired rays; default: the depth of the robot base.
        show_robot: draw the arm (False: only the camera, the points and the paths).
    """

    def __init__(self, robot, camera, camera_estimated=None, viewer=None, *,
                 plane_distance: float | None = None, point_radius: float | None = None,
                 ray_length: float | None = None, show_robot: bool = True):
        meshcat = _meshcat()
        import meshcat.geometry as mg
        from pinocchio.visualize import MeshcatVisualizer

        self.robot, self.camera, self.camera_estimated = robot, camera, camera_estimated
        self.viewer = viewer if viewer is not None else meshcat.Visualizer(window=_HtmlWindow())
        # Meshcat's orbit view always looks at the world origin: the whole scene hangs under
        # one root node that set_view() shifts so that the chosen target sits there.
        self.root = v = self.viewer["visadapt"]
        self._data = robot.model.createData()
        pin.forwardKinematics(robot.model, self._data, robot.neutral())
        self.reach = max(np.linalg.norm(robot.feature_positions(robot.neutral()), axis=1).max(),
                         max(np.linalg.norm(M.translation) for M in self._data.oMi))
        base_depth = float(camera.depth(np.zeros(3)))
        if base_depth <= 0:
            base_depth = float(np.linalg.norm(camera.position))
        self.plane_distance = plane_distance or base_depth / 3
        self.ray_length = ray_length or base_depth
        point_radius = point_radius or 0.02 * self.reach
        self.view = None  # (eye, target) once set_view() ran

        self.geom = robot.geometry("visual")
        self._geom_data = self.geom.createData()
        self.robot_viz = MeshcatVisualizer(robot.model, None, self.geom)
        self.robot_viz.initViewer(viewer=v)
        with contextlib.redirect_stdout(io.StringIO()):
            self.robot_viz.loadViewerModel(rootNodeName="robot")
        v["robot"].set_property("visible", bool(show_robot))

        v["/Background"].set_property("top_color", [1.0, 1.0, 1.0])
        v["/Background"].set_property("bottom_color", [0.80, 0.83, 0.88])
        for node in ("/Grid", "/Axes"):  # the grid renders partly in software GL: own floor
            v[node].set_property("visible", False)
        self._draw_floor()
        v["base_axes"].set_object(mg.triad(0.2 * self.reach))
        self._draw_camera("camera/true", camera, COLORS["camera"])
        if camera_estimated is not None:
            self._draw_camera("camera/estimated", camera_estimated, COLORS["estimated"])
        window = getattr(self.viewer, "window", None)
        if isinstance(window, _HtmlWindow):
            window.legend = [(COLORS[k], LABELS[k]) for k in LABELS
                             if k != "estimated" or camera_estimated is not None]

        # the image plane: a translucent sheet on the frustum's base
        corners = self._corners(camera, 1.001 * self.plane_distance)
        v["camera/true/plane"].set_object(mg.Mesh(
            mg.TriangularMeshGeometry(corners, [[0, 1, 2], [0, 2, 3]]),
            mg.MeshBasicMaterial(color=COLORS["plane"], opacity=0.5, transparent=True)))
        r_img = 0.03 * np.linalg.norm(corners[0] - corners[1])
        for i in range(robot.n_features):
            v[f"features/{i}"].set_object(_sphere(mg, point_radius, COLORS["current"]))
            for kind in ("current", "desired"):
                v[f"camera/true/image/{kind}/{i}"].set_object(_sphere(mg, r_img, COLORS[kind]))
            v[f"camera/true/target/{i}"].set_object(
                _sphere(mg, 0.6 * point_radius, COLORS["desired"]))
            v[f"camera/true/rays/{i}"].set_object(
                _line(mg, [[0, 0, 0], [0, 0, self.ray_length]], COLORS["desired"]))

    # -- static drawing -------------------------------------------------------------------------
    @staticmethod
    def _corners(camera, depth) -> np.ndarray:
        """Camera-frame corners of the image rectangle at ``depth``."""
        w, h = _image_size(camera)
        return depth * _rays(camera, [[0, 0], [w, 0], [w, h], [0, h]])

    def _draw_camera(self, node, camera, color):
        import meshcat.geometry as mg

        c = self._corners(camera, self.plane_distance)
        tip = (c[0] + c[1]) / 2 - [0.0, 0.25 * np.linalg.norm(c[0] - c[3]), 0.0]
        segs = []
        for k in range(4):
            segs += [np.zeros(3), c[k], c[k], c[(k + 1) % 4]]
        segs += [c[0] + 0.3 * (c[1] - c[0]), tip, tip, c[1] + 0.3 * (c[0] - c[1])]  # "up" mark
        self.root[node].set_transform(_camera_pose(camera))
        self.root[f"{node}/frustum"].set_object(_line(mg, segs, color, segments=True))

    def _draw_floor(self):
        import meshcat.geometry as mg

        step = _nice(self.reach / 4)
        pts = self._key_points()
        lo = step * np.floor(pts[:, :2].min(axis=0) / step - 0.5)
        hi = step * np.ceil(pts[:, :2].max(axis=0) / step + 0.5)
        segs = [[[x, lo[1], 0], [x, hi[1], 0]] for x in np.arange(lo[0], hi[0] + 1e-9, step)]
        segs += [[[lo[0], y, 0], [hi[0], y, 0]] for y in np.arange(lo[1], hi[1] + 1e-9, step)]
        self.root["floor"].set_object(
            _line(mg, np.reshape(segs, (-1, 3)), COLORS["floor"], segments=True))

    def draw_paths(self, q, x, x_d, depth: float | None = None):
        """Static curves: the current (red) and desired (green) image paths on the image plane,
        and the desired points in 3-D at the features' depth (or at ``depth`` [m])."""
        import meshcat.geometry as mg

        n = self.robot.n_features
        x, x_d = np.reshape(x, (len(x), n, 2)), np.reshape(x_d, (len(x_d), n, 2))
        z = self._depths(q) if depth is None else np.full((len(q), n), float(depth))
        d = 0.999 * self.plane_distance
        for i in range(n):
            for kind, px in (("current", x[:, i]), ("desired", x_d[:, i])):
                self.root[f"camera/true/image/path_{kind}/{i}"].set_object(
                    _line(mg, d * _rays(self.camera, px), COLORS[kind]))
            self.root[f"camera/true/target_path/{i}"].set_object(
                _line(mg, z[:, i, None] * _rays(self.camera, x_d[:, i]), COLORS["desired"]))

    def set_view(self, eye=None, target=None, azimuth: float = -75.0, elevation: float = 22.0,
                 distance: float = 1.0):
        """Place the browser's 3-D view at ``eye`` looking at ``target`` (base frame [m]).

        Default: framing the robot and the camera, seen from ``azimuth`` [deg] around the
        vertical away from the robot->camera direction (0: behind the camera, 90: beside
        both), ``elevation`` [deg] up, ``distance`` times the framing distance.
        """
        pts = self._key_points()
        target = (0.5 * (pts.min(axis=0) + pts.max(axis=0)) if target is None
                  else np.asarray(target, dtype=float))
        if eye is None:
            back = self.camera.position - self._robot_centre()
            az = np.arctan2(back[1], back[0]) + np.deg2rad(azimuth)
            el = np.deg2rad(elevation)
            u = np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
            radius = np.linalg.norm(pts - target, axis=1).max()
            eye = target + distance * 1.35 * radius * u  # meshcat's view: 75 deg vertical FOV
        eye = np.asarray(eye, dtype=float)
        off = eye - target  # the meshcat camera sits in a y-up frame: (x, z, -y)
        self.root.set_transform(_translation(-target))
        self.viewer["/Cameras/default"].set_transform(np.eye(4))
        self.viewer["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(off[0]), float(off[2]), float(-off[1])])
        self.view = (eye, target)

    def _key_points(self) -> np.ndarray:
        """Points the default view and the floor cover: the arm, the camera and its frustum."""
        T = _camera_pose(self.camera)
        corners = self._corners(self.camera, self.plane_distance) @ T[:3, :3].T + T[:3, 3]
        c = self._robot_centre()
        return np.vstack([np.zeros(3), 2 * c, [0, 0, 2 * c[2]], self.camera.position, corners])

    def _robot_centre(self) -> np.ndarray:
        return 0.5 * self.robot.feature_positions(self.robot.neutral()).mean(axis=0)

    # -- moving parts ---------------------------------------------------------------------------
    def _depths(self, q) -> np.ndarray:
        return np.array([self.camera.depth(self.robot.feature_positions(qk, self._data))
                         for qk in q])

    def transforms(self, q, x, x_d) -> dict[str, np.ndarray]:
        """Poses (4x4, without mesh scaling) of the moving nodes for configuration q and image
        points x, x_d (``(2N,)`` [px]): meshes, feature points, image points, desired rays."""
        model, data = self.robot.model, self._data
        pin.forwardKinematics(model, data, np.asarray(q, dtype=float))
        pin.updateGeometryPlacements(model, data, self.geom, self._geom_data)
        out = {f"robot/visuals/{g.name}": self._geom_data.oMg[k].homogeneous
               for k, g in enumerate(self.geom.geometryObjects)}
        r = self.robot.feature_positions(q, data)
        n = len(r)
        x, x_d = np.reshape(x, (n, 2)), np.reshape(x_d, (n, 2))
        d, z = 0.998 * self.plane_distance, self.camera.depth(r)
        for i in range(n):
            ray = _rays(self.camera, x_d[i])
            out[f"features/{i}"] = _translation(r[i])
            out[f"camera/true/image/current/{i}"] = _translation(d * _rays(self.camera, x[i]))
            out[f"camera/true/image/desired/{i}"] = _translation(d * ray)
            out[f"camera/true/target/{i}"] = _translation(z[i] * ray)
            out[f"camera/true/rays/{i}"] = _z_towards(ray)
        return out

    def show(self, q, x, x_d):
        """Put the scene in one state (static)."""
        self.robot_viz.display(np.asarray(q, dtype=float))  # also applies the mesh scales
        for path, T in self.transforms(q, x, x_d).items():
            if not path.startswith("robot/"):
                self.root[path].set_transform(T)

    def animation(self, t, q, x, x_d, fps: float = 30):
        """A ``meshcat.animation.Animation`` of the run (t [s], q, x and x_d [px] as for
        :func:`record_html`), subsampled to ``fps`` [frames/s]."""
        from meshcat.animation import Animation

        anim = Animation(default_framerate=fps)
        for frame, k in enumerate(_frames(t, fps)):
            with anim.at_frame(self.root, frame) as f:
                for path, T in self.transforms(q[k], x[k], x_d[k]).items():
                    f[path].set_transform(T)
        return anim

    def html(self) -> str:
        """The self-contained page of the scene (``static_html()`` of the viewer)."""
        return self.viewer.static_html()
