"""Every Python snippet of the README and the docs runs as written.

The snippets of one page run in order in one fresh interpreter (later snippets use what earlier ones built), in a
temporary folder. Only the training budgets are shortened: each ``.learn(N, ...)`` becomes
``.learn(min(N, SB3_CDCEM_SNIPPET_STEPS), ...)`` (environment variable, default 150). A block preceded by
``<!-- snippet: fragment -->`` is an excerpt that needs context from the text (undefined names, a database) and is
not run.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
STEPS = int(os.environ.get("SB3_CDCEM_SNIPPET_STEPS", "150"))
_BLOCK = re.compile(r"(<!-- snippet: fragment -->\s*\n)?```python\n(.*?)```", re.S)
_LEARN = re.compile(r"\.learn\(\s*([0-9_]+)")


def _pages() -> list[Path]:
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    return [p for p in pages if any(not m.group(1) for m in _BLOCK.finditer(p.read_text()))]


def page_script(page: Path, steps: int = STEPS) -> str:
    """The page's runnable snippets, in order, with their training budgets capped at ``steps``."""
    blocks = [m.group(2) for m in _BLOCK.finditer(page.read_text()) if not m.group(1)]
    code = "\n".join(blocks)
    return _LEARN.sub(lambda m: f".learn({min(int(m.group(1).replace('_', '')), steps)}", code)


def test_budget_rewrite() -> None:
    assert _LEARN.sub(lambda m: f".learn({min(int(m.group(1).replace('_', '')), 250)}",
                      "m.learn(200_000)\nm.learn(100, reset_num_timesteps=False)") == (
        "m.learn(250)\nm.learn(100, reset_num_timesteps=False)")


@pytest.mark.parametrize("page", _pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_snippets_run(page: Path, tmp_path: Path) -> None:
    script = page_script(page)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, f"{page.relative_to(ROOT)} failed:\n{proc.stderr[-3000:]}"
