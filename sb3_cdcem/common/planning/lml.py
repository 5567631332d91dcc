"""The limited multi-label (LML) projection of Amos, Koltun and Kolter (2019).

``lml(x, k, tau)`` maps every row ``x`` (the last dimension of a tensor) to the point of the
open unit cube that sums to ``k``:

.. math::

    y^\\star = \\arg\\min_{0 < y < 1,\\ 1^\\top y = k} -(x/\\tau)^\\top y - H_b(y),
    \\qquad y^\\star_i = \\sigma(x_i / \\tau + \\nu),

with ``H_b`` the binary entropy and ``nu`` the one scalar per row that solves
``g(nu) = sum_i sigmoid(x_i / tau + nu) - k = 0``. ``tau -> 0`` gives the hard top-``k``
indicator, ``tau -> inf`` gives ``k / n`` everywhere. The differentiable CEM uses it for soft elite
weights.

How it is computed (details in ``docs/lml.md``):

* a start and a bracket valid for every ``n``: from the ``k``-th and ``(k+1)``-th largest entries
  (``nu_lo = -z_(k) - log(n - k)``, ``nu_hi = -z_(k+1) + log(k)`` for integer ``k``) for small or nearly
  hard problems; for large soft ones, the projection of a subsample of the columns as the start and the
  rows' extremes as the bracket (a ``topk`` over long rows costs more than the whole solve);
* safeguarded Newton on ``g`` (bisection whenever a step leaves the current bracket, which shrinks after
  every evaluation; an ``atanh`` step where ``g`` looks like the two exponential tails of a nearly hard
  projection), all rows at once, on scores centred near the threshold; large problems first run it in
  float32, the result comes from float64, and the last Newton step is taken on ``y`` itself
  (float32 inputs are solved to ``|sum - k| <= 1e-6`` and cast back; where the rounding would shift a row
  sum by more than its noise, some entries are rounded to their other neighbour);
* the backward pass is the closed form of implicit differentiation, never autograd through the
  iterations.
"""

from __future__ import annotations

import math
import numbers
import warnings
from collections.abc import Callable

import torch
from torch import Tensor, nn

__all__ = ["LML", "lml"]

# Off the CPU, a convergence check is a host sync: check only every few iterations there.
_CHECK_EVERY_ACCELERATOR = 3


def _check_inputs(x: Tensor, k: float, tau: float, eps: float | None, max_iter: int) -> None:
    """Raise ``ValueError`` with a fix for every bad argument (one host sync for the finiteness check)."""
    if not isinstance(x, Tensor):
        raise ValueError(f"lml: x must be a torch.Tensor, got {type(x).__name__}. Wrap it with torch.as_tensor(x).")
    if not x.is_floating_point():
        raise ValueError(f"lml: x must be a floating-point tensor, got dtype {x.dtype}. Convert it with x.float().")
    if x.dim() == 0:
        raise ValueError("lml: x must have at least one dimension (the projection runs over the last one); "
                         "got a 0-d tensor. Use x.reshape(1, -1) for a single row.")
    if isinstance(k, bool) or not isinstance(k, numbers.Real) or not math.isfinite(k) or k < 1:
        raise ValueError(f"lml: k must be a finite number >= 1 (the sum of each output row), got {k!r}. "
                         "Pass the number of elites, e.g. k=10; k >= n returns all ones.")
    if isinstance(tau, bool) or not isinstance(tau, numbers.Real) or not math.isfinite(tau) or tau <= 0:
        raise ValueError(f"lml: tau must be a finite temperature > 0, got {tau!r}. Use a small positive value "
                         "such as 1e-2 for a near-hard top-k and a large one for near-uniform weights.")
    if eps is not None and (isinstance(eps, bool) or not isinstance(eps, numbers.Real)
                            or not math.isfinite(eps) or eps <= 0):
        raise ValueError(f"lml: eps must be a finite tolerance > 0 on |sum(y) - k|, got {eps!r}. "
                         "Leave it as None for the default (1e-9 for float64 inputs, 1e-6 otherwise).")
    if isinstance(max_iter, bool) or not isinstance(max_iter, numbers.Integral) or max_iter < 1:
        raise ValueError(f"lml: max_iter must be an integer >= 1, got {max_iter!r}. The default (100) is ample.")
    # A sum is NaN/inf whenever an entry is (cheap, no temporary); only then look closer, since finite
    # entries can overflow the sum too.
    xd = x.detach()
    if x.numel() > 0 and not math.isfinite(float(xd.sum())) and not bool(torch.isfinite(xd).all()):
        raise ValueError("lml: x contains NaN or infinite values; the projection needs finite scores. "
                         "Check the upstream computation, or replace them first, e.g. with "
                         "torch.nan_to_num(x, nan=0.0, posinf=1e4, neginf=-1e4).")


