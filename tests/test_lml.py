"""Tests of the LML projection ``sb3_cdcem.common.planning.lml``."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch
from scipy.optimize import brentq
from scipy.special import expit

from sb3_cdcem.common.planning.lml import LML, lml


def _scores(*shape: int, scale: float = 1.0, seed: int = 0, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return (torch.randn(*shape, generator=gen, dtype=torch.float64) * scale).to(dtype)


def _brute_force(x: np.ndarray, k: float, tau: float) -> np.ndarray:
    """Float64 solution of the KKT condition, one row at a time with Brent's method (the test oracle)."""
    out = np.empty_like(x, dtype=np.float64)
    for i, row in enumerate(np.asarray(x, dtype=np.float64).reshape(-1, x.shape[-1])):
        z = row / tau
        a, b = -z.max() - 60.0, -z.min() + 60.0

        def g(nu: float, z: np.ndarray = z) -> float:
            return float(expit(z + nu).sum() - k)

        nu = brentq(g, a, b, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=500)
        out.reshape(-1, x.shape[-1])[i] = expit(z + nu)
    return out


# --- gradients -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "shape, k, tau",
    [((5,), 2, 1.0), ((3, 7), 3, 0.7), ((2, 3, 6), 2.5, 2.5), ((4, 12), 1, 0.3), ((2, 9), 8, 1.0)],
)
def test_gradcheck_float64(shape: tuple[int, ...], k: float, tau: float) -> None:
    x = _scores(*shape, seed=1).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda t: lml(t, k, tau), (x,), eps=1e-6, atol=1e-7, rtol=1e-5)


def test_gradgradcheck_float64() -> None:
    x = _scores(3, 6, seed=2).requires_grad_(True)
    assert torch.autograd.gradgradcheck(lambda t: lml(t, 2, 0.8), (x,), eps=1e-6, atol=1e-6, rtol=1e-4)


@pytest.mark.parametrize("tau", [1.0, 0.4])
def test_backward_matches_explicit_jacobian(tau: float) -> None:
    x = _scores(6, seed=3)
    y = lml(x, 2, tau)
    h = y * (1 - y)
    expected = (torch.diag(h) - torch.outer(h, h) / h.sum()) / tau  # dy/dx, symmetric
    jac = torch.autograd.functional.jacobian(lambda t: lml(t, 2, tau), x)
    torch.testing.assert_close(jac, expected, rtol=1e-10, atol=1e-12)
    # A vector-Jacobian product through backward agrees as well.
    gy = _scores(6, seed=4)
    xg = x.clone().requires_grad_(True)
    lml(xg, 2, tau).backward(gy)
    torch.testing.assert_close(xg.grad, expected.T @ gy, rtol=1e-10, atol=1e-12)


# --- the constraint and the solution ------------------------------------------------------------------------

_SWEEP = sorted({(n, k) for n in (2, 3, 10, 500, 1100, 5000, 100_000) for k in (1, n // 2, n - 1) if 1 <= k < n})


@pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-6), (torch.float32, 1e-4)])
@pytest.mark.parametrize("n, k", _SWEEP)
def test_row_sums_equal_k(n: int, k: int, dtype: torch.dtype, tol: float) -> None:
    rows = 2 if n >= 5000 else 4
    x = torch.cat([_scores(rows, n, scale=s, seed=n + k, dtype=dtype) for s in (0.1, 3.0, 300.0)])
    y = lml(x, k, 1.0)
    assert y.dtype == dtype and y.shape == x.shape
    assert torch.all((y >= 0) & (y <= 1))
    err = (y.double().sum(-1) - k).abs().max().item()
    assert err <= tol, f"n={n}, k={k}, {dtype}: max |sum - k| = {err:.3g}"


@pytest.mark.parametrize(
    "n, k, tau, scale", [(7, 3, 1.0, 1.0), (50, 10, 0.1, 1.0), (2000, 300, 1.0, 2.0), (1500, 2.5, 0.5, 1.0),
                         (40, 39.5, 2.0, 5.0), (300, 30, 1.0, 1000.0)],
)
def test_agrees_with_brute_force_kkt_solution(n: int, k: float, tau: float, scale: float) -> None:
    x = _scores(3, n, scale=scale, seed=n)
    expected = _brute_force(x.numpy(), k, tau)
    torch.testing.assert_close(lml(x, k, tau), torch.from_numpy(expected), rtol=0, atol=1e-9)
    torch.testing.assert_close(lml(x.float(), k, tau).double(), torch.from_numpy(expected), rtol=0, atol=2e-6)


