"""rl-zoo3 glue: the algorithm names, the configs shipped with the package, and the registration."""

from __future__ import annotations

from pathlib import Path

from sb3_cdcem.common.env_util import make_cost_vec_env
from sb3_cdcem.zoo.callbacks import CostTrialEvalCallback
from sb3_cdcem.zoo.hyperparams_opt import CONVERTERS, SAMPLERS

#: rl-zoo3 names (``--algo``) of this package's algorithms and their classes in :mod:`sb3_cdcem`.
ZOO_ALGOS: dict[str, str] = {
    "mpc_cdcem": "MPCCDCEM",
    "mpc_cem": "MPCCEM",
    "cpo": "CPO",
    "ppo_lagrangian": "PPOLagrangian",
}

#: Cost limit of the tuning objective when neither ``--cost-limit`` nor a ``cost_limit`` hyperparameter is given
#: (OmniSafe's default budget on the episodic cost).
DEFAULT_COST_LIMIT = 25.0

ZOO_INSTALL_MESSAGE = (
    "This command needs rl-zoo3 and optuna, the optional 'zoo' extra of sb3-cdcem. "
    "Install them with:  pip install 'sb3-cdcem[zoo]'   (or: pip install rl_zoo3 optuna pyyaml)"
)


def zoo_available() -> bool:
    """Whether rl-zoo3, optuna and PyYAML can be imported."""
    try:
        import optuna  # noqa: F401
        import rl_zoo3  # noqa: F401
        import yaml  # noqa: F401
    except ImportError:
        return False
    return True


def require_zoo() -> None:
    """Exit with an installation hint when the ``zoo`` extra is missing.

    :raises SystemExit: with :data:`ZOO_INSTALL_MESSAGE` when rl-zoo3, optuna or PyYAML is missing
    """
    if not zoo_available():
        raise SystemExit(ZOO_INSTALL_MESSAGE)


def algorithm_class(algo: str) -> type:
    """The class of an rl-zoo3 algorithm name of this package.

    :param algo: one of :data:`ZOO_ALGOS` (``"mpc_cdcem"``, ``"mpc_cem"``, ``"cpo"``, ``"ppo_lagrangian"``)
    :return: the algorithm class
    """
    if algo not in ZOO_ALGOS:
        raise ValueError(f"Unknown sb3-cdcem algorithm {algo!r}; use one of {sorted(ZOO_ALGOS)}.")
    import sb3_cdcem

    return getattr(sb3_cdcem, ZOO_ALGOS[algo])


def default_config_path(algo: str) -> str:
    """The package's rl-zoo3 YAML of an algorithm.

    Looked up in ``sb3_cdcem/rl_zoo_configs/`` (an installed package holding them as package data), then in
    ``rl_zoo_configs/`` at the top of the source tree.

    :param algo: one of :data:`ZOO_ALGOS`
    :return: path of ``<algo>.yml``
    :raises ValueError: when the algorithm is unknown or no YAML was found
    """
    if algo not in ZOO_ALGOS:
        raise ValueError(f"Unknown sb3-cdcem algorithm {algo!r}; use one of {sorted(ZOO_ALGOS)}.")
    package = Path(__file__).resolve().parent.parent
    candidates = [package / "rl_zoo_configs" / f"{algo}.yml", package.parent / "rl_zoo_configs" / f"{algo}.yml"]
    for path in candidates:
        if path.is_file():
            return str(path)
    raise ValueError(
        f"No rl-zoo3 config for {algo!r} (looked in {', '.join(str(p) for p in candidates)}); "
        "pass one with --conf-file."
    )



def register_with_zoo() -> None:
    """Register this package with rl-zoo3 (idempotent).

    - ``rl_zoo3.utils.ALGOS[name]`` for every name of :data:`ZOO_ALGOS` (``--algo`` choices are built from it);
    - ``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER`` / ``HYPERPARAMS_CONVERTER`` (``-optimize``, ``--trial-id``);
    - ``rl_zoo3.exp_manager.make_vec_env`` := :func:`make_cost_vec_env` (episodic cost in monitor files, env
      registration in subprocess workers) and ``rl_zoo3.exp_manager.TrialEvalCallback`` :=
      :class:`CostTrialEvalCallback` (the constrained objective; identical to rl-zoo3's when no cost limit is set).
    """
    require_zoo()
    import rl_zoo3.exp_manager as exp_manager
    import rl_zoo3.hyperparams_opt as hyperparams_opt
    import rl_zoo3.utils as zoo_utils

    for name in ZOO_ALGOS:
        zoo_utils.ALGOS[name] = algorithm_class(name)  # type: ignore[assignment]
        hyperparams_opt.HYPERPARAMS_SAMPLER[name] = SAMPLERS[name]
        hyperparams_opt.HYPERPARAMS_CONVERTER[name] = CONVERTERS[name]  # type: ignore[assignment]
    exp_manager.make_vec_env = make_cost_vec_env  # type: ignore[assignment]
    exp_manager.TrialEvalCallback = CostTrialEvalCallback  # type: ignore[misc, assignment]
