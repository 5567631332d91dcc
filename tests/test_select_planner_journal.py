"""The planner-selection benchmark's journal: finished runs are kept as they finish and reused only if they match."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import ModuleType

from benchmark_scripts import load_benchmark


def _script() -> ModuleType:
    module = load_benchmark("select_planner_defaults")
    sys.modules.pop("select_planner_defaults", None)
    return module


def test_journal_reuses_only_runs_with_the_same_settings(tmp_path: Path) -> None:
    sel = _script()
    specs = sel.agents()
    task = "SafeHazardPoint-v0"
    cfgs = {task: sel.TASKS[task]}
    name = "CDCEM-ranked-q90-100"
    record = {"seed": 0, "violations": 3, "final_return": 9.0, "final_cost": 0.0, "seconds_per_step": 0.1}
    other = {**sel.TASKS[task], "timesteps": 99}
    lines = [
        {"task": task, "agent": name, "seed": 0, "settings": sel.run_key(specs[name], cfgs[task]), "record": record},
        {"task": task, "agent": name, "seed": 1, "settings": sel.run_key(specs[name], other), "record": record},
        {"task": task, "agent": "no-such-agent", "seed": 0, "settings": "{}", "record": record},
    ]
    journal = tmp_path / "records.jsonl"
    journal.write_text("".join(json.dumps(line) + "\n" for line in lines))
    assert sel.load_records(journal, specs, cfgs) == {(task, name, 0): record}
    assert sel.load_records(tmp_path / "missing.jsonl", specs, cfgs) == {}
