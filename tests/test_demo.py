"""The README's demo command runs and says where its TensorBoard logs went."""

from __future__ import annotations

from pathlib import Path

from sb3_cdcem.demo import main


def test_demo_writes_tensorboard_logs(tmp_path: Path, capsys) -> None:
    main(["--timesteps", "110", "--logdir", str(tmp_path)])
    out = capsys.readouterr().out
    assert "TensorBoard logs:" in out and str(tmp_path) in out
    assert list(tmp_path.rglob("events.out.tfevents.*"))
