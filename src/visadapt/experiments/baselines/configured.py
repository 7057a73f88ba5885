"""The paper's three laws as their own baselines: adaptation off, or the true parameters.

* **frozen** (``Gamma_z = Gamma_perp = Gamma_d = 0``): the initial estimates are kept; eqs.
  22-23 with a wrong but fixed model. Theorem 1's proof no longer applies (the estimation
  error terms ``Y Da`` of eq. 27 are not cancelled); what remains is the robustness of the
  feedback alone: a bounded tracking error that grows with the model error.
* **calibrated** (the true ``a_z, a_z_perp, a_d`` and the gains zero): the certainty-equivalent
  law with a perfect model, an upper bound of what adaptation can reach (``Da = 0``, so eq. 27
  gives ``z (dDx + alpha Dx) = 0`` up to the dynamics' transient ``J* s``).

Both are the unchanged :class:`~visadapt.laws.Controller` classes with other
arguments; nothing of the laws is rewritten. The robust mode of a scenario, if on, stays on.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ...errors import InputError
from ...laws import CONTROLLERS, Gains

VARIANTS = ("frozen", "calibrated")


def adaptation_off(gains: Gains) -> Gains:
    """``gains`` with ``Gamma_d = Gamma_z = Gamma_perp = 0`` (feedback gains unchanged)."""
    return replace(gains, Gamma_d=0.0, Gamma_z=0.0, Gamma_perp=0.0)


def configured(kind: str, variant: str, image, dynamics, gains: Gains, *, a_z_hat, a_zperp_hat,
               a_d_hat, a_z, a_zperp, a_d, **options):
    """One of the paper's laws (``kind`` a key of :data:`~visadapt.laws.CONTROLLERS`)
    with adaptation off (``variant="frozen"``: from the initial estimates; ``"calibrated"``:
    from the true parameters a_z, a_zperp, a_d). ``options`` go to the controller
    (``robust=``, ``backend=``, ...). The controller's ``name`` is ``"<kind>-<variant>"``.
    """
    if kind not in CONTROLLERS:
        raise InputError(f"unknown controller '{kind}'; valid: {', '.join(CONTROLLERS)}")
    if variant not in VARIANTS:
        raise InputError(f"unknown variant '{variant}'; valid: {', '.join(VARIANTS)}")
    cls = CONTROLLERS[kind]
    if variant == "calibrated":
        a_z_hat, a_zperp_hat, a_d_hat = a_z, a_zperp, a_d
    kw = dict(gains=adaptation_off(gains), a_z_hat=np.asarray(a_z_hat, float),
              a_zperp_hat=np.asarray(a_zperp_hat, float))
    if cls.uses_dynamics:
        kw.update(dynamics=dynamics, a_d_hat=np.asarray(a_d_hat, float))
    kw.update(options)
    ctrl = cls(image, **kw)
    ctrl.name = f"{kind}-{variant}"
    return ctrl