def _newton(
    fill: Callable[[Tensor], Tensor],
    k: float,
    nu: Tensor,
    lo: Tensor,
    hi: Tensor,
    eps: float,
    max_iter: int,
    check_every: int,
    scratch: Tensor | None = None,
    noise: float = 0.0,
) -> tuple[Tensor, Tensor, Tensor, Tensor, bool, Tensor, Tensor]:
    """Safeguarded Newton on ``g(nu) = sum(sigmoid(z + nu)) - k``, all rows at once.

    Given a ``scratch`` array, the last Newton step is taken on ``y`` itself instead of a new evaluation:
    ``y + h delta`` with ``h = y (1 - y)`` and ``delta = -g / g'`` equals ``sigmoid(z + nu + delta)`` up to
    ``|g''| delta^2 / 2 <= g^2 / (2 g')`` on the row sum (``|g''| <= g'``). It is taken once that bound is
    under ``eps / 2`` on every row, and kept if the new exact residual is within ``eps``.

    :param fill: ``fill(nu)`` writes ``sigmoid(z + nu)`` (``... x N``) into a reused buffer and returns it
    :param k: target row sum
    :param nu: starting point, ``...``, inside ``[lo, hi]``
    :param lo: lower end of the bracket (``g(lo) <= 0``), ``...``
    :param hi: upper end of the bracket (``g(hi) >= 0``), ``...``
    :param eps: stop once ``|g| <= eps`` on every row
    :param max_iter: most evaluations of ``g``
    :param check_every: test for convergence (a host sync off the CPU) every this many evaluations
    :param scratch: an array like ``y`` for the step on ``y``, which is skipped without one (pass it only where
        ``fill`` computes in the precision of the result)
    :param noise: a bound on the relative rounding error of ``fill`` and the sum; an end of the bracket moves
        only where ``|g|`` exceeds ``noise * (N + g' |nu|)``, so that it stays a bracket of the exact ``g``
    :return: ``(nu, y, sum(y), |g|, converged, lo, hi)``; ``y`` (``... x N``) belongs to the returned ``nu``
    """
    on_cpu = nu.device.type == "cpu"
    for it in range(1, max_iter + 1):
        y = fill(nu)
        s = y.sum(-1)
        g = s - k
        res = g.abs()
        done = res <= eps
        check = it % check_every == 0 or it == max_iter
        if check and bool(done.all()):
            return nu, y, s, res, True, lo, hi
        # g'(nu) = sum y (1 - y) = sum y - |y|^2. Rounding can make it <= 0 on saturated rows: the Newton
        # step then leaves the bracket (or is NaN) and the safeguard bisects instead.
        dg = s - torch.linalg.vector_norm(y, dim=-1).square()
        ratio = g / dg
        if scratch is not None and check and bool((done | (g.square() <= eps * dg)).all()):
            delta = torch.where(done, 0.0, -ratio)
            h = torch.sub(y, torch.mul(y, y, out=scratch), out=scratch)
            y_new = torch.addcmul(y, h, delta.unsqueeze(-1), out=scratch)
            s_new = y_new.sum(-1)
            res_new = (s_new - k).abs()
            if bool((res_new <= eps).all()):
                return nu + delta, y.copy_(y_new), s_new, res_new, True, lo, hi
        if it == max_iter:
            break
        margin = noise * (y.shape[-1] + dg.abs() * nu.abs()) if noise else 0.0
        lo = torch.where(g < -margin, nu, lo)
        hi = torch.where(g > margin, nu, hi)
        # Near the root of a nearly hard projection, g = B e^nu - A e^-nu (the entries either side of the
        # threshold), and plain Newton moves nu by only about 1 per iteration. Where |g| < 1.5 g', step by
        # -atanh(g / g') instead (the Newton step to first order, and the exact root of that model), but no
        # farther than the one-sided model g e^-|delta| needs to bring |g| to eps / 4. (On the CPU, where the
        # test costs nothing, only when some row is that far from plain Newton's regime.)
        step = nu - ratio
        abs_ratio = ratio.abs()
        if not on_cpu or bool((abs_ratio > 0.25).any()):
            far = torch.log(4 * res / eps).clamp_(min=0.0)
            expo = torch.minimum(torch.atanh(abs_ratio.clamp(max=1.0)), far).mul_(-torch.sign(g))
            step = torch.where(abs_ratio < 1.5, nu + expo, step)
        inside = (lo < step) & (step < hi)  # False for NaN steps too; a step onto an end bisects
        nu = torch.where(done, nu, torch.where(inside, step, torch.lerp(lo, hi, 0.5)))
    return nu, y, s, res, False, lo, hi


