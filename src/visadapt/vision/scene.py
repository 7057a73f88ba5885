"""The scene the camera sees: the arm, its marker, a floor and lights, rendered by MuJoCo.

Optional (extras ``vision`` and ``mujoco``; offscreen on the CPU with ``MUJOCO_GL=egl``,
set here when the variable is unset). :class:`SceneRenderer` draws, from the TRUE camera:

* the arm's visual geometry, as Pinocchio's URDF loader reads it
  (:meth:`visadapt.model.robot.RobotModel.geometry`: the ``<visual>`` meshes with
  ``package://`` resolved inside the package folders, their scale and colour; boxes,
  cylinders, spheres and capsules as themselves). Each piece is a MuJoCo mocap body placed
  every frame at Pinocchio's placement ``oMg(q)``, so the picture is the kinematics the laws
  use, not a second model of it (nothing is simulated by MuJoCo here);
* the marker (:class:`~visadapt.vision.marker.Marker`): a thin plate fixed to the end
  effector, its +z face in the marker's plane, textured with the tag and its white margin
  at the marker's real side;
* a floor (checker, the base frame's z = 0 plane) and a directional light plus MuJoCo's
  head light, shadows off by default (a shadow map costs 40-100 ms a frame here).

The camera is the pinhole of :class:`~visadapt.camera.pinhole.PinholeCamera` exactly: its pose
(OpenCV frame x right, y down, z forward, turned to MuJoCo's x right, y up, looking along
-z), its focal lengths fx, fy [px] and principal point u0, v0 [px] in OpenCV's pixel-centre
convention (MuJoCo's principal point offset is taken from the image centre (W - 1) / 2,
(H - 1) / 2). Frames are grey uint8 (H, W), top row first.

Realism, seeded and off by default: ``exposure_noise`` (a per-frame gain drawn with this
relative standard deviation, then Gaussian pixel noise of ``pixel_noise`` grey levels), and
``exposure`` [s]: motion blur, the frame being the mean of renders spread over the exposure
at the joint velocity (as many as the marker's image motion over the exposure has pixels,
at most :data:`MAX_BLUR_SAMPLES`).
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import InputError

__all__ = ["SceneRenderer", "MAX_BLUR_SAMPLES", "MESH_CELL", "mujoco_camera_quat", "simplified",
           "prepare_gl"]

#: most renders averaged for one motion-blurred frame
MAX_BLUR_SAMPLES = 8
#: the arm's meshes are simplified by vertex clustering in cubes of this side [m] (the
#: rendering time on a CPU grows with the triangles; the surface moves by less than this)
MESH_CELL = 0.008
#: the marker plate's thickness [m] (its +z face is the marker's plane)
PLATE = 0.002


def prepare_gl() -> None:
    """Choose MuJoCo's headless OpenGL (``MUJOCO_GL=egl``) unless the variable is set; it
    takes effect only if :mod:`mujoco` is imported after this."""
    os.environ.setdefault("MUJOCO_GL", "egl")


def _import_mujoco():
    prepare_gl()
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError("--render robot needs the 'mujoco' package: pip install -e "
                         "'.[mujoco]' in the clone (or bash scripts/install.sh --dev)") from exc
    return mujoco


def _quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of rotation matrix ``R`` (3, 3)."""
    import pinocchio as pin

    q = pin.Quaternion(np.asarray(R, dtype=float))
    return np.array([q.w, q.x, q.y, q.z])


def mujoco_camera_quat(camera) -> np.ndarray:
    """MuJoCo's orientation (w, x, y, z) of ``camera`` (its frame: x right, y up, along -z)."""
    return _quat(camera.rotation.T @ np.diag([1.0, -1.0, -1.0]))


