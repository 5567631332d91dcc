"""Fanger's predicted mean vote (PMV), ISO 7730 / ASHRAE 55, vectorised with numpy.

The clothing surface temperature solves the heat balance of the clothed body by Newton's method
from the start of ISO 7730 Annex D, run on whole arrays at once: :func:`pmv` (numpy) iterates until every
element has converged, :func:`pmv_torch` (tensors) takes a fixed number of steps, for planners that score
predicted states. Both run the same code.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th

MET_W_M2 = 58.15
"""One met in W/m2."""
CLO_M2K_W = 0.155
"""One clo in m2 K/W."""


def saturation_pressure_pa(t: np.ndarray) -> np.ndarray:
    """Saturation vapour pressure of water [Pa] (the formula ISO 7730 uses).

    :param t: temperature [C], any shape
    :return: same shape
    """
    return 1000.0 * np.exp(16.6536 - 4030.183 / (t + 235.0))


def _pmv(xp: Any, inputs: list[Any], max_iter: int, tol: float | None) -> Any:
    """PMV on numpy arrays (``xp = numpy``) or torch tensors (``xp = torch``).

    ``inputs`` are ``ta, tr, vr, rh, met, clo, wme`` as in :func:`pmv`, all arrays or all tensors.

    The clothing surface temperature ``x = (t_cl + 273) / 100`` solves the heat balance of ISO 7730
    ``F(x) = (100 + p3 h_c) x - p5 - p4 h_c + p2 x^4 = 0`` with ``h_c = max(h_forced, 2.38 |100 x - T_a|^0.25)``;
    ISO 7730 Annex D iterates a damped fixed point, we take Newton steps from the same start (``F`` is increasing
    and smooth but for the kink of the max). ``tol=None`` takes exactly ``max_iter`` steps (batched and
    differentiable); else it stops once every element moved by at most ``tol`` and raises if that takes more
    than ``max_iter`` steps.
    """
    ta, tr, vr, rh, met, clo, wme = inputs
    pa = rh * 10.0 * xp.exp(16.6536 - 4030.183 / (ta + 235.0))  # water vapour pressure [Pa]
    icl = CLO_M2K_W * clo
    m = met * MET_W_M2
    mw = m - wme * MET_W_M2
    fcl = xp.where(icl <= 0.078, 1.0 + 1.29 * icl, 1.05 + 0.645 * icl)
    hcf = 12.1 * xp.sqrt(vr)  # forced convection
    taa = ta + 273.0
    tra4 = ((tr + 273.0) / 100.0) ** 2
    tra4 = tra4 * tra4
    p1 = icl * fcl
    p2 = p1 * 3.96
    p3 = p1 * 100.0
    p4 = p1 * taa
    p5 = 308.7 - 0.028 * mw + p2 * tra4
    x = (taa + (35.5 - ta) / (3.5 * icl + 0.1)) / 100.0

    def convection(x: Any) -> tuple[Any, Any]:
        hn = 2.38 * xp.sqrt(xp.sqrt(abs(100.0 * x - taa) + 1e-30))  # natural convection
        natural = hn > hcf
        return xp.where(natural, hn, hcf), natural

    for _ in range(max_iter):
        hc, natural = convection(x)
        x3 = x * x * x
        f = (100.0 + p3 * hc) * x - p5 - p4 * hc + p2 * x3 * x
        # d/dx of p1 (100 x - T_a) h_n(x) is p1 * 100 * 1.25 h_n on the natural branch; of p1 100 x h_f, p1 100 h_f.
        step = f / (100.0 + p3 * xp.where(natural, 1.25 * hc, hc) + 4.0 * p2 * x3)
        x = x - step
        if tol is not None and float(abs(step).max()) <= tol:
            break
    else:
        if tol is not None:
            raise ValueError("PMV clothing temperature did not converge: check that the inputs are physical "
                             "(temperatures in C, humidity in %, air speed in m/s, met and clo > 0).")
    hc, _ = convection(x)
    tcl = 100.0 * x - 273.0
    hl1 = 3.05e-3 * (5733.0 - 6.99 * mw - pa)  # skin diffusion
    hl2 = xp.where(mw > MET_W_M2, 0.42 * (mw - MET_W_M2), 0.0 * mw)  # sweating
    hl3 = 1.7e-5 * m * (5867.0 - pa)  # latent respiration
    hl4 = 0.0014 * m * (34.0 - ta)  # dry respiration
    x2 = x * x
    hl5 = 3.96 * fcl * (x2 * x2 - tra4)  # radiation
    hl6 = fcl * hc * (tcl - ta)  # convection
    ts = 0.303 * xp.exp(-0.036 * m) + 0.028
    return ts * (mw - hl1 - hl2 - hl3 - hl4 - hl5 - hl6)


def pmv(ta: np.ndarray | float, tr: np.ndarray | float, vr: np.ndarray | float, rh: np.ndarray | float,
        met: np.ndarray | float, clo: np.ndarray | float, wme: np.ndarray | float = 0.0,
        tol: float = 1.5e-5, max_iter: int = 200) -> np.ndarray:
    """Predicted mean vote of ISO 7730 (all inputs broadcast together).

    :param ta: air temperature [C]
    :param tr: mean radiant temperature [C]
    :param vr: relative air speed [m/s]
    :param rh: relative humidity [%]
    :param met: metabolic rate [met]
    :param clo: clothing insulation [clo]
    :param wme: external work [met]
    :param tol: convergence tolerance of the clothing surface temperature (in units of 100 K)
    :param max_iter: iteration limit
    :return: PMV, array of the broadcast shape
    :raises ValueError: when the iteration does not converge (inputs far outside any physical range)
    """
    arrays = [np.asarray(v, dtype=np.float64) for v in (ta, tr, vr, rh, met, clo, wme)]
    return np.asarray(_pmv(np, arrays, max_iter, tol))  # every input enters the result: the broadcast shape


def pmv_torch(ta: th.Tensor, tr: th.Tensor, vr: th.Tensor | float, rh: th.Tensor, met: th.Tensor | float,
              clo: th.Tensor | float, wme: float = 0.0, n_iter: int = 4) -> th.Tensor:
    """Predicted mean vote of ISO 7730 on tensors (all inputs broadcast together), as :func:`pmv`.

    A fixed number of Newton steps, with no data-dependent stopping, keeps it batched and differentiable. Four
    steps agree with :func:`pmv` run to convergence within 1e-8 (float64; five within 1e-11) for air and radiant
    temperatures of 10-40 C, humidity 10-95 %, 0.3-1.5 clo and 1-2 met (``tests/test_comfort.py``).

    :param ta: air temperature [C], e.g. ``B x Z`` (batch x zones)
    :param tr: mean radiant temperature [C]
    :param vr: relative air speed [m/s]
    :param rh: relative humidity [%]
    :param met: metabolic rate [met]
    :param clo: clothing insulation [clo]
    :param wme: external work [met]
    :param n_iter: Newton steps on the clothing surface temperature
    :return: PMV, tensor of the broadcast shape and of ``ta``'s dtype
    """
    tensors = [th.as_tensor(v, dtype=ta.dtype, device=ta.device) for v in (ta, tr, vr, rh, met, clo, wme)]
    return _pmv(th, tensors, n_iter, None)


def ppd(pmv_value: np.ndarray) -> np.ndarray:
    """Predicted percentage dissatisfied [%] from the PMV.

    :param pmv_value: PMV, any shape
    :return: same shape
    """
    return 100.0 - 95.0 * np.exp(-0.03353 * pmv_value ** 4 - 0.2179 * pmv_value ** 2)


def dynamic_clothing(t_out_6am: np.ndarray | float) -> np.ndarray:
    """Clothing insulation [clo] predicted from the outdoor air temperature at 06:00.

    The dynamic predictive clothing model of Schiavon and Lee (2013, Building and Environment 59,
    250-260), which ASHRAE 55 accepts for mechanically conditioned offices in place of a fixed
    value: 1.0 clo below -5 C, ``0.818 - 0.0364 t`` from -5 to 5 C, ``10 ** (-0.1635 - 0.0066 t)``
    from 5 to 26 C and 0.46 clo above (continuous at every joint). A cool summer morning gives
    about 0.6 clo, a warm one 0.46-0.5.

    :param t_out_6am: outdoor dry bulb at 06:00 of the day [C], any shape
    :return: same shape
    """
    t = np.asarray(t_out_6am, dtype=np.float64)
    return np.where(t < -5.0, 1.0,
                    np.where(t < 5.0, 0.818 - 0.0364 * t,
                             np.where(t < 26.0, 10.0 ** (-0.1635 - 0.0066 * t), 0.46)))