# Problems with at least this many entries, in rows of at least 2 * _SUBSAMPLE, start from a subsample and
# a float32 pre-phase. Below that the cost is per operation rather than per entry, and the order statistics
# give the tightest start.
_LARGE = 1 << 15
_SUBSAMPLE = 128
# ... and whose scores span at most this many temperatures: the subsample's threshold is then within a few
# units of z of the row's, where Newton is fast. Wider rows are nearly hard projections, whose root is pinned
# between two neighbouring order statistics.
_SOFT_SPREAD = 64.0
_F32_ITERS = 30
# Bound on the relative error of a float32 evaluation of g: the scores' and nu's rounding, sigmoid's error
# and the float32 sum's (docs/lml.md).
_F32_NOISE = 32 * torch.finfo(torch.float32).eps


def _sigmoid_fill(z: Tensor, buf: Tensor) -> Callable[[Tensor], Tensor]:
    """The ``fill`` of :func:`_newton`: ``fill(nu)`` writes ``sigmoid(z + nu)`` (``z``'s dtype) into ``buf``.

    :param z: centred scores ``... x N``
    :param buf: output buffer like ``z``
    """

    def fill(nu: Tensor) -> Tensor:
        return torch.add(z, nu.to(z.dtype).unsqueeze(-1), out=buf).sigmoid_()

    return fill


def _order_stats(x: Tensor, j: int) -> tuple[Tensor, Tensor]:
    """The ``j``-th and ``(j+1)``-th largest entries of every row (``1 <= j < N``), each ``...``, ties counted."""
    n = x.shape[-1]
    if j + 1 <= n - j + 1:
        top = torch.topk(x, j + 1, dim=-1, sorted=False).values  # the j+1 largest; x_(j+1) is their minimum
        low = top.amin(-1, keepdim=True)
        is_low = top == low
        second = top.masked_fill(is_low, math.inf).amin(-1)
        low = low.squeeze(-1)
        return torch.where(is_low.sum(-1) >= 2, low, second), low
    bottom = torch.topk(x, n - j + 1, dim=-1, largest=False, sorted=False).values  # x_(j) is their maximum
    high = bottom.amax(-1, keepdim=True)
    is_high = bottom == high
    second = bottom.masked_fill(is_high, -math.inf).amax(-1)
    high = high.squeeze(-1)
    return high, torch.where(is_high.sum(-1) >= 2, high, second)


def _order_stat_start(x: Tensor, k: float, tau: float) -> tuple[Tensor, Tensor, Tensor]:
    """Centre ``x_(j)`` (``j = floor(k)``) and the bracket from ``x_(j)`` and ``x_(j+1)``, float64, each ``...``."""
    n = x.shape[-1]
    j = math.floor(k)  # 1 <= j < n
    x_j, x_j1 = _order_stats(x, j)
    centre = x_j.to(torch.float64)
    gap = (centre - x_j1.to(torch.float64)) / tau  # z_(j) - z_(j+1) >= 0
    lo = torch.full_like(gap, math.log((k - j + 1) / (n - k)))
    return centre, lo, gap + math.log(k / (j + 1 - k))


