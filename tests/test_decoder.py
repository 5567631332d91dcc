"""Tests of the action decoders."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_cdcem.common.planning.decoder import ActionDecoder, IdentityDecoder

LOW = np.array([-1.0, 0.0], dtype=np.float32)
HIGH = np.array([1.0, 100.0], dtype=np.float32)


def test_action_decoder_shapes_bounds_and_gradients() -> None:
    th.manual_seed(0)
    dec = ActionDecoder(4, 2, 24, LOW, HIGH)
    assert dec.latent_dim == 8
    z = th.randn(3, 5, 8, requires_grad=True)
    actions = dec(z)
    assert actions.shape == (3, 5, 24, 2)
    # Gradients reach z and the parameters.
    actions.sum().backward()
    assert z.grad is not None and z.grad.abs().sum() > 0
    assert all(p.grad is not None for p in dec.parameters())
    # Saturated inputs still stay strictly inside the bounds.
    with th.no_grad():
        dec.net[-1].weight.mul_(1e4)
    extreme = dec(th.randn(100, 8) * 100)
    low, high = th.as_tensor(LOW), th.as_tensor(HIGH)
    assert (extreme > low).all() and (extreme < high).all()
    assert (extreme[..., 1] > 99.9).any() and (extreme[..., 0] < -0.999).any()  # it does reach near the bounds


def test_action_decoder_reference_and_trainable() -> None:
    th.manual_seed(0)
    dec = ActionDecoder(2, 2, 3, LOW, HIGH, hidden_sizes=(16,), activation=th.nn.Tanh, hold_gain=0.0)
    z = th.randn(7, 4)
    h = th.tanh(z @ dec.net[0].weight.T + dec.net[0].bias) @ dec.net[2].weight.T + dec.net[2].bias
    expected = th.tensor([0.0, 50.0]) + th.tensor([1.0, 50.0]) * (1 - 1e-6) * th.tanh(h).reshape(7, 3, 2)
    th.testing.assert_close(dec(z), expected)
    # It can fit a target action sequence inside the bounds.
    target = th.tensor([[0.5, 20.0], [-0.5, 80.0], [0.0, 50.0]])
    opt = th.optim.Adam(dec.parameters(), lr=1e-2)
    for _ in range(300):
        loss = (((dec(z) - target) / th.tensor([1.0, 50.0])) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 1e-3


def test_untrained_decoder_is_the_held_coarse_plan() -> None:
    dec = ActionDecoder(2, 2, 5, LOW, HIGH, hidden_sizes=(16,))
    z = th.tensor([[0.5, -0.2, -1.0, 0.3]])
    # Latent step 0 covers actions 0-2 (floor(t * 2 / 5) = 0, 0, 0, 1, 1), latent step 1 the rest.
    coarse = th.tensor([[0.5, -0.2]] * 3 + [[-1.0, 0.3]] * 2)
    expected = th.tensor([0.0, 50.0]) + th.tensor([1.0, 50.0]) * (1 - 1e-6) * th.tanh(2.0 * coarse)
    th.testing.assert_close(dec(z)[0], expected)
    # Training moves away from it: the last layer gets a gradient.
    dec(z).sum().backward()
    assert dec.net[-1].weight.grad.abs().sum() > 0


def test_identity_decoder() -> None:
    dec = IdentityDecoder(None, 2, 3, LOW, HIGH)
    assert dec.latent_dim == 6 and list(dec.parameters()) == []
    z = th.tensor([[0.5, 20.0, -3.0, 150.0, 1.0, -1.0]], requires_grad=True)
    out = dec(z)
    th.testing.assert_close(out, th.tensor([[[0.5, 20.0], [-1.0, 100.0], [1.0, 0.0]]]))
    out.sum().backward()
    th.testing.assert_close(z.grad, th.tensor([[1.0, 1.0, 0.0, 0.0, 1.0, 0.0]]))
    assert IdentityDecoder(3, 2, 3, LOW, HIGH)(z.detach().double()).dtype == th.float64


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="latent_horizon"):
        IdentityDecoder(4, 2, 24, LOW, HIGH)
    with pytest.raises(ValueError, match="bounds"):
        ActionDecoder(4, 2, 24, HIGH, LOW)
    with pytest.raises(ValueError, match="entries"):
        ActionDecoder(4, 3, 24, LOW, HIGH)
    with pytest.raises(ValueError, match="bounds"):
        IdentityDecoder(None, 2, 3, np.array([-np.inf, 0.0]), HIGH)
    with pytest.raises(ValueError, match="latent_dim"):
        ActionDecoder(4, 2, 24, LOW, HIGH)(th.zeros(3, 7))
    with pytest.raises(ValueError, match="latent_dim"):
        IdentityDecoder(None, 2, 3, LOW, HIGH)(th.zeros(5))
