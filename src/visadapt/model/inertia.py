"""Is a URDF's inertia usable by the torque laws? (a positive-definite mass matrix)"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import NoUsableInertia


def inertia_problem(robot) -> NoUsableInertia | None:
    """Why ``robot``'s inertias cannot drive a torque plant, or None.

    The joint-space mass matrix M(q) [kg m^2] must be positive definite: it is checked at the
    neutral and four seeded random configurations (smallest eigenvalue above 1e-9 of the
    largest and above 1e-12 kg m^2). The error names the moving links without mass or with a
    singular rotational inertia (or, if all have both, the links moved by the joint that
    carries no inertia).
    """
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(0)
    worst = None
    for q in [robot.neutral()] + [robot.random_configuration(rng) for _ in range(4)]:
        M = pin.crba(model, data, q)
        M = 0.5 * (M + M.T)
        if not np.all(np.isfinite(M)):
            worst = np.ones(model.nv)
            break
        w, V = np.linalg.eigh(M)
        if not w[0] > max(1e-9 * w[-1], 1e-12):
            worst = V[:, 0]
            break
    if worst is None:
        return None
    bodies = {}
    for f in model.frames:
        if str(f.type).endswith("BODY") and f.parentJoint > 0:
            bodies.setdefault(int(f.parentJoint), f.name)
    bad = []
    for j in range(1, model.njoints):
        inertia = model.inertias[j]
        rot = np.linalg.eigvalsh(0.5 * (inertia.inertia + inertia.inertia.T))
        if not (inertia.mass > 0 and rot[0] > 0):
            bad.append(bodies.get(j, model.names[j]))
    if bad:
        return NoUsableInertia(bad, "some moving links have no mass or a singular inertia")
    idx = [j for j in range(1, model.njoints) if np.abs(worst[model.joints[j].idx_v]).max() > 0.3]
    return NoUsableInertia([bodies.get(j, model.names[j]) for j in idx],
                           "the mass matrix is singular (a joint moves no inertia)")