def _min_max_bracket(z_max: Tensor, z_min: Tensor, k: float, n: int) -> tuple[Tensor, Tensor]:
    """A bracket of the root valid for every ``n`` and real ``0 < k < n``, each ``...``.

    Every term of ``g`` is at most ``sigmoid(z_max + nu)`` and at least ``sigmoid(z_min + nu)``, so
    ``g(logit(k / n) - z_max) <= 0 <= g(logit(k / n) - z_min)``.
    """
    logit = math.log(k / (n - k))
    return logit - z_max, logit - z_min


def _subsample_start(
    x: Tensor, k: float, tau: float, x_max: Tensor, x_min: Tensor, check_every: int
) -> tuple[Tensor, Tensor, Tensor]:
    """Centre from the projection of every ``s``-th column, and the min/max bracket, float64, each ``...``.

    The subsample (``s = N // 128``, ``k`` scaled to its length) is solved in float32 to a loose tolerance, at
    ``1 / s`` of the cost of a full evaluation per iteration; its root ``nu_s`` on scores centred at the row
    mean gives the centre ``mean - tau nu_s``, at which ``nu = 0`` is close to the full row's root.
    """
    f64 = torch.float64
    n = x.shape[-1]
    stride = n // _SUBSAMPLE
    mean = x.mean(-1, dtype=f64)
    sub = x[..., ::stride]
    n_s = sub.shape[-1]
    k_s = k * n_s / n
    z_s = ((sub.to(f64) - mean.unsqueeze(-1)) / tau).to(torch.float32)
    lo, hi = _min_max_bracket(z_s.amax(-1).to(f64), z_s.amin(-1).to(f64), k_s, n_s)
    nu0 = torch.full_like(mean, math.log(k_s / (n_s - k_s))).clamp_(lo, hi)
    fill = _sigmoid_fill(z_s, torch.empty_like(z_s))
    # A loose tolerance: the subsample's root differs from the full row's by its sampling error anyway.
    nu = _newton(fill, k_s, nu0, lo, hi, 1e-3 * k_s, 30, check_every)[0]
    centre = mean - tau * nu
    lo, hi = _min_max_bracket((x_max - centre) / tau, (x_min - centre) / tau, k, n)
    return centre, lo, hi


def _centred(x: Tensor, centre: Tensor, tau: float, out: Tensor) -> Tensor:
    """``(x - centre) / tau`` in float64 into ``out``, ``... x N`` (the subtraction is exact for float32 ``x``)."""
    z = out.copy_(x)
    z.sub_(centre.unsqueeze(-1))
    return z.div_(tau) if tau != 1.0 else z


