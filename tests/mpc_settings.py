"""Tiny settings of the MPC algorithms so that tests run in seconds."""

from __future__ import annotations

from typing import Any

TINY: dict[str, Any] = dict(
    n_samples=32,
    n_elites=4,
    n_iterations=2,
    horizon=6,
    ensemble_size=3,
    n_model_elites=2,
    n_particles=2,
    learning_starts=40,
    update_interval=40,
    dynamics_epochs=2,
    dynamics_batch_size=64,
    cost_epochs=2,
    reward_epochs=2,
    model_batch_size=64,
    decoder_gradient_steps=2,
    decoder_batch_size=4,
    decoder_n_samples=16,
    decoder_n_elites=4,
    policy_kwargs=dict(dynamics_hidden=(32, 32), cost_hidden=(32,), reward_hidden=(32,), decoder_hidden=(32, 32)),
)

TINY_CDCEM: dict[str, Any] = {**TINY, "latent_horizon": 2}
