"""CPO: the QCQP step against a numerical solution, the line search, learning smoke tests, bad inputs."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from constrained_toy import ToyConstrainedEnv
from scipy.optimize import minimize
from stable_baselines3.common.env_util import make_vec_env

from sb3_cdcem.common.utils import conjugate_gradient
from sb3_cdcem.cpo import CPO, cpo_line_search, cpo_step_direction

DELTA = 0.01


def _qcqp_numeric(g: np.ndarray, b: np.ndarray, c: float, h: np.ndarray, delta: float) -> np.ndarray:
    """max g^T x s.t. b^T x + c <= 0, 0.5 x^T H x <= delta, solved by SLSQP from several starts."""
    best, best_val = None, -np.inf
    rng = np.random.default_rng(0)
    for _ in range(20):
        x0 = rng.normal(size=g.shape) * 0.05
        res = minimize(
            lambda x: -g @ x, x0, jac=lambda x: -g, method="SLSQP",
            constraints=[
                {"type": "ineq", "fun": lambda x: -(b @ x + c), "jac": lambda x: -b},
                {"type": "ineq", "fun": lambda x: delta - 0.5 * x @ h @ x, "jac": lambda x: -(h @ x)},
            ],
            options={"ftol": 1e-12, "maxiter": 500},
        )
        feasible = b @ res.x + c <= 1e-7 and 0.5 * res.x @ h @ res.x <= delta + 1e-7
        if res.success and feasible and g @ res.x > best_val:
            best, best_val = res.x, g @ res.x
    assert best is not None
    return best


def _solve(g: np.ndarray, b: np.ndarray, c: float, h: np.ndarray) -> tuple[np.ndarray, int, float, float]:
    hinv = np.linalg.inv(h)
    t = lambda v: th.tensor(v, dtype=th.float64)  # noqa: E731
    x, case, nu, lam = cpo_step_direction(t(g), t(b), c, t(hinv @ g), t(hinv @ b), DELTA)
    return x.numpy(), case, nu, lam


H = np.array([[2.0, 0.3], [0.3, 0.5]])


@pytest.mark.parametrize(
    "g, b, c, expected_case",
    [
        # feasible, the linearised constraint cuts the trust region and is active at the optimum
        (np.array([1.0, 0.2]), np.array([1.0, 0.0]), -0.05, 2),
        # feasible, cuts the trust region but the TRPO step already satisfies it (nu = 0)
        (np.array([-1.0, 0.5]), np.array([1.0, 0.0]), -0.05, 2),
        # feasible, the whole trust region satisfies the constraint
        (np.array([1.0, 0.2]), np.array([1.0, 0.0]), -1.0, 3),
        # infeasible but recoverable inside the trust region
        (np.array([1.0, 0.2]), np.array([1.0, 0.3]), 0.05, 1),
        (np.array([-0.3, 1.0]), np.array([0.2, 1.0]), 0.02, 1),
    ],
)
def test_step_direction_matches_numerical_qcqp(g: np.ndarray, b: np.ndarray, c: float, expected_case: int) -> None:
    x, case, nu, lam = _solve(g, b, c, H)
    assert case == expected_case
    x_ref = _qcqp_numeric(g, b, c, H, DELTA)
    np.testing.assert_allclose(x, x_ref, atol=2e-4)
    assert nu >= 0 and lam > 0
    # KKT stationarity: g = lam H x + nu b
    np.testing.assert_allclose(g, lam * H @ x + nu * b, atol=1e-6)


def test_step_direction_nu_zero_when_trpo_step_is_feasible() -> None:
    g, b, c = np.array([-1.0, 0.5]), np.array([1.0, 0.0]), -0.05
    x, case, nu, lam = _solve(g, b, c, H)
    assert nu == 0.0
    trpo = np.linalg.solve(H, g)
    trpo *= np.sqrt(2 * DELTA / (g @ trpo))
    np.testing.assert_allclose(x, trpo, atol=1e-9)


def test_infeasible_recovery_step() -> None:
    g, b, c = np.array([1.0, 0.2]), np.array([1.0, 0.3]), 1.0  # far outside: no feasible point in the region
    x, case, nu, lam = _solve(g, b, c, H)
    assert case == 0
    # the recovery step is the steepest cost decrease that stays on the trust-region boundary
    res = minimize(lambda z: b @ z, np.zeros(2), method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda z: DELTA - 0.5 * z @ H @ z}])
    np.testing.assert_allclose(x, res.x, atol=2e-4)
    assert 0.5 * x @ H @ x == pytest.approx(DELTA)


def test_zero_cost_gradient_gives_trpo_step() -> None:
    g = np.array([1.0, 0.2])
    x, case, nu, _ = _solve(g, np.zeros(2), -1.0, H)
    assert case == 4 and nu == 0.0
    assert 0.5 * x @ H @ x == pytest.approx(DELTA)
    np.testing.assert_allclose(x / np.linalg.norm(x), np.linalg.solve(H, g) / np.linalg.norm(np.linalg.solve(H, g)))


def test_conjugate_gradient_solves_spd_system() -> None:
    rng = np.random.default_rng(1)
    m = rng.normal(size=(6, 6))
    a = th.tensor(m @ m.T + 6 * np.eye(6))
    rhs = th.tensor(rng.normal(size=6))
    x = conjugate_gradient(lambda v: a @ v, rhs, iters=30)
    np.testing.assert_allclose((a @ x).numpy(), rhs.numpy(), atol=1e-8)


def test_line_search_rejects_kl_violation() -> None:
    # KL grows as 0.05 f^2: fractions 1, 0.8, 0.64, 0.512 break KL <= 0.01; 0.4096 satisfies it.
    tried: list[float] = []

    def evaluate(f: float) -> tuple[float, float, float]:
        tried.append(f)
        return 0.1 * f, 0.0, 0.05 * f * f

    res = cpo_line_search(evaluate, case=3, c=-1.0, target_kl=0.01)
    assert res.step_fraction == pytest.approx(0.8**4)
    assert res.n_backtracks == 4 and tried[0] == 1.0
    assert res.kl <= 0.01


def test_line_search_checks_improvement_and_cost() -> None:
    # feasible case: a step that lowers the surrogate is rejected at every fraction
    res = cpo_line_search(lambda f: (-f, 0.0, 0.0), case=2, c=-0.1, target_kl=0.01, max_backtracks=5)
    assert res.step_fraction == 0.0
    # infeasible case: the reward may drop, but the cost surrogate must not grow
    res = cpo_line_search(lambda f: (-f, -0.1 * f, 0.0), case=1, c=0.1, target_kl=0.01)
    assert res.step_fraction == 1.0
    res = cpo_line_search(lambda f: (f, 0.1 * f, 0.0), case=1, c=0.1, target_kl=0.01, max_backtracks=5)
    assert res.step_fraction == 0.0
    # feasible with slack 0.05: a cost increase of 0.08 f is accepted once f <= 0.625
    res = cpo_line_search(lambda f: (f, 0.08 * f, 0.0), case=2, c=-0.05, target_kl=0.01)
    assert res.step_fraction == pytest.approx(0.8**3)


@pytest.mark.parametrize("n_envs, discrete", [(1, False), (2, False), (2, True)])
def test_cpo_learning_smoke_and_logged_keys(n_envs: int, discrete: bool, tmp_path) -> None:
    from stable_baselines3.common.logger import configure

    env = make_vec_env(ToyConstrainedEnv, n_envs=n_envs, env_kwargs={"discrete": discrete})
    model = CPO("MlpPolicy", env, n_steps=64, batch_size=32, n_critic_epochs=2, cost_limit=3.0, seed=0)
    actor_before = th.nn.utils.parameters_to_vector(model.policy.actor_parameters()).clone()
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(300)
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    logged = set(model.logger.name_to_value) | set(header)
    for key in ("rollout/ep_cost_mean", "train/lagrange_multiplier", "train/cost_value_loss",
                "train/cost_advantage_mean", "train/cpo_case", "train/step_size", "train/kl"):
        assert key in logged, key
    assert model.logger.name_to_value["train/kl"] <= model.target_kl
    assert model.logger.name_to_value["train/cpo_case"] in (0, 1, 2, 3, 4)
    actor_after = th.nn.utils.parameters_to_vector(model.policy.actor_parameters())
    assert not th.allclose(actor_before, actor_after)  # some natural-gradient step was accepted


def test_cpo_policy_step_respects_trust_region() -> None:
    env = make_vec_env(ToyConstrainedEnv, n_envs=2)
    model = CPO("MlpPolicy", env, n_steps=50, batch_size=50, n_critic_epochs=1, cost_limit=5.0, seed=3,
                target_kl=0.005)
    model.learn(100)
    kl = model.logger.name_to_value["train/kl"]
    assert 0.0 <= kl <= 0.005


def test_cost_advantages_are_standardised_by_default(monkeypatch: pytest.MonkeyPatch) -> None:
    # Same seed, same rollout: the cost gradient b with standardised cost advantages (OmniSafe's default) is the
    # centred one divided by std(A_c).
    import sb3_cdcem.cpo.cpo as cpo_module

    seen: list[th.Tensor] = []
    original = cpo_module.cpo_step_direction
    monkeypatch.setattr(cpo_module, "cpo_step_direction", lambda g, b, *a: seen.append(b.clone()) or original(g, b, *a))
    stds = []
    for standardise in (True, False):
        env = make_vec_env(ToyConstrainedEnv, n_envs=2, seed=0)
        model = CPO("MlpPolicy", env, n_steps=64, batch_size=64, n_critic_epochs=1, cost_limit=1.0, seed=0,
                    normalize_cost_advantage=standardise)
        assert model.normalize_cost_advantage is standardise
        model.learn(128)
        adv = th.as_tensor(model.rollout_buffer.cost_advantages).flatten()
        stds.append(float((adv - adv.mean()).std()))
    assert stds[0] == pytest.approx(stds[1]) and 0 < stds[0] != pytest.approx(1.0)
    th.testing.assert_close(seen[0] * stds[0], seen[1], rtol=1e-4, atol=1e-7)


@pytest.mark.slow
def test_cpo_meets_the_constraint() -> None:
    env = make_vec_env(ToyConstrainedEnv, n_envs=4, env_kwargs={"horizon": 20}, seed=0)
    model = CPO("MlpPolicy", env, n_steps=128, batch_size=128, cost_limit=2.0, seed=0, target_kl=0.02)
    model.learn(40_000)
    assert np.mean(list(model.ep_cost_buffer)[-40:]) <= 4.0