def _lml_forward(x: Tensor, k: float, tau: float, eps: float | None, max_iter: int) -> Tensor:
    """Solve the projection (no autograd). ``x`` is ``... x N``; returns ``y`` with the dtype of ``x``."""
    n = x.shape[-1]
    if k >= n or x.numel() == 0:
        return torch.ones_like(x)
    f64 = torch.float64
    check_every = 1 if x.device.type == "cpu" else _CHECK_EVERY_ACCELERATOR
    tol = (1e-9 if x.dtype == f64 else 1e-6) if eps is None else eps
    # Scores centred near the root's threshold, z = (x - centre) / tau, so that nu = O(log n) at the root:
    # float64 then resolves it finely even when |x / tau| is huge.
    large = x.numel() >= _LARGE and n >= 2 * _SUBSAMPLE
    if large:
        x_max, x_min = x.amax(-1).to(f64), x.amin(-1).to(f64)
        large = bool((x_max - x_min <= _SOFT_SPREAD * tau).all())
    if large:
        centre, lo, hi = _subsample_start(x, k, tau, x_max, x_min, check_every)
        nu = torch.zeros_like(centre).clamp_(lo, hi)
    else:
        centre, lo, hi = _order_stat_start(x, k, tau)
        nu = 0.5 * (lo + hi)
    # One workspace for the centred scores and a scratch array. Fresh large temporaries are costly on the CPU
    # (memory the allocator returned to the OS faults in again page by page), so nothing else of this size
    # is allocated but y and the output.
    work = torch.empty((2, *x.shape), dtype=f64, device=x.device)
    z = _centred(x, centre, tau, out=work[0])
    scratch = work[1]
    if large:
        # Float32 evaluations cost a third of float64 ones. They bring nu to |g| <= ~1e-3 and shrink the
        # bracket wherever their rounding cannot have flipped the sign of g; one float64 evaluation and the
        # Newton step taken on y itself (see _newton) then finish the solve. The float32 scores and values
        # live in the scratch array's memory.
        z32, buf32 = scratch.view(-1).view(torch.float32).view(2, *x.shape).unbind(0)
        z32.copy_(z)
        fill32 = _sigmoid_fill(z32, buf32)
        # (A float32 sum near k resolves no better than a few ulps of k.)
        tol32 = max(tol, 1e-3, 16 * torch.finfo(torch.float32).eps * k)
        nu, *_, lo, hi = _newton(fill32, k, nu, lo, hi, tol32, min(_F32_ITERS, max_iter), check_every,
                                 noise=_F32_NOISE)
    fill64 = _sigmoid_fill(z, torch.empty_like(z))
    nu, y, s, res, ok, *_ = _newton(fill64, k, nu, lo, hi, tol, max_iter, check_every, scratch)
    if not ok:
        warnings.warn(
            f"lml: the solve for nu stopped after max_iter={max_iter} iterations with max |sum(y) - k| = "
            f"{float(res.max()):.3g} > eps={tol:.3g}; the result may be slightly off. Increase max_iter or eps.",
            RuntimeWarning,
            stacklevel=5,
        )
    if x.dtype == f64:
        return y
    out = y.to(x.dtype)
    # Rounding to a low precision moves each entry by up to half an ulp, and the errors can add up in one
    # direction (identical entries; entries within half an ulp of 1, which all round to exactly 1). Where the
    # sum of the rounded row is off by more than the rounding noise (std <= ulp sqrt(n / 12)), round some
    # entries to their other float neighbour instead (still within one ulp of the exact value).
    out_tol = max(tol, torch.finfo(x.dtype).eps * math.sqrt(n))
    if n * torch.finfo(x.dtype).eps / 2 > out_tol:  # else even the worst-case total rounding error is harmless
        r = (k - s) - z.copy_(out).sub_(y).sum(-1)  # k - sum(out), exact in float64 (z's memory is the scratch)
        fix = r.abs() > out_tol
        if bool(fix.any()):
            out = _rebalance(out, y, r, fix)
    return out


def _rebalance(out: Tensor, y: Tensor, r: Tensor, rows: Tensor) -> Tensor:
    """Re-round entries of ``out`` (``... x N``, low precision) so that each selected row sums closer to ``k``.

    An entry moves to its next float towards the missing mass ``r = k - sum(out)`` (``...``) only if the exact
    value ``y`` (float64) lies between the two floats, so every entry stays a faithful rounding of ``y``.
    Entries are taken in index order until their gains add up to ``|r|`` (within half a gain).
    """
    up = (r > 0).unsqueeze(-1)
    moved = torch.nextafter(out, torch.where(up, 2.0, -1.0).to(out.dtype).expand_as(out))
    out64, moved64 = out.double(), moved.double()
    candidate = torch.where(up, out64 <= y, out64 >= y) & (moved64 >= 0) & (moved64 <= 1) & rows.unsqueeze(-1)
    gain = torch.where(candidate, (moved64 - out64).abs(), 0.0)
    take = candidate & (gain.cumsum(-1) - 0.5 * gain < r.abs().unsqueeze(-1))
    return torch.where(take, moved, out)


def _lml_vjp(y: Tensor, grad_y: Tensor, tau: float) -> Tensor:
    """Vector-Jacobian product of the projection, ``... x N``.

    With ``h = y (1 - y)``: ``dx = h * (g - (h . g) / sum(h)) / tau``; rows with ``sum(h) = 0``
    (saturated, or ``k >= n``) get a zero gradient instead of NaN.
    """
    h = y * (1 - y)
    h_sum = h.sum(-1, keepdim=True)
    hg = (h * grad_y).sum(-1, keepdim=True)
    # hg is 0 wherever h_sum is 0 (h >= 0), so a safe denominator of 1 gives a zero correction there.
    coef = hg / torch.where(h_sum > 0, h_sum, torch.ones_like(h_sum))
    grad_x = h * (grad_y - coef)
    return grad_x / tau if tau != 1.0 else grad_x


