"""Experiment tracking: ``python -m sb3_cdcem.train --track`` records the cost keys in a Weights & Biases run.

The runs are offline (``WANDB_MODE=offline``, everything wandb writes under the test's temporary folder) and are
read back without the network by wandb's own reader of the ``.wandb`` transaction log (``wandb leet summary`` /
``wandb leet history``, JSON). What wandb recorded is compared with the TensorBoard event files it synced, with
``evaluations.npz`` and with the monitor CSV of the training env.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rl_zoo3  # noqa: F401  (hard imports: the dev extra installs them, so these tests never skip)
import wandb  # noqa: F401

from sb3_cdcem.common.evaluation import constrained_score

REPO = Path(__file__).resolve().parents[1]
HAZARD = "SafeHazardPoint-v0"
TINY_MPC = ["n_samples:32", "n_elites:4", "n_iterations:2", "horizon:5", "learning_starts:50", "update_interval:100",
            "dynamics_epochs:2", "cost_epochs:2", "reward_epochs:2", "ensemble_size:2", "n_model_elites:1"]


def tracking_env(root: Path) -> dict[str, str]:
    """The subprocess environment: this checkout's package, one thread, wandb offline with every folder in ``root``.

    Inherited ``WANDB_*`` variables (a project, a run id, an API key) are dropped so that they cannot change the run.
    """
    env = {key: value for key, value in os.environ.items() if not key.startswith("WANDB_")}
    env.update({
        "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
        "PYTHONPATH": os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])]),
        "WANDB_MODE": "offline", "WANDB_DIR": str(root), "WANDB_CONFIG_DIR": str(root / "wandb-config"),
        "WANDB_CACHE_DIR": str(root / "wandb-cache"), "WANDB_DATA_DIR": str(root / "wandb-data"),
        "WANDB_CONSOLE": "off",
    })
    return env


def tracked_train(root: Path, args: list[str]) -> Path:
    """Run ``python -m sb3_cdcem.train --track`` in ``root``; return the offline run's folder."""
    command = [sys.executable, "-m", "sb3_cdcem.train", "--env", HAZARD, "--track", "--wandb-project-name", "test",
               "-tags", "ci", "-f", "logs", "--seed", "3", *args]
    proc = subprocess.run(command, cwd=root, env=tracking_env(root), capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, f"{command} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    runs = sorted((root / "wandb").glob("offline-run-*"))
    assert len(runs) == 1, f"expected one offline run under {root / 'wandb'}, found {runs}"
    assert len(list(runs[0].glob("run-*.wandb"))) == 1
    return runs[0]


def leet(root: Path, *args: str) -> dict[str, Any]:
    """wandb's local reader of a run's ``.wandb`` file (``wandb leet <args>``), parsed from its JSON."""
    proc = subprocess.run([sys.executable, "-m", "wandb", "leet", *args], cwd=root, env=tracking_env(root),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, f"wandb leet {args} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    return json.loads(proc.stdout)


def wandb_history(root: Path, run: Path, keys: list[str]) -> dict[str, list[tuple[int, float]]]:
    """``(global_step, value)`` of every history row of each key that wandb recorded (one reader call)."""
    rows: list[dict[str, Any]] = []
    cursor: str | None = None
    while True:
        page = leet(root, "history", str(run), "--keys", ",".join(keys), "--x-axis", "global_step", "--limit", "1000",
                    *(["--after", cursor] if cursor else []))
        rows += page["rows"]
        cursor = page.get("next_cursor")
        if not page.get("has_more") or not cursor:
            break
    return {key: [(int(row["global_step"]), float(row[key])) for row in rows if key in row] for key in keys}


def tensorboard_series(root: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar of the run's TensorBoard events (rl-zoo3 writes them to ``runs/<run name>/`` when tracking)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    folders = sorted({path.parent for path in (root / "runs").rglob("events.out.tfevents.*")})
    assert len(folders) == 1, f"expected one TensorBoard run under {root / 'runs'}, found {folders}"
    acc = EventAccumulator(str(folders[0]))
    acc.Reload()
    return {tag: [(int(e.step), float(e.value)) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def monitor_episode_costs(root: Path, algo: str) -> list[float]:
    """``episode_cost`` of the training env's finished episodes, in order (``0.monitor.csv``)."""
    (path,) = (root / "logs" / algo).glob(f"{HAZARD}_*/0.monitor.csv")
    with path.open() as file:
        next(file)  # the '#{...}' header line
        return [float(row["episode_cost"]) for row in csv.DictReader(file)]


def check_run(root: Path, run: Path, algo: str, cost_keys: list[str]) -> dict[str, Any]:
    """The checks of both tests: the run finished, and wandb holds the cost keys as TensorBoard has them."""
    summary = leet(root, "summary", str(run), "--keys", "rollout/*,eval/*,train/*,time/*,planner/*")
    assert (summary["state"], summary["exit_code"], summary["project"]) == ("finished", 0, "test")
    assert "ci" in summary["tags"]
    config = summary["config"]
    assert (config["algo"], config["env"], config["track"]) == (algo, HAZARD, True)
    missing = set(cost_keys) - set(summary["history_keys"])
    assert not missing, f"wandb did not record {sorted(missing)}; it has {sorted(summary['history_keys'])}"
    tensorboard = tensorboard_series(root)
    history = wandb_history(root, run, cost_keys)
    for key in cost_keys:
        recorded = history[key]
        assert recorded, key
        expected = tensorboard[key]
        assert [step for step, _ in recorded] == [step for step, _ in expected], key
        np.testing.assert_allclose([v for _, v in recorded], [v for _, v in expected], rtol=1e-6, err_msg=key)
        assert summary["summary"][key] == pytest.approx(expected[-1][1], rel=1e-6), key
    return summary


def check_evaluations(root: Path, run: Path, algo: str, cost_limit: float) -> None:
    """``eval/*`` in wandb: the costs and returns of ``evaluations.npz`` and the constrained score of the limit."""
    (path,) = (root / "logs" / algo).glob(f"{HAZARD}_*/evaluations.npz")
    data = np.load(path)
    history = wandb_history(root, run, ["eval/mean_cost", "eval/mean_reward", "eval/constrained_score"])
    mean_cost, mean_reward, score = (history[key] for key in ["eval/mean_cost", "eval/mean_reward",
                                                               "eval/constrained_score"])
    assert [step for step, _ in mean_cost] == data["timesteps"].tolist()
    np.testing.assert_allclose([v for _, v in mean_cost], data["costs"].mean(axis=1), rtol=1e-6)
    np.testing.assert_allclose([v for _, v in mean_reward], data["results"].mean(axis=1), rtol=1e-5)
    expected = [constrained_score(r, c, cost_limit) for (_, r), (_, c) in zip(mean_reward, mean_cost)]
    np.testing.assert_allclose([v for _, v in score], expected, rtol=1e-5)


def test_track_on_policy_records_cost_keys(tmp_path: Path) -> None:
    algo = "ppo_lagrangian"
    run = tracked_train(tmp_path, [
        "--algo", algo, "-n", "256", "-tb", "runs/", "-params", "n_steps:64", "batch_size:32", "n_envs:1",
        "n_epochs:2", "--eval-freq", "128", "--eval-episodes", "1", "--cost-limit", "3"])
    summary = check_run(tmp_path, run, algo, [
        "rollout/ep_cost_mean", "eval/mean_cost", "eval/std_cost", "eval/constrained_score",
        "train/lagrange_multiplier", "train/episode_cost_estimate", "train/cost_value_loss"])
    # --cost-limit is not an rl-zoo3 flag: the command stores it in the run's config; the algorithm's own limit
    # (the YAML's) is in rl-zoo3's saved_hyperparams.
    assert summary["config"]["cost_limit"] == 3.0
    assert summary["config"]["saved_hyperparams"]["cost_limit"] == 2.0
    check_evaluations(tmp_path, run, algo, 3.0)
    # The last rollout/ep_cost_mean is the mean of every episode the training env finished (2 of 100 steps).
    episode_costs = monitor_episode_costs(tmp_path, algo)
    assert len(episode_costs) == 2
    assert summary["summary"]["rollout/ep_cost_mean"] == pytest.approx(np.mean(episode_costs), rel=1e-6)


def test_track_mpc_records_violations(tmp_path: Path) -> None:
    algo = "mpc_cem"
    # --log-interval 1: the MPC agents dump rollout/* after every finished episode (default: every 4th).
    run = tracked_train(tmp_path, [
        "--algo", algo, "-n", "200", "--log-interval", "1", "-params", *TINY_MPC,
        "--eval-freq", "100", "--eval-episodes", "1"])
    summary = check_run(tmp_path, run, algo, [
        "rollout/violations", "rollout/ep_cost_mean", "eval/mean_cost", "eval/constrained_score",
        "planner/feasible_fraction"])
    # Without --cost-limit nor a cost_limit in mpc_cem.yml: the default limit of the command.
    from sb3_cdcem.zoo.utils import DEFAULT_COST_LIMIT

    assert summary["config"]["cost_limit"] == DEFAULT_COST_LIMIT
    check_evaluations(tmp_path, run, algo, DEFAULT_COST_LIMIT)
    # The cost is 0/1 per step and rollout/* is dumped at each episode's end: the violations after episode k are the
    # monitor's episode costs summed up to k, and ep_cost_mean their running mean.
    episode_costs = monitor_episode_costs(tmp_path, algo)
    assert len(episode_costs) == 2
    history = wandb_history(tmp_path, run, ["rollout/violations", "rollout/ep_cost_mean"])
    violations, ep_cost = history["rollout/violations"], history["rollout/ep_cost_mean"]
    assert [step for step, _ in violations] == [100, 200]
    np.testing.assert_allclose([v for _, v in violations], np.cumsum(episode_costs))
    np.testing.assert_allclose([v for _, v in ep_cost], np.cumsum(episode_costs) / np.arange(1, 3), rtol=1e-6)


def test_track_without_wandb_is_one_line(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    from sb3_cdcem.train import main

    monkeypatch.setitem(sys.modules, "wandb", None)  # `import wandb` raises ImportError, as when not installed
    with pytest.raises(SystemExit) as exit_info:
        main(["--algo", "ppo_lagrangian", "--env", HAZARD, "--track", "-n", "64"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("python -m sb3_cdcem.train: error: --track needs Weights & Biases")
    assert "pip install 'sb3-cdcem[track]'" in err