def simplified(verts: np.ndarray, faces: np.ndarray, cell: float):
    """A mesh ``(verts (V, 3) [m], faces (F, 3))`` simplified by vertex clustering: vertices
    in one cube of side ``cell`` [m] merged to their mean, collapsed triangles dropped (the
    surface moves by less than a cell; ``cell <= 0`` returns the mesh as it is)."""
    if cell <= 0 or not len(faces):
        return verts, faces
    key = np.floor(verts / cell).astype(np.int64)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.ravel()
    count = np.bincount(inv)
    merged = np.zeros((count.size, 3))
    np.add.at(merged, inv, verts)
    merged /= count[:, None]
    f = inv[faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    return merged, f[keep].astype(np.int32)


def _add_geometry(spec, mujoco, obj, k: int, cell: float):
    """One Pinocchio ``GeometryObject`` as a mocap body (a mesh or a primitive)."""
    import coal

    G = mujoco.mjtGeom
    geo, rgba = obj.geometry, np.asarray(obj.meshColor, float)
    body = spec.worldbody.add_body(name=f"g{k}", mocap=True)
    kw = dict(contype=0, conaffinity=0, rgba=rgba, group=1)
    if isinstance(geo, coal.BVHModelBase):
        faces = np.array([[t[0], t[1], t[2]] for t in (geo.tri_indices(i) for i in
                                                       range(geo.num_tris))], dtype=np.int32)
        verts, faces = simplified(np.asarray(geo.vertices(), dtype=np.float64), faces, cell)
        if len(faces) < 4:
            return body
        spec.add_mesh(name=f"m{k}", uservert=verts.ravel(), userface=faces.ravel())
        body.add_geom(type=G.mjGEOM_MESH, meshname=f"m{k}", **kw)
    elif isinstance(geo, coal.Box):
        body.add_geom(type=G.mjGEOM_BOX, size=np.asarray(geo.halfSide), **kw)
    elif isinstance(geo, coal.Sphere):
        body.add_geom(type=G.mjGEOM_SPHERE, size=[geo.radius, 0, 0], **kw)
    elif isinstance(geo, coal.Cylinder):
        body.add_geom(type=G.mjGEOM_CYLINDER, size=[geo.radius, geo.halfLength, 0], **kw)
    elif isinstance(geo, coal.Capsule):
        body.add_geom(type=G.mjGEOM_CAPSULE, size=[geo.radius, geo.halfLength, 0], **kw)
    return body  # (any other shape is left out of the picture: an empty body)


def _add_marker(spec, mujoco, marker):
    """The marker's plate, textured (+z face: the tag; row 0 at local +y, column 0 at -x)."""
    img, _ = marker.texture()
    h, w = img.shape
    tex = spec.add_texture(name="tag", type=mujoco.mjtTexture.mjTEXTURE_2D, width=w, height=h,
                           nchannel=3)
    tex.data = np.repeat(img[..., None], 3, axis=2).tobytes()
    mat = spec.add_material(name="tag", texuniform=False, texrepeat=[1, 1], specular=0.0,
                            shininess=0.0, reflectance=0.0)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "tag"
    half = 0.5 * marker.side * (marker.cells + 2) / marker.cells  # with the white margin
    body = spec.worldbody.add_body(name="marker", mocap=True)
    body.add_geom(name="marker", type=mujoco.mjtGeom.mjGEOM_BOX, size=[half, half, PLATE / 2],
                  material="tag", contype=0, conaffinity=0, group=2)


def _add_world(spec, mujoco, camera, floor: bool, shadows: bool):
    G = mujoco.mjtGeom
    if floor:
        spec.add_texture(name="floor", type=mujoco.mjtTexture.mjTEXTURE_2D,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=256, height=256,
                         rgb1=[0.32, 0.34, 0.36], rgb2=[0.42, 0.44, 0.46])
        mat = spec.add_material(name="floor", texrepeat=[8, 8], reflectance=0.0)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor"
        spec.worldbody.add_geom(name="floor", type=G.mjGEOM_PLANE, size=[4, 4, 0.05],
                                material="floor", contype=0, conaffinity=0, group=0)
    spec.worldbody.add_light(name="sun", pos=[1.0, -1.0, 3.0], dir=[-0.3, 0.3, -1.0],
                             diffuse=[0.6, 0.6, 0.6], castshadow=bool(shadows))
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    W, H = int(camera.width), int(camera.height)
    cam = spec.worldbody.add_camera(name="camera", pos=camera.position,
                                    quat=mujoco_camera_quat(camera))
    cam.resolution = [W, H]
    cam.sensor_size = [W, H]  # one length unit per pixel
    cam.focal_length = [camera.fx, camera.fy]
    # MuJoCo's principal offset is measured from the image centre, (W - 1) / 2, (H - 1) / 2 in
    # OpenCV's pixel-centre coordinates, with the sign of a frustum shift (checked by the
    # test of the rendered projection against PinholeCamera.project)
    cam.principal_length = [0.5 * (W - 1) - camera.u0, 0.5 * (H - 1) - camera.v0]
    spec.visual.quality.offsamples = 0
    spec.visual.quality.shadowsize = 1024 if shadows else 0
    spec.visual.map.znear = 0.01
    spec.visual.global_.offwidth, spec.visual.global_.offheight = W, H


class SceneRenderer:
    """MuJoCo offscreen frames of ``robot`` and its ``marker`` from the TRUE ``camera``
    (module docstring).

    Args:
        robot: the true robot (its URDF and package folders give the visual geometry).
        camera: the TRUE camera, with ``width`` and ``height`` [px].
        marker: the marker on the end effector (:class:`~visadapt.vision.marker.Marker`).
        floor: draw the floor (z = 0); shadows: a shadow-casting light (slow).
        exposure_noise: relative std of a per-frame gain; pixel_noise: Gaussian noise [grey
            levels]; exposure: motion-blur exposure time [s] (0: none); seed: their seed.
        mesh_cell: the meshes' simplification cell [m] (:func:`simplified`; 0: as loaded).
    """

    def __init__(self, robot, camera, marker, *, floor: bool = True, shadows: bool = False,
                 exposure_noise: float = 0.0, pixel_noise: float = 0.0, exposure: float = 0.0,
                 seed: int = 0, mesh_cell: float = MESH_CELL):
        import pinocchio as pin

        if camera.width is None or camera.height is None:
            raise InputError("rendering needs the camera's image size (width, height)")
        for name, v in (("exposure_noise", exposure_noise), ("pixel_noise", pixel_noise),
                        ("exposure", exposure)):
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"render {name} must be >= 0, got {v!r}")
        self.mujoco = mujoco = _import_mujoco()
        self.robot, self.camera, self.marker = robot, camera, marker
        self.geometry = robot.geometry("visual")
        self._gdata = pin.GeometryData(self.geometry)
        self._data = robot.model.createData()
        spec = mujoco.MjSpec()
        spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
        for k, obj in enumerate(self.geometry.geometryObjects):
            _add_geometry(spec, mujoco, obj, k, mesh_cell)
        _add_marker(spec, mujoco, marker)
        _add_world(spec, mujoco, camera, floor, shadows)
        try:
            self.model = spec.compile()
        except ValueError as exc:
            raise InputError(f"MuJoCo could not build the scene of '{robot.name}': {exc}") from exc
        self.mj_data = mujoco.MjData(self.model)
        self.width, self.height = int(camera.width), int(camera.height)
        try:
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        except Exception as exc:  # mujoco.FatalError: no OpenGL context
            raise InputError("MuJoCo has no offscreen OpenGL here: set MUJOCO_GL=egl (or osmesa) "
                             f"before mujoco is first imported ({exc})") from None
        self.n_geometry = len(self.geometry.geometryObjects)
        self.marker_geom = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "marker")
        R = np.column_stack([marker.e_u, -marker.e_v, np.cross(marker.e_u, -marker.e_v)])
        self._plate = pin.SE3(R, np.asarray(marker.centre, float) - R[:, 2] * PLATE / 2)
        self.exposure_noise, self.pixel_noise = float(exposure_noise), float(pixel_noise)
        self.exposure, self.seed = float(exposure), seed
        self.reset()

    def reset(self) -> None:
        """Restart the noise generator."""
        self.rng = np.random.default_rng(self.seed)

    def close(self) -> None:
        """Free the offscreen context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def place(self, q) -> None:
        """Put every piece of the arm and the marker at configuration ``q`` [rad]."""
        import pinocchio as pin

        model, data, d = self.robot.model, self._data, self.mj_data
        q = np.asarray(q, dtype=float)
        pin.framesForwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, self.geometry, self._gdata)
        for k, M in enumerate(self._gdata.oMg):
            d.mocap_pos[k] = M.translation
            d.mocap_quat[k] = _quat(M.rotation)
        plate = data.oMf[self.robot.frame_id] * self._plate
        d.mocap_pos[self.n_geometry] = plate.translation
        d.mocap_quat[self.n_geometry] = _quat(plate.rotation)
        self.mujoco.mj_kinematics(self.model, d)
        self.mujoco.mj_camlight(self.model, d)

    def _shot(self, q) -> np.ndarray:
        self.place(q)
        self._renderer.update_scene(self.mj_data, camera="camera")
        return self._renderer.render()

    def render(self, q, dq=None, blur_px: float = 0.0) -> np.ndarray:
        """The grey frame (H, W) uint8 at configuration ``q`` [rad]; with an exposure and
        joint velocities ``dq`` [rad/s], blurred over the exposure by ``blur_px`` [px] of the
        marker's image motion (the number of renders averaged)."""
        n = 1
        if self.exposure > 0 and dq is not None and blur_px > 1.0:
            n = min(MAX_BLUR_SAMPLES, int(np.ceil(blur_px)))
        if n == 1:
            rgb = self._shot(q).astype(np.float32)
        else:
            robot = self.robot
            dq = np.asarray(dq, dtype=float)
            rgb = np.zeros((self.height, self.width, 3), np.float32)
            for s in np.linspace(-self.exposure, 0.0, n):
                rgb += self._shot(robot.configuration(robot.angles(q) + s * dq))
            rgb /= n
        grey = rgb @ np.array([0.299, 0.587, 0.114], np.float32)
        if self.exposure_noise > 0:
            grey *= max(0.0, 1.0 + self.rng.normal(0.0, self.exposure_noise))
        if self.pixel_noise > 0:
            grey += self.rng.normal(0.0, self.pixel_noise, grey.shape).astype(np.float32)
        return np.clip(grey + 0.5, 0, 255).astype(np.uint8)

    def hidden(self, q, corners_world: np.ndarray) -> bool:
        """Whether anything of the scene lies between the camera and one of the marker's
        corners (world points (4, 3) [m], pulled 1 mm inside): a ray cast per corner."""
        mujoco, m, d = self.mujoco, self.model, self.mj_data
        self.place(q)
        eye = np.asarray(self.camera.position, float)
        centre = corners_world.mean(axis=0)
        geomid = np.zeros(1, np.int32)
        for c in corners_world:
            target = c + 0.001 * (centre - c) / max(np.linalg.norm(centre - c), 1e-12)
            vec = target - eye
            dist = np.linalg.norm(vec)
            hit = mujoco.mj_ray(m, d, eye, vec / dist, None, 1, -1, geomid)
            if 0 <= hit < dist - 1e-4 and geomid[0] != self.marker_geom:
                return True
        return False