class _LMLFunction(torch.autograd.Function):
    """The projection as an autograd function with the implicit-differentiation backward."""

    @staticmethod
    def forward(ctx, x: Tensor, k: float, tau: float, eps: float | None, max_iter: int) -> Tensor:  # type: ignore[override]
        y = _lml_forward(x.detach(), k, tau, eps, max_iter)
        ctx.save_for_backward(y)
        ctx.tau = tau
        return y

    @staticmethod
    def backward(ctx, grad_y: Tensor) -> tuple[Tensor | None, None, None, None, None]:  # type: ignore[override]
        (y,) = ctx.saved_tensors
        grad_x = _lml_vjp(y, grad_y, ctx.tau) if ctx.needs_input_grad[0] else None
        return grad_x, None, None, None, None


def lml(x: Tensor, k: int | float, tau: float = 1.0, *, eps: float | None = None, max_iter: int = 100) -> Tensor:
    """Project every row of ``x`` (its last dimension) onto ``{0 < y < 1, sum(y) = k}``.

    ``y_i = sigmoid(x_i / tau + nu)`` with one ``nu`` per row chosen so that the row sums to ``k``:
    a soft, differentiable top-``k`` indicator (hard top-``k`` as ``tau -> 0``, ``k / n`` everywhere
    as ``tau -> inf``). The gradient is the closed form of implicit differentiation,
    ``dx = h * (g - (h . g) / sum(h)) / tau`` with ``h = y (1 - y)``.

    Edge cases: ``k >= n`` returns all ones with a zero gradient; a non-integer ``k >= 1`` is
    allowed (the row sums to that real number); rows saturated in float32 (``h = 0`` everywhere)
    get a zero gradient, not NaN. One host sync checks ``x`` for NaN/inf, and the solver checks
    convergence every iteration on the CPU and every few iterations on an accelerator.

    :param x: scores, ``... x N`` (any leading batch dimensions), floating point, finite; any device
    :param k: target sum of each row (e.g. the number of elites), a real number ``>= 1``
    :param tau: temperature ``> 0``; the projection is applied to ``x / tau``
    :param eps: tolerance on ``|sum(y) - k|`` of the internal float64 solve; default ``1e-9`` for
        float64 inputs and ``1e-6`` otherwise (the float32 output then sums to ``k`` within about
        ``1e-6 + 1e-7 sqrt(n)``: the rounding of the result to float32)
    :param max_iter: most Newton/bisection iterations; a ``RuntimeWarning`` says so if the tolerance
        was not reached by then (typically 3-6 are needed)
    :return: ``y``, same shape, dtype and device as ``x``, entries in ``[0, 1]`` (strictly inside
        unless rounded), each row summing to ``min(k, N)``
    :raises ValueError: for ``k < 1``, ``tau <= 0``, a NaN/inf entry in ``x``, a non-float ``x``,
        or a bad ``eps``/``max_iter``
    """
    _check_inputs(x, k, tau, eps, max_iter)
    return _LMLFunction.apply(x, float(k), float(tau), None if eps is None else float(eps), int(max_iter))


class LML(nn.Module):
    """The LML projection as a module: ``LML(k, tau)(x) == lml(x, k, tau)`` over the last dimension.

    :param k: target sum of each row, a real number ``>= 1``
    :param tau: temperature ``> 0``
    :param eps: tolerance on ``|sum(y) - k|`` (``None``: the dtype's default, see :func:`lml`)
    :param max_iter: most iterations of the solver
    """

    def __init__(self, k: int | float, tau: float = 1.0, *, eps: float | None = None, max_iter: int = 100) -> None:
        super().__init__()
        # Validate the scalar settings now, with a dummy finite row.
        _check_inputs(torch.zeros(1), k, tau, eps, max_iter)
        self.k = k
        self.tau = tau
        self.eps = eps
        self.max_iter = max_iter

    def forward(self, x: Tensor) -> Tensor:
        """:param x: scores, ``... x N``
        :return: the projection, ``... x N``
        """
        return lml(x, self.k, self.tau, eps=self.eps, max_iter=self.max_iter)

    def extra_repr(self) -> str:
        return f"k={self.k}, tau={self.tau}"
