"""Every setting of MPCCDCEM and MPCCEM is checked by the constructor, before any env step; one default per setting."""

from __future__ import annotations

import inspect
import math
import re
from dataclasses import fields
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from mpc_settings import TINY, TINY_CDCEM

from sb3_cdcem import MPCCDCEM, MPCCEM
from sb3_cdcem.common.mpc.base import BaseMPC
from sb3_cdcem.common.planning.cem import CEMConfig

NAN, INF = math.nan, math.inf
ALGOS = [(MPCCDCEM, TINY_CDCEM), (MPCCEM, TINY)]
PLANNER_KEYS = ("n_samples", "n_elites", "n_iterations", "kappa", "alpha", "constraint_mode", "cost_threshold",
                "momentum", "feasibility_opinion", "feasibility_margin")


class _CountingEnv(gym.Env):
    """A valid env that counts its resets and steps (the constructor must fail before either)."""

    def __init__(self) -> None:
        self.action_space = spaces.Box(-1, 1, (2,), np.float32)
        self.observation_space = spaces.Box(-10, 10, (3,), np.float32)
        self.calls = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.calls += 1
        return np.zeros(3, np.float32), {}

    def step(self, action):
        self.calls += 1
        return np.zeros(3, np.float32), 0.0, False, False, {"cost": 0.0}


# (parameter, bad value, extra settings). TINY: n_samples 32, horizon 6, ensemble_size 3, n_model_elites 2,
# n_particles 2, decoder_n_samples 16.
BAD: list[tuple[str, Any, dict[str, Any]]] = [
    ("learning_rate", 0.0, {}), ("learning_rate", -1e-4, {}), ("learning_rate", NAN, {}), ("learning_rate", "x", {}),
    ("n_samples", 0, {}), ("n_samples", 32.0, {}), ("n_samples", True, {}),
    ("n_elites", 0, {}), ("n_elites", 33, {}), ("n_elites", 2.5, {}),
    ("n_iterations", 0, {}), ("n_iterations", None, {}),
    ("kappa", -1.0, {}), ("kappa", NAN, {}), ("kappa", INF, {}),
    ("alpha", -0.1, {}), ("alpha", 1.5, {}), ("alpha", NAN, {}),
    ("constraint_mode", "hardest", {}), ("constraint_mode", None, {}),
    ("cost_threshold", NAN, {}), ("cost_threshold", INF, {}), ("cost_threshold", -INF, {}),
    ("momentum", 1.0, {}), ("momentum", -0.1, {}), ("momentum", NAN, {}),
    ("horizon", 0, {}), ("horizon", 6.0, {}),
    ("latent_horizon", 0, {}), ("latent_horizon", 7, {}), ("latent_horizon", 2.0, {}),
    ("init_std", 0.0, {}), ("init_std", -0.5, {}), ("init_std", INF, {}),
    ("warm_start", "shifted", {}),
    ("ensemble_size", 0, {}), ("ensemble_size", 3.0, {}),
    ("n_model_elites", 0, {}), ("n_model_elites", 4, {}),
    ("n_particles", 0, {}), ("n_particles", 3, {}),  # 3 is no multiple of n_model_elites=2 with "tsinf"
    ("propagation", "ts2", {}),
    ("cost_aggregation", "min", {}),
    ("cost_quantile", 0.0, {"cost_aggregation": "quantile"}),
    ("cost_quantile", 1.5, {}),
    ("cost_std_weight", -1.0, {}),
    ("cost_std_weight", float("nan"), {}),
    ("feasibility_opinion", "best", {}),
    ("feasibility_margin", -0.5, {}),
    ("feasibility_margin", float("inf"), {}),
    ("gamma", 1.01, {}), ("gamma", -0.5, {}), ("gamma", NAN, {}),
    ("buffer_size", 0, {}), ("buffer_size", 1e6, {}),
    ("learning_starts", -1, {}), ("learning_starts", 10.5, {}),
    ("update_interval", 0, {}),
    ("dynamics_epochs", 0, {}), ("cost_epochs", 0, {}), ("reward_epochs", -3, {}),
    ("dynamics_batch_size", 0, {}), ("model_batch_size", 0, {}), ("decoder_batch_size", 0, {}),
    ("dynamics_lr", 0.0, {}), ("cost_lr", -1e-3, {}), ("reward_lr", INF, {}), ("dynamics_lr", NAN, {}),
    ("decoder_gradient_steps", -1, {}),
    ("decoder_n_samples", 0, {}), ("decoder_n_elites", 17, {}), ("decoder_n_elites", 0, {}),
    ("decoder_kappa", 0.0, {"latent_horizon": 2}), ("decoder_kappa", None, {"latent_horizon": 2}),
    ("decoder_kappa", -1.0, {}), ("decoder_kappa", NAN, {}),
    ("decoder_cost_weight", -1.0, {}), ("decoder_cost_weight", NAN, {}),
    ("max_grad_norm", -1.0, {}), ("max_grad_norm", 0.0, {}), ("max_grad_norm", INF, {}),
    ("reward_fn", "not callable", {}), ("cost_fn", 3, {}),
    ("use_env_functions", "yes", {}),
    ("transition_noise", "no", {}), ("transition_noise", 1, {}),
    ("cost_particles", "worst", {}), ("cost_particles", "members", {"propagation": "ts1"}),
    ("model_structure", "manual", {}),
    ("stats_window_size", 0, {}),
    ("verbose", -1, {}), ("verbose", 1.0, {}),
    ("seed", -1, {}), ("seed", 1.5, {}),
    ("policy_kwargs", [1, 2], {}),
]


