"""Settings of the test session."""

from __future__ import annotations

import os

import pytest
import torch


def pytest_configure(config: pytest.Config) -> None:
    # Under pytest-xdist every worker is its own process: give each one torch thread (and the subprocesses
    # the tests start one OpenMP thread), so that n workers do not oversubscribe n cores. Oversubscribed
    # OpenMP threads spin while they wait, which made the slow tests several times slower on 2 cores.
    if os.environ.get("PYTEST_XDIST_WORKER"):
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        torch.set_num_threads(1)
    # ``-n 2`` hands out whole test files (xdist's ``--dist loadfile``): a module-scoped fixture that trains
    # models (test_zoo, test_hub) then runs once, not once per worker. An explicit ``--dist`` is kept.
    if getattr(config.option, "dist", None) == "load" and "--dist" not in " ".join(config.invocation_params.args):
        config.option.dist = "loadfile"


#: Test modules whose tests run subprocesses or train for tens of seconds: run first, so that pytest-xdist spreads
#: them over the workers instead of leaving one worker with a long tail at the end of the run.
_LONG_MODULES = ("test_snippets.py", "test_zoo.py", "test_tracking.py", "test_hub.py", "test_examples.py",
                 "test_cli.py", "test_demo.py", "test_package.py")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    rank = {name: i for i, name in enumerate(_LONG_MODULES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: the order within a module stays
