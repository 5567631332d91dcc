"""python -m sb3_cdcem.plot on real TensorBoard runs and monitor CSVs."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib  # noqa: F401  (hard imports: the dev extra installs both, so these tests never skip)
import numpy as np
import pytest
import tensorboard  # noqa: F401

from sb3_cdcem import PPOLagrangian
from sb3_cdcem.common.env_util import make_cost_vec_env
from sb3_cdcem.plot import aggregate, find_runs, main


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two seeds of PPO-Lagrangian on SafeHazardPoint-v0 with TensorBoard logs and monitor CSVs."""
    root = tmp_path_factory.mktemp("plot")
    for seed in (1, 2):
        env = make_cost_vec_env("SafeHazardPoint-v0", n_envs=2, seed=seed,
                                monitor_dir=str(root / "logs" / "ppo_lagrangian" / f"SafeHazardPoint-v0_{seed}"))
        model = PPOLagrangian("MlpPolicy", env, n_steps=100, batch_size=100, n_epochs=1, cost_limit=2.0, seed=seed,
                              tensorboard_log=str(root / "tb"))
        model.learn(800)
        env.close()
    return root


def test_plot_writes_png_from_tensorboard_runs(runs: Path, tmp_path: Path) -> None:
    found = find_runs(str(runs / "tb"))
    assert [r.label for r in found] == ["PPOLagrangian", "PPOLagrangian"]
    (curve,) = aggregate(found, points=20)
    assert curve.n_runs == 2 and curve.steps.shape == (20,)
    stacked = np.stack([np.interp(curve.steps, r.steps, r.costs) for r in found])
    np.testing.assert_allclose(curve.cost_mean, stacked.mean(axis=0))
    assert np.all(curve.cost_low <= curve.cost_mean) and np.all(curve.cost_mean <= curve.cost_high)
    out = main([str(runs / "tb"), "-o", str(tmp_path / "tb.png"), "--cost-limit", "2", "--title", "t"])
    data = Path(out).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_plot_monitor_csvs_with_labels(runs: Path, tmp_path: Path) -> None:
    found = find_runs(str(runs / "logs"), source="monitor", window=3)
    assert {r.label for r in found} == {"ppo_lagrangian"} and len(found) == 2
    # 2 envs x 800 steps / 100-step episodes: 8 episodes per run, steps are cumulative episode lengths
    assert found[0].steps[-1] == 800 and len(found[0].steps) == 8
    relabelled = find_runs(f"PPO-Lag={runs / 'logs'}", source="monitor")
    assert {r.label for r in relabelled} == {"PPO-Lag"}
    out = main([f"A={runs / 'logs'}", f"B={runs / 'tb'}", "-o", str(tmp_path / "both.png"), "--spread", "minmax"])
    assert Path(out).stat().st_size > 10_000


def test_plot_bad_inputs(tmp_path: Path, runs: Path, capsys: pytest.CaptureFixture) -> None:
    cases = [
        ([str(tmp_path / "missing")], "not a folder"),
        ([str(tmp_path), "--source", "tensorboard"], "No TensorBoard event files"),
        ([str(runs / "tb"), "--metric", "eval", "-o", str(tmp_path / "x.png")],
         "Nothing to plot.*has no eval/mean_reward"),
    ]
    for argv, message in cases:
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and re.match(rf"python -m sb3_cdcem.plot: error: .*{message}", err), err
    with pytest.raises(SystemExit) as exit_info:
        main([str(runs / "tb"), "--spread", "max"])
    assert exit_info.value.code == 2 and capsys.readouterr().err.count("\n") == 1


def test_plot_skips_empty_runs_and_plots_the_others(runs: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture) -> None:
    import shutil

    tb = tmp_path / "tb"
    shutil.copytree(runs / "tb", tb)
    empty_tb = tb / "PPOLagrangian_9"  # a run that stopped before logging a scalar
    empty_tb.mkdir()
    (empty_tb / "events.out.tfevents.0.host.1.0").write_bytes(b"")
    logs = tmp_path / "logs"
    shutil.copytree(runs / "logs", logs)
    empty_mon = logs / "ppo_lagrangian" / "SafeHazardPoint-v0_9"  # a monitor file without a finished episode
    empty_mon.mkdir()
    header = (runs / "logs" / "ppo_lagrangian" / "SafeHazardPoint-v0_1" / "0.monitor.csv").read_text().splitlines()[:2]
    (empty_mon / "0.monitor.csv").write_text("\n".join(header) + "\n")

    out = main([str(tb), f"M={logs}", "-o", str(tmp_path / "skip.png")])
    assert Path(out).stat().st_size > 10_000
    captured = capsys.readouterr()
    warning = captured.err.strip()
    assert "\n" not in warning and warning.startswith("python -m sb3_cdcem.plot: warning: skipped 2 run(s)")
    assert str(empty_tb) in warning and str(empty_mon) in warning
    assert "no rollout/ep_rew_mean, rollout/ep_cost_mean" in warning and "no finished episode" in warning
    assert "PPOLagrangian: 2 run(s)" in captured.out and "M: 2 run(s)" in captured.out
    with pytest.raises(ValueError, match="No finished episode"):  # the library call still raises without skipped=
        find_runs(str(logs), source="monitor")
    skipped: list[tuple[str, str]] = []
    assert len(find_runs(str(logs), source="monitor", skipped=skipped)) == 2 and len(skipped) == 1