@pytest.mark.parametrize("tau, large", [(1.0, True), (0.01, False)])
def test_large_problems_agree_with_brute_force(monkeypatch: pytest.MonkeyPatch, tau: float, large: bool) -> None:
    # 20 x 2,000 entries take the subsample start and the float32 pre-phase while the scores span less than
    # 64 temperatures, and the order statistics' start when they span more (a nearly hard projection).
    import sb3_cdcem.common.planning.lml as lml_module

    calls = []
    start = lml_module._subsample_start
    monkeypatch.setattr(lml_module, "_subsample_start", lambda *a: calls.append(1) or start(*a))
    x = _scores(20, 2_000, scale=2.0, seed=11)
    expected = torch.from_numpy(_brute_force(x.numpy(), 300, tau))
    torch.testing.assert_close(lml(x, 300, tau), expected, rtol=0, atol=1e-9)
    x32 = x.float()  # compared with the exact solution for its own, rounded, scores
    y = lml(x32, 300, tau)
    expected = torch.from_numpy(_brute_force(x32.double().numpy(), 300, tau))
    torch.testing.assert_close(y.double(), expected, rtol=0, atol=1e-6)
    assert (y.double().sum(-1) - 300).abs().max().item() <= 1e-5
    assert len(calls) == (2 if large else 0)


def test_small_tau_gives_hard_top_k() -> None:
    n, k = 40, 7
    x = torch.stack([torch.randperm(n, generator=torch.Generator().manual_seed(s)).double() for s in range(5)])
    hard = torch.zeros_like(x).scatter_(-1, x.topk(k, dim=-1).indices, 1.0)
    # The exact solution is within e^-50 of the indicator here; the solver stops within its tolerance on the sum.
    for dtype, tol in ((torch.float64, 1e-9), (torch.float32, 1e-6)):
        y = lml(x.to(dtype), k, 1e-2)
        torch.testing.assert_close(y, hard.to(dtype), rtol=0, atol=tol)
    y = lml(_scores(5, n, seed=6), k, 1e-9)  # random gaps, tiny temperature
    hard = torch.zeros_like(y).scatter_(-1, _scores(5, n, seed=6).topk(k, dim=-1).indices, 1.0)
    torch.testing.assert_close(y, hard, rtol=0, atol=1e-6)


def test_large_tau_tends_to_k_over_n() -> None:
    # The mean of a row is k / n and sigmoid is 1/4-Lipschitz, so |y_i - k/n| <= range(x) / (4 tau).
    x = _scores(4, 100, scale=3.0, seed=7)
    bound = (x.amax(-1) - x.amin(-1)).max().item() / 4
    for dtype in (torch.float64, torch.float32):
        for tau in (1e2, 1e4, 1e6):
            dev = (lml(x.to(dtype), 30, tau).double() - 0.3).abs().max().item()
            assert dev <= bound / tau + (1e-6 if dtype == torch.float32 else 1e-12), (dtype, tau, dev)


