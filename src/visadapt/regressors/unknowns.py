"""What is unknown: affine parameterisations of the camera matrix H and of the arm's translations.

The feature position is linear in the translations of the joint placements (architecture §1):
``r_k(q) = W_k(q) theta`` with ``theta`` stacking one 3-vector per *block*: the placement
translation of every joint on the end-effector chain, then one offset per feature point
(end-effector frame placement plus the point's offset). Joint axes and constant rotations are
known; translations may be unknown.

Both H (3x4) and theta (n_blocks x 3) are written as affine functions of named unknowns,

.. math::  H(p) = H_0 + \\sum_k p_k H_k, \\qquad \\theta(t) = \\theta_0 + \\sum_m t_m \\Theta_m,

either *generic* (every entry of H, every nonzero translation entry unknown) or *declared*
(the user states what is known: camera rotation, square pixels, principal point, known
translation entries, which link lengths are uncertain), or given directly by the user
(:class:`AffineParameterization`). :class:`visadapt.regressors.image.ImageRegressor` turns
the products of these unknowns into the paper's a_z and a_z_perp (Property 1, eqs. 7-10).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .._numerics.rank import RANK_RTOL
from ..camera.pinhole import PinholeCamera
from ..errors import InvalidParameterization
from ..model.robot import RobotModel

AXES = "xyz"


@dataclass(frozen=True, eq=False)
class AffineParameterization:
    """``value(p) = offset + sum_k p[k] * basis[k]`` with named unknowns ``p``.

    Attributes:
        names: one name per unknown.
        offset: the known part (an array of any shape S).
        basis: ``(len(names), *S)``.
    """

    names: tuple[str, ...]
    offset: np.ndarray
    basis: np.ndarray

    def __post_init__(self):
        offset = np.asarray(self.offset, dtype=float)
        basis = np.asarray(self.basis, dtype=float).reshape((len(self.names), *offset.shape))
        if len(set(self.names)) != len(self.names):
            raise InvalidParameterization(f"duplicate parameter names in {self.names}")
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "offset", offset)
        object.__setattr__(self, "basis", basis)

    @property
    def size(self) -> int:
        """Number of unknown coordinates (``len(names)``)."""
        return len(self.names)

    def value(self, p) -> np.ndarray:
        """The parameterised quantity for the unknowns ``p``."""
        p = np.asarray(p, dtype=float)
        if p.shape != (self.size,):
            raise InvalidParameterization(f"expected {self.size} values for {self.names}, got {p.shape}")
        return self.offset + np.tensordot(p, self.basis, axes=1)

    def coordinates(self, value, what: str = "value", rtol: float = 1e-9) -> np.ndarray:
        """Unknowns ``p`` with ``value(p) == value`` (least squares, residual checked
        against ``rtol``, a dimensionless tolerance relative to ``|value|``).

        Raises:
            InvalidParameterization: ``value`` differs from the declared known part (e.g. an
                estimated camera whose rotation is not the declared known rotation).
        """
        value = np.asarray(value, dtype=float)
        if value.shape != self.offset.shape:
            raise InvalidParameterization(
                f"{what} must have shape {self.offset.shape}, got {value.shape}"
            )
        rhs = (value - self.offset).ravel()
        if self.size == 0:
            p = np.zeros(0)
            resid = rhs
        else:
            B = self.basis.reshape(self.size, -1).T
            p, *_ = np.linalg.lstsq(B, rhs, rcond=RANK_RTOL)  # rank by a threshold, no raise
            resid = rhs - B @ p
        scale = max(1.0, float(np.abs(value).max(initial=0.0)))
        if np.abs(resid).max(initial=0.0) > rtol * scale:
            bad = np.unravel_index(int(np.abs(resid).argmax()), value.shape)
            raise InvalidParameterization(
                f"{what} is not representable in this parameterisation: entry {tuple(map(int, bad))} "
                f"differs from the declared known part by {resid.reshape(value.shape)[bad]:.3g}"
            )
        return p

    def renamed(self, mapping: Mapping[str, str]) -> AffineParameterization:
        """Copy with some unknowns renamed (e.g. ``{"b3": "d_C"}``)."""
        unknown = set(mapping) - set(self.names)
        if unknown:
            raise InvalidParameterization(f"cannot rename {sorted(unknown)}: not in {self.names}")
        return AffineParameterization(
            tuple(mapping.get(n, n) for n in self.names), self.offset, self.basis
        )


# -- camera -----------------------------------------------------------------------------------


def camera_generic(camera: PinholeCamera | None = None) -> AffineParameterization:
    """Every one of the 12 entries of H unknown (names ``H[i,j]``, zero-based)."""
    del camera
    names = tuple(f"H[{i},{j}]" for i in range(3) for j in range(4))
    return AffineParameterization(names, np.zeros((3, 4)), np.eye(12).reshape(12, 3, 4))


_INTRINSIC_SLOTS = {"fx": [(0, 0)], "fy": [(1, 1)], "f": [(0, 0), (1, 1)], "skew": [(0, 1)],
                    "u0": [(0, 2)], "v0": [(1, 2)]}


def camera_declared(
    camera: PinholeCamera,
    rotation_known: bool = True,
    square_pixels: bool = False,
    principal_point_known: bool = False,
    skew_known: bool = True,
    known_b: Sequence[int] = (),
) -> AffineParameterization:
    """A camera with declared structure; known quantities take the values of ``camera``.

    With ``rotation_known``, D = K R: the unknowns are intrinsics (``f`` if
    ``square_pixels`` else ``fx``, ``fy``; ``u0``, ``v0`` unless ``principal_point_known``;
    ``skew`` unless ``skew_known``), which enter D linearly through the known R. Otherwise the
    nine entries of D are unknown (``D[i,j]``). The translation column b = K t is unknown entry
    by entry (``b1``, ``b2``, ``b3``) except the (zero-based) indices in ``known_b``.

    Note that d3 (third row of D) is then known: the depth is linear in the translations and
    b3 only, as in the paper.
    """
    R = camera.rotation
    K = camera.K
    H_true = camera.H
    names: list[str] = []
    basis: list[np.ndarray] = []
    offset = np.zeros((3, 4))
    if rotation_known:
        if square_pixels and not np.isclose(camera.fx, camera.fy):
            raise InvalidParameterization(
                f"square_pixels declared but the camera has fx = {camera.fx} != fy = {camera.fy}"
            )
        unknown = ["f"] if square_pixels else ["fx", "fy"]
        if not principal_point_known:
            unknown += ["u0", "v0"]
        if not skew_known:
            unknown += ["skew"]
        K_known = K.copy()
        for nm in unknown:
            E = np.zeros((3, 3))
            for i, j in _INTRINSIC_SLOTS[nm]:
                E[i, j] = 1.0
                K_known[i, j] = 0.0
            names.append(nm)
            B = np.zeros((3, 4))
            B[:, :3] = E @ R
            basis.append(B)
        offset[:, :3] = K_known @ R
    else:
        for i in range(3):
            for j in range(3):
                B = np.zeros((3, 4))
                B[i, j] = 1.0
                names.append(f"D[{i},{j}]")
                basis.append(B)
    for i in range(3):
        if i in known_b:
            offset[i, 3] = H_true[i, 3]
        else:
            B = np.zeros((3, 4))
            B[i, 3] = 1.0
            names.append(f"b{i + 1}")
            basis.append(B)
    return AffineParameterization(tuple(names), offset, np.array(basis).reshape(len(names), 3, 4))


# -- kinematics -------------------------------------------------------------------------------


@dataclass(frozen=True)
class TranslationBlock:
    """One 3-vector of theta: a joint placement translation or a feature offset.

    Attributes:
        name: joint name, or the feature's name.
        rotation_joint: index of the joint whose world rotation multiplies this vector
            (the parent joint for a placement; the end-effector joint for a feature).
        vector: its value in the URDF [m], expressed in that joint's frame.
    """

    name: str
    rotation_joint: int
    vector: np.ndarray


def translation_blocks(robot: RobotModel) -> tuple[TranslationBlock, ...]:
    """The blocks of theta: chain joint placements (base to tip), then the feature points."""
    model = robot.model
    blocks = [
        TranslationBlock(model.names[j], int(model.parents[j]),
                         np.array(model.jointPlacements[j].translation))
        for j in robot.chain
    ]
    placement = model.frames[robot.frame_id].placement
    for k, c in enumerate(robot.features):
        nm = robot.ee_frame if robot.n_features == 1 else f"{robot.ee_frame}[{k}]"
        blocks.append(
            TranslationBlock(nm, robot.ee_joint, placement.translation + placement.rotation @ c)
        )
    return tuple(blocks)


def robot_translations(robot: RobotModel) -> np.ndarray:
    """theta of ``robot``: ``(n_blocks, 3)`` [m]."""
    return np.array([b.vector for b in translation_blocks(robot)])


def _entry(blocks, spec: str) -> list[tuple[int, int]]:
    """Parse ``"joint3.x"`` (one entry) or ``"joint3"`` (its nonzero entries)."""
    names = [b.name for b in blocks]
    base, _, axis = spec.rpartition(".") if spec.rpartition(".")[2] in AXES else (spec, "", "")
    if base not in names:
        raise InvalidParameterization(
            f"'{spec}': no translation block named '{base}'; blocks: {names} "
            "(use 'name' or 'name.x|y|z')"
        )
    b = names.index(base)
    if axis:
        return [(b, AXES.index(axis))]
    return [(b, a) for a in range(3) if abs(blocks[b].vector[a]) > 1e-12]


def kinematics_declared(
    robot: RobotModel, uncertain: Sequence[str] | Mapping[str, str] = ()
) -> AffineParameterization:
    """Translations with the listed entries unknown, the rest known (URDF values).

    Args:
        uncertain: entries as ``"joint.x"`` or ``"joint"`` (all its nonzero entries), where a
            name is a chain joint or the end-effector frame (the feature offset); a mapping
            ``{"l2": "joint3.x"}`` also names the unknowns.
    """
    blocks = translation_blocks(robot)
    theta0 = robot_translations(robot)
    if isinstance(uncertain, Mapping):
        items = [(nm, _entry(blocks, spec)) for nm, spec in uncertain.items()]
        for nm, entries in items:
            if len(entries) != 1:
                raise InvalidParameterization(f"'{nm}' must name a single entry like 'joint.x'")
    else:
        items = []
        for spec in uncertain:
            for b, a in _entry(blocks, spec):
                items.append((f"{blocks[b].name}.{AXES[a]}", [(b, a)]))
    names, basis = [], []
    offset = theta0.copy()
    for nm, [(b, a)] in items:
        B = np.zeros_like(theta0)
        B[b, a] = 1.0
        offset[b, a] = 0.0
        names.append(nm)
        basis.append(B)
    return AffineParameterization(
        tuple(names), offset, np.array(basis).reshape(len(names), *theta0.shape)
    )


def kinematics_generic(robot: RobotModel) -> AffineParameterization:
    """Every nonzero translation entry of the chain and of the feature offsets unknown."""
    return kinematics_declared(robot, [b.name for b in translation_blocks(robot)])


def kinematics_known(robot: RobotModel) -> AffineParameterization:
    """Kinematics calibrated: no unknown translations."""
    return kinematics_declared(robot, ())
