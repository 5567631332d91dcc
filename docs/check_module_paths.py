"""Check that every ``sb3_cdcem.x.y`` path mentioned in the docs names a module or an attribute that exists,
and that every repository file they mention (``benchmarks/...``, ``sb3_cdcem/...``, ...) is there.

Run from the repository root: ``python docs/check_module_paths.py``. It scans the Markdown pages under
``docs/`` (not the raw outputs under ``docs/results/``), imports the longest module prefix of each dotted
path and looks the rest up with ``getattr``; it prints each path that does not resolve, with the page and
line that mention it, and exits with status 1 if there is one. File paths are checked relative to the
repository root (``docs/results/...`` included).
"""

from __future__ import annotations

import importlib
import re
import sys
from pathlib import Path

_PATH = re.compile(r"\bsb3_cdcem(?:\.[A-Za-z_][A-Za-z0-9_]*)+")
_ENV_ID = re.compile(r"sb3_cdcem/[A-Za-z0-9]+-v[0-9]+")
_FILE = re.compile(r"(?<![\w./-])(?:sb3_cdcem|benchmarks|examples|tests|rl_zoo_configs|docs)/[\w./-]*[\w/]")


def resolves(path: str) -> bool:
    """Return whether ``path`` names an importable module or an attribute reachable from one.

    :param path: dotted path such as ``sb3_cdcem.common.planning.cem.CEMConfig``
    :return: True if it resolves
    """
    parts = path.split(".")
    for split in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:split]))
        except ImportError:
            continue
        for name in parts[split:]:
            if not hasattr(obj, name):
                return False
            obj = getattr(obj, name)
        return True
    return False


def main(root: Path) -> int:
    """Check every page under ``root / "docs"``.

    :param root: repository root
    :return: the exit status (1 if a path does not resolve)
    """
    pages = sorted(p for p in (root / "docs").rglob("*.md") if "results" not in p.relative_to(root / "docs").parts[:1])
    bad: list[str] = []
    checked: set[str] = set()
    for page in pages:
        for number, line in enumerate(page.read_text().splitlines(), start=1):
            for match in _PATH.finditer(line):
                path = match.group(0)
                checked.add(path)
                if not resolves(path):
                    bad.append(f"{page.relative_to(root)}:{number}: {path}")
            for match in _FILE.finditer(line):
                name = match.group(0)
                if _ENV_ID.fullmatch(name):  # a namespaced env id such as sb3_cdcem/SafetyPointGoal1-v0
                    continue
                checked.add(name)
                if not (root / name).exists():
                    bad.append(f"{page.relative_to(root)}:{number}: {name} (no such file)")
    print(f"{len(checked)} distinct module and file paths in {len(pages)} pages; {len(bad)} do not resolve")
    for line in bad:
        print(line)
    return 1 if bad else 0


if __name__ == "__main__":
    _root = Path(__file__).resolve().parent.parent
    sys.path.insert(0, str(_root))  # the checkout's package, not another installed copy
    sys.exit(main(_root))