def test_invariances_and_shapes() -> None:
    x = _scores(2, 3, 4, 20, seed=8)
    y = lml(x, 5, 0.5)
    assert y.shape == x.shape
    torch.testing.assert_close(y, lml(x / 0.5, 5, 1.0), rtol=0, atol=1e-10)  # applies to x / tau
    torch.testing.assert_close(y, lml(x + 1234.5, 5, 0.5), rtol=0, atol=1e-9)  # shift of a row
    torch.testing.assert_close(y.reshape(-1, 20), lml(x.reshape(-1, 20), 5, 0.5))  # rows independent
    perm = torch.randperm(20, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(lml(x[..., perm], 5, 0.5), y[..., perm])  # permutation equivariant
    xt = _scores(20, 6, seed=18, dtype=torch.float32).T  # non-contiguous rows
    torch.testing.assert_close(lml(xt, 5, 0.5), lml(xt.contiguous(), 5, 0.5))


def test_large_offset_and_scale_keep_accuracy() -> None:
    # Centring keeps nu small, so float64 resolves the sum even when |x / tau| is ~1e6.
    base = _scores(3, 20_000, scale=0.01, seed=9)
    for dtype, tol in ((torch.float64, 1e-6), (torch.float32, 1e-4)):
        x = (1e4 + base).to(dtype)
        y = lml(x, 2_000, 0.01)
        assert (y.double().sum(-1) - 2_000).abs().max().item() <= tol


@pytest.mark.parametrize("n, k", [(100_000, 30_000), (100_000, 99_999), (2_000, 600)])
def test_float32_rounding_does_not_bias_row_sums(n: int, k: int) -> None:
    # Identical entries all round the same way (k / n = 0.3 is not a float32), and entries within half an ulp
    # of 1 all round to 1: the row sums would be off by up to n * ulp / 2 without the re-rounding.
    x = torch.cat([torch.zeros(1, n), _scores(1, n, scale=3.0, seed=n + 1, dtype=torch.float32)])
    y = lml(x, k, 1.0)
    assert (y.double().sum(-1) - k).abs().max().item() <= 1e-5
    # The float64 solve to the same tolerance is the exact value the float32 output rounds (same operations).
    exact = lml(x.double(), k, 1.0, eps=1e-6)
    ulp = torch.nextafter(y, torch.full_like(y, 2.0)) - y
    assert torch.all((y.double() - exact).abs() <= ulp.double())  # still a faithful rounding


def test_non_integer_k() -> None:
    x = _scores(3, 9, seed=10)
    for k in (1.0, 1.5, 4.25, 8.9):
        y = lml(x, k, 1.0)
        torch.testing.assert_close(y.sum(-1), torch.full((3,), k, dtype=torch.float64), rtol=0, atol=1e-9)


# --- edge cases -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n, k", [(5, 5), (5, 9), (1, 1), (3, 3.5)])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_k_at_least_n_gives_ones_and_zero_gradient(n: int, k: float, dtype: torch.dtype) -> None:
    x = _scores(2, n, seed=11, dtype=dtype).requires_grad_(True)
    y = lml(x, k, 0.5)
    assert torch.equal(y, torch.ones_like(y))
    y.backward(torch.randn_like(y))
    assert torch.equal(x.grad, torch.zeros_like(x))


def test_saturated_float32_rows_give_finite_gradients() -> None:
    sat = torch.tensor([1e4, -1e4, -1e4, 1e4, -1e4, -1e4], dtype=torch.float32)
    normal = _scores(6, seed=12, dtype=torch.float32)
    x = torch.stack([sat, normal]).requires_grad_(True)
    gy = _scores(2, 6, seed=13, dtype=torch.float32)
    y = lml(x, 2, 1.0)
    torch.testing.assert_close(y[0], torch.tensor([1.0, 0, 0, 1, 0, 0]))
    y.backward(gy)
    assert torch.all(torch.isfinite(x.grad))
    assert torch.equal(x.grad[0], torch.zeros(6))
    # The other row's gradient is unaffected: compare with float64.
    x64 = x.detach()[1:].double().requires_grad_(True)
    lml(x64, 2, 1.0).backward(gy[1:].double())
    torch.testing.assert_close(x.grad[1:].double(), x64.grad, rtol=1e-4, atol=1e-6)


def test_empty_inputs() -> None:
    assert lml(torch.empty(0, 5), 2).shape == (0, 5)
    assert lml(torch.empty(3, 0), 2).shape == (3, 0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"k": 0}, "k must be"), ({"k": 0.5}, "k must be"), ({"k": -3}, "k must be"), ({"k": float("nan")}, "k must"),
        ({"tau": 0.0}, "tau must be"), ({"tau": -1.0}, "tau must be"), ({"tau": float("inf")}, "tau must be"),
        ({"eps": 0.0}, "eps must be"), ({"max_iter": 0}, "max_iter must be"),
    ],
)
def test_bad_arguments_raise(kwargs: dict, match: str) -> None:
    args = {"k": 2, "tau": 1.0} | kwargs
    k, tau = args.pop("k"), args.pop("tau")
    with pytest.raises(ValueError, match=match):
        lml(_scores(2, 5), k, tau, **args)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_input_raises(bad: float) -> None:
    x = _scores(2, 5)
    x[1, 3] = bad
    with pytest.raises(ValueError, match="NaN or infinite"):
        lml(x, 2)
    with pytest.raises(ValueError, match="floating-point"):
        lml(torch.arange(5), 2)
    with pytest.raises(ValueError, match="at least one dimension"):
        lml(torch.tensor(1.0), 1)


def test_non_convergence_warns() -> None:
    x = _scores(4, 50, scale=5.0, seed=14)
    with pytest.warns(RuntimeWarning, match="max_iter=1"):
        lml(x, 10, 1.0, max_iter=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lml(x, 10, 1.0)  # the defaults converge silently


def test_module_matches_function() -> None:
    x = _scores(3, 30, seed=15)
    layer = LML(k=4, tau=0.5)
    torch.testing.assert_close(layer(x), lml(x, 4, 0.5))
    assert layer.k == 4 and layer.tau == 0.5 and "k=4" in repr(layer)
    with pytest.raises(ValueError, match="tau must be"):
        LML(k=4, tau=0.0)


def test_float32_and_half_match_float64() -> None:
    # Both are solved in float64 internally, so they agree with the float64 answer up to the output rounding.
    x = _scores(64, 1000, scale=2.0, seed=16)
    torch.testing.assert_close(lml(x.float(), 100, 0.7).double(), lml(x, 100, 0.7), rtol=0, atol=1e-6)
    assert math.isclose(float(lml(x.half(), 100, 0.7).double().sum(-1).mean()), 100.0, abs_tol=0.5)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu() -> None:
    x = _scores(8, 700, scale=2.0, seed=17, dtype=torch.float32)
    xc = x.cuda().requires_grad_(True)
    y = lml(xc, 70, 0.5)
    assert y.device == xc.device
    torch.testing.assert_close(y.cpu(), lml(x, 70, 0.5), rtol=0, atol=1e-5)
    y.backward(torch.ones_like(y) + torch.arange(700, device="cuda"))
    assert torch.all(torch.isfinite(xc.grad))
