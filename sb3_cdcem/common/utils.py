"""Numerical utilities: the conjugate-gradient solver of CPO's trust-region step."""

from __future__ import annotations

from collections.abc import Callable

import torch as th


def conjugate_gradient(
    matvec: Callable[[th.Tensor], th.Tensor], rhs: th.Tensor, iters: int = 15, residual_tol: float = 1e-10
) -> th.Tensor:
    """Approximately solve ``H x = rhs`` for symmetric positive-definite ``H`` given only ``v -> H v``.

    :param matvec: the product ``v -> H v`` (shape ``P -> P``)
    :param rhs: right-hand side, shape ``P``
    :param iters: maximum number of iterations
    :param residual_tol: stop when the squared residual norm falls below this
    :return: ``x``, shape ``P``
    """
    x = th.zeros_like(rhs)
    r = rhs.clone()
    p = rhs.clone()
    rr = th.dot(r, r)
    for _ in range(iters):
        if float(rr) < residual_tol:
            break
        hp = matvec(p)
        alpha = rr / (th.dot(p, hp) + 1e-12)
        x = x + alpha * p
        r = r - alpha * hp
        rr_new = th.dot(r, r)
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x