@pytest.mark.parametrize("algo, kwargs", ALGOS, ids=["mpc_cdcem", "mpc_cem"])
@pytest.mark.parametrize("with_env", [False, True], ids=["env_none", "env"])
@pytest.mark.parametrize("name, value, extra", BAD, ids=[f"{n}={v!r}" for n, v, _ in BAD])
def test_constructor_refuses_bad_setting(algo, kwargs, with_env: bool, name: str, value: Any, extra) -> None:
    env = _CountingEnv() if with_env else None
    settings = {**kwargs, **extra, name: value}
    with pytest.raises(ValueError, match=rf"\b{re.escape(name)}\b"):
        algo("MlpPolicy", env, **settings)
    if env is not None:
        assert env.calls == 0  # no reset, no step: the constructor itself refused the setting


@pytest.mark.parametrize("algo, kwargs", ALGOS, ids=["mpc_cdcem", "mpc_cem"])
def test_good_settings_pass_and_numpy_numbers_are_converted(algo, kwargs) -> None:
    settings = {**kwargs, "n_samples": np.int64(32), "gamma": np.float32(0.5), "horizon": np.int32(6)}
    model = algo("MlpPolicy", _CountingEnv(), **settings)
    assert model.planner.n_samples == 32 and type(model.planner.n_samples) is int
    assert model.gamma == 0.5 and type(model.gamma) is float
    assert model.horizon == 6 and type(model.horizon) is int
    # A known-cost setup without a decoder accepts decoder_kappa=0 (the decoder never trains).
    algo("MlpPolicy", None, **{**kwargs, "decoder_gradient_steps": 0, "decoder_kappa": 0.0}, _init_setup_model=False)
    with pytest.raises(ValueError, match="env="):
        algo("MlpPolicy", None, **kwargs)


# ---------------------------------------------------------------------- one default per setting
def _defaults(cls: type) -> dict[str, Any]:
    return {n: p.default for n, p in inspect.signature(cls).parameters.items() if n not in ("policy", "env")}


def test_mpc_cdcem_planner_defaults_are_cem_config_defaults() -> None:
    defaults, config = _defaults(MPCCDCEM), CEMConfig()
    assert set(PLANNER_KEYS) <= {f.name for f in fields(CEMConfig)}
    for key in PLANNER_KEYS:
        assert defaults[key] == getattr(config, key), key
    model = MPCCDCEM("MlpPolicy", None, _init_setup_model=False)
    for key in PLANNER_KEYS:
        assert getattr(model.planner, key) == getattr(config, key), key


def test_mpc_cem_defaults_differ_from_mpc_cdcem_only_where_documented() -> None:
    cdcem, cem = _defaults(MPCCDCEM), _defaults(MPCCEM)
    assert set(cdcem) == set(cem)
    differ = {key for key in cdcem if cdcem[key] != cem[key]}
    assert differ == {"constraint_mode", "cost_aggregation", "kappa", "latent_horizon", "n_elites", "n_samples"}
    assert (cem["kappa"], cem["constraint_mode"], cem["latent_horizon"]) == (None, "none", None)
    config = CEMConfig()
    for key in set(PLANNER_KEYS) - {"constraint_mode", "kappa", "n_elites", "n_samples"}:
        assert cem[key] == getattr(config, key), key


def test_base_has_keyword_only_settings_without_defaults() -> None:
    params = inspect.signature(BaseMPC.__init__).parameters
    settings = [p for n, p in params.items() if n not in ("self", "policy", "env")]
    assert len(settings) > 40
    for p in settings:
        assert p.kind is inspect.Parameter.KEYWORD_ONLY, p.name
        assert p.default is inspect.Parameter.empty, p.name


@pytest.mark.parametrize("cls", [MPCCDCEM, MPCCEM])
def test_algorithms_spell_out_and_document_every_setting(cls: type) -> None:
    base = set(inspect.signature(BaseMPC.__init__).parameters) - {"self"}
    params = inspect.signature(cls.__init__).parameters
    assert set(params) - {"self"} == base
    assert all(p.kind is not inspect.Parameter.VAR_KEYWORD for p in params.values())
    doc = inspect.getdoc(cls) or ""
    for name, p in params.items():
        if name == "self":
            continue
        assert f":param {name}:" in doc, name
        if name not in ("policy", "env"):
            assert p.default is not inspect.Parameter.empty, name
    for paper in ("Constrained Differentiable Cross-Entropy Method", "Amos & Yarats 2020", "Chua et al. 2018"):
        assert paper in doc
