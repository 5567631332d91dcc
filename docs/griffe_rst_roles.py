"""Griffe extension of the documentation build: reST cross-reference roles as mkdocstrings links.

The docstrings are reST (Sphinx style). mkdocstrings' Sphinx parser reads the ``:param x:`` fields but
renders the body as Markdown, where ``:class:`~sb3_cdcem.common.planning.cem.CEMInfo``` would show the
role literally. This extension rewrites each role before rendering:

- a target that resolves to a public, documented object of ``sb3_cdcem`` (a full path, or a name in the
  scope of the docstring's object) becomes an autorefs link, ``[`CEMInfo`][sb3_cdcem.common.planning.cem.CEMInfo]``;
- any other target (Stable-Baselines3, torch, gymnasium, private or undocumented names) becomes inline code.

A ``~`` prefix shows only the last component, as in Sphinx. The source files are not changed.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|attr|data|exc|obj|const):`(~?)([^`]+)`")


def _public(path: str) -> bool:
    return not any(part.startswith("_") for part in path.split("."))


class RstRoles(griffe.Extension):
    """Rewrite reST roles of every docstring of the loaded package (see the module docstring)."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        """Rewrite the docstrings of ``pkg`` and of every object under it.

        :param pkg: the loaded package
        :param kwargs: the other arguments griffe passes
        """
        if pkg.path != "sb3_cdcem":
            return
        self._visit(pkg, pkg)

    def _visit(self, obj: griffe.Object, pkg: griffe.Module) -> None:
        if obj.docstring is not None:
            obj.docstring.value = _ROLE.sub(lambda match: self._replace(match, obj, pkg), obj.docstring.value)
        for member in obj.members.values():
            if not member.is_alias:
                self._visit(member, pkg)  # type: ignore[arg-type]

    @staticmethod
    def _replace(match: re.Match[str], obj: griffe.Object, pkg: griffe.Module) -> str:
        short, target = match.group(1) == "~", match.group(2).strip()
        name = target.split(".")[-1] if short else target
        path = _resolve(target, obj, pkg)
        if path is not None and _public(path) and pkg.modules_collection[path].docstring is not None:
            return f"[`{name}`][{path}]"
        return f"`{name}`"


def _resolve(target: str, obj: griffe.Object, pkg: griffe.Module) -> str | None:
    """Return the full path of ``target`` if it names an object of ``pkg``, else None."""
    if target.startswith(pkg.path + "."):
        try:
            found = pkg[target[len(pkg.path) + 1 :]]
        except (KeyError, griffe.AliasResolutionError):
            return None
        return str(found.path) if found.is_alias else target
    scope: griffe.Object | None = obj
    head, _, rest = target.partition(".")
    while scope is not None:
        if head in scope.members:
            try:
                member = scope.members[head]
                full = member.target_path if member.is_alias else member.path
                found = pkg.modules_collection[full]
                if rest:
                    found = found[rest]
                    full = f"{full}.{rest}"
            except (KeyError, griffe.AliasResolutionError, griffe.CyclicAliasError):
                return None
            return full if full.startswith(pkg.path + ".") else None
        scope = scope.parent
    return None
