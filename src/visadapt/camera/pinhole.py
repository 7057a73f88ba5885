"""Pinhole camera fixed in the robot base frame (eq. 1).

A base-frame point r [m] maps to camera coordinates p_c = R r + t, and to the image point
x [px] by

.. math::  [x; 1] = \\frac{1}{z} H [r; 1],\\quad H = [D\\; b] = K [R\\; t],\\quad
           z = d_3^T r + b_3 \\quad (eq. 1)

with K = [[fx, skew, u0], [0, fy, v0], [0, 0, 1]]. The image velocity is
``xdot = N(x) rdot / z`` with the depth-independent interaction matrix
``N(x) = Dbar - x d3^T`` (eq. 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError, PointBehindCamera, as_matrix, as_vector


def _check_rotation(R: np.ndarray, name: str) -> np.ndarray:
    R = as_matrix(R, name, (3, 3))
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise InputError(f"'{name}' must be a rotation matrix (orthonormal, det +1)")
    return R


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """A pinhole camera with its pose in the robot base frame.

    Attributes:
        fx, fy: focal lengths [px].
        u0, v0: principal point [px].
        skew: skew coefficient [px].
        rotation: R, base-frame vectors to camera-frame vectors (p_c = R r + t).
        translation: t [m], so the camera centre in the base frame is -R^T t.
        width, height: image size [px] (None: unbounded image plane).
    """

    fx: float
    fy: float
    u0: float = 0.0
    v0: float = 0.0
    skew: float = 0.0
    rotation: np.ndarray = None  # type: ignore[assignment]
    translation: np.ndarray = None  # type: ignore[assignment]
    width: float | None = None
    height: float | None = None

    def __post_init__(self):
        for nm in ("fx", "fy", "u0", "v0", "skew"):
            v = float(getattr(self, nm))
            if not np.isfinite(v):
                raise InputError(f"camera '{nm}' must be finite, got {v}")
            object.__setattr__(self, nm, v)
        if self.fx == 0 or self.fy == 0:
            raise InputError("camera focal lengths fx, fy must be nonzero")
        R = np.eye(3) if self.rotation is None else self.rotation
        t = np.zeros(3) if self.translation is None else self.translation
        object.__setattr__(self, "rotation", _check_rotation(R, "rotation"))
        object.__setattr__(self, "translation", as_vector(t, "translation", 3).copy())

    # -- constructors ---------------------------------------------------------------------------
    @classmethod
    def look_at(
        cls,
        eye,
        target,
        up=(0.0, 0.0, 1.0),
        fx: float = 800.0,
        fy: float | None = None,
        u0: float | None = None,
        v0: float | None = None,
        width: float | None = 640,
        height: float | None = 480,
        skew: float = 0.0,
    ) -> PinholeCamera:
        """Camera at ``eye`` [m] looking at ``target`` [m], image v axis pointing along -up.

        The camera z axis points from eye to target, x to the right of the image, y down.
        The principal point defaults to the image centre.
        """
        eye = as_vector(eye, "eye", 3)
        target = as_vector(target, "target", 3)
        zc = target - eye
        if np.linalg.norm(zc) < 1e-9:
            raise InputError("camera eye and target coincide")
        zc = zc / np.linalg.norm(zc)
        up = as_vector(up, "up", 3)
        xc = np.cross(zc, up)
        if np.linalg.norm(xc) < 1e-9:
            raise InputError("camera 'up' is parallel to the viewing direction")
        xc /= np.linalg.norm(xc)
        yc = np.cross(zc, xc)
        R = np.vstack([xc, yc, zc])  # rows: camera axes in base coordinates
        return cls(
            fx=fx,
            fy=fx if fy is None else fy,
            u0=(width / 2 if width else 0.0) if u0 is None else u0,
            v0=(height / 2 if height else 0.0) if v0 is None else v0,
            skew=skew,
            rotation=R,
            translation=-R @ eye,
            width=width,
            height=height,
        )

    # -- matrices of eq. 1 ----------------------------------------------------------------------
    @property
    def K(self) -> np.ndarray:
        """Intrinsic matrix [px]."""
        return np.array([[self.fx, self.skew, self.u0], [0.0, self.fy, self.v0], [0.0, 0.0, 1.0]])

    @property
    def H(self) -> np.ndarray:
        """Perspective projection matrix H = [D b] = K [R t] (3x4), eq. 1."""
        return self.K @ np.hstack([self.rotation, self.translation[:, None]])

    @property
    def D(self) -> np.ndarray:
        """D = K R, the first three columns of H (3x3) [px; third row dimensionless]."""
        return self.H[:, :3]

    @property
    def b(self) -> np.ndarray:
        """b = K t, the last column of H (3,) [px m; third entry m]."""
        return self.H[:, 3]

    @property
    def position(self) -> np.ndarray:
        """Camera centre in the base frame [m]."""
        return -self.rotation.T @ self.translation

    # -- projection -----------------------------------------------------------------------------
    def depth(self, r) -> np.ndarray:
        """Depth z = d3^T r + b3 [m] of base-frame point(s) r ``(3,)`` or ``(N, 3)``."""
        r = np.asarray(r, dtype=float)
        return r @ self.rotation[2] + self.translation[2]

    def project(self, r, check: bool = True) -> np.ndarray:
        """Image point(s) x [px] of base-frame point(s) r [m]: ``(3,) -> (2,)``, ``(N,3) -> (N,2)``.

        Raises:
            PointBehindCamera: a point has depth <= 0 (unless ``check=False``).
        """
        r = np.asarray(r, dtype=float)
        pts = np.atleast_2d(r)
        h = pts @ self.H[:, :3].T + self.H[:, 3]
        if check:
            bad = np.flatnonzero(h[:, 2] <= 0)
            if bad.size:
                raise PointBehindCamera(h[bad[0], 2], int(bad[0]))
        x = h[:, :2] / h[:, 2:3]
        return x[0] if r.ndim == 1 else x

    def interaction_matrix(self, x) -> np.ndarray:
        """Depth-independent interaction matrix N(x) = Dbar - x d3^T (2x3), eq. 4."""
        x = as_vector(x, "x", 2)
        D = self.D
        return D[:2] - np.outer(x, D[2])

    def in_image(self, x, margin: float = 0.0) -> np.ndarray:
        """Whether image point(s) ``(..., 2)`` [px] lie inside the image shrunk by ``margin``
        [px] on every side (always True if unbounded)."""
        x = np.asarray(x, dtype=float)
        if self.width is None or self.height is None:
            return np.ones(x.shape[:-1], dtype=bool)
        return (
            (x[..., 0] >= margin)
            & (x[..., 0] <= self.width - margin)
            & (x[..., 1] >= margin)
            & (x[..., 1] <= self.height - margin)
        )

    def perturbed(self, rng: np.random.Generator, intrinsics: float = 0.2, position: float = 0.05,
                  angle_deg: float = 5.0) -> PinholeCamera:
        """A wrongly calibrated copy: intrinsics scaled by ``1 ± intrinsics`` (random sign),
        principal point shifted by the same fraction of the focal length, camera centre moved
        by ``position`` [m] and rotated by ``angle_deg`` about a random axis."""
        def scale():
            return 1.0 + intrinsics * rng.choice([-1.0, 1.0])

        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        ang = np.deg2rad(angle_deg)
        S = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        dR = np.eye(3) + np.sin(ang) * S + (1 - np.cos(ang)) * S @ S
        R = dR @ self.rotation
        d = rng.normal(size=3)
        centre = self.position + position * d / np.linalg.norm(d)
        return PinholeCamera(
            fx=self.fx * scale(), fy=self.fy * scale(),
            u0=self.u0 + intrinsics * self.fx * rng.uniform(-0.5, 0.5),
            v0=self.v0 + intrinsics * self.fy * rng.uniform(-0.5, 0.5),
            skew=self.skew, rotation=R, translation=-R @ centre,
            width=self.width, height=self.height,
        )
