"""A Griffe extension: the docstrings' Sphinx roles as mkdocstrings cross-references.

The docstrings are numpydoc and name other objects the Sphinx way (``:func:`linearize```,
``:class:`~flexarm_env.config.EnvConfig```, ``:meth:`EnvConfig.with_values```). mkdocstrings
renders docstrings as Markdown, where those roles are plain text, so this extension rewrites each
one, once a package is loaded, before the docstrings are parsed:

- a name that resolves (Python's scoping: the object's own and inherited members, its module's
  names and imports) to a public, documented object of a package in the API reference becomes a link,
  ``[`linearize`][flexarm_env.dynamics.linearize]``; mkdocs-autorefs then checks that the target
  is rendered somewhere, and ``mkdocs build --strict`` fails when it is not;
- a private object (a path component starting with ``_``), an object of a package outside the API
  reference (``benchmarks``) and anything outside the project (``math``, ``numpy``) become inline
  code, unlinked;
- a name that resolves to nothing is reported as a warning (an error under ``--strict``) naming the
  object and the role.

``~`` shows the last component only, as in Sphinx. RST's ``::`` before an indented literal block
becomes ``:``, so the block renders as Markdown code. Sphinx's doc-comments, ``#:`` lines right
above a module or class attribute, become that attribute's docstring. The package roots'
re-exports (``flexarm_env.record`` of ``flexarm_env.recording.record``) are rendered once, in
their own module.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

#: The packages whose public objects the API reference renders (docs/api/*.md).
DOCUMENTED = ("flexarm_env", "estimators", "controllers")
#: Packages of the project that the API reference does not render.
PROJECT = ("benchmarks",)

ROLE = re.compile(r":(?:func|class|meth|attr|data|mod|obj|exc|const):`(~?)([^`<>]+)`")
LITERAL_BLOCK = re.compile(r"(\S)::\n(\n+[ \t])")

logger = griffe.get_logger("flexarm.docs")


def _resolve(obj: griffe.Object, name: str) -> str | None:
    """The full path of ``name`` as seen from ``obj``, or None if nothing resolves it."""
    head, _, rest = name.partition(".")
    if head in DOCUMENTED + PROJECT:
        return name
    scope: griffe.Object | None = obj
    while scope is not None:
        if scope.is_class and head in scope.all_members:  # inherited members too
            path = scope.all_members[head].path
        else:
            try:
                path = scope.resolve(head)
            except (griffe.NameResolutionError, griffe.AliasResolutionError, KeyError):
                scope = scope.parent
                continue
        return f"{path}.{rest}" if rest else path
    return None


def _rendered(pkg: griffe.Module, path: str) -> bool:
    """Whether the API reference renders ``path`` (public and documented); True outside ``pkg``."""
    parts = path.split(".")
    if any(p.startswith("_") for p in parts):
        return False
    if parts[0] != pkg.name:
        return True  # another documented package: mkdocs-autorefs checks the target
    try:
        target = pkg[".".join(parts[1:])] if len(parts) > 1 else pkg
    except (KeyError, griffe.AliasResolutionError):
        return True  # let autorefs report it
    return target.is_module or bool(target.docstring)


def _link(pkg: griffe.Module, obj: griffe.Object, match: re.Match[str]) -> str:
    short, name = match.group(1) == "~", match.group(2).strip()
    title = name.rsplit(".", 1)[-1] if short else name
    path = _resolve(obj, name)
    if path is None:
        if "." in name:
            return f"`{title}`"  # a dotted name of another library (numpy.ndarray, gymnasium.Env)
        logger.warning(f"{obj.path}: {match.group(0)} names nothing that {obj.path} can see")
        return f"`{title}`"
    if path.split(".")[0] not in DOCUMENTED or not _rendered(pkg, path):
        return f"`{title}`"
    return f"[`{title}`][{path}]"


def _doc_comments(obj: griffe.Object) -> None:
    """Give each undocumented attribute the ``#:`` lines right above it as its docstring."""
    for member in obj.members.values():
        if member.is_alias:
            continue
        if member.is_attribute and member.docstring is None and member.lineno:
            lines = member.module.lines
            comment: list[str] = []
            k = member.lineno - 2
            while k >= 0 and lines[k].strip().startswith("#:"):
                comment.insert(0, lines[k].strip()[2:].strip())
                k -= 1
            if comment:
                member.docstring = griffe.Docstring("\n".join(comment), parent=member)
        if member.is_module or member.is_class:
            _doc_comments(member)


def _rewrite(pkg: griffe.Module, obj: griffe.Object) -> None:
    docstring = obj.docstring
    if docstring is not None and docstring.value:
        text = ROLE.sub(lambda m: _link(pkg, obj, m), docstring.value)
        docstring.value = LITERAL_BLOCK.sub(r"\1:\n\2", text)
    for member in obj.members.values():
        if not member.is_alias:
            _rewrite(pkg, member)


class SphinxRoles(griffe.Extension):
    """Rewrite every docstring of a package once it is loaded (see the module doc)."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        _doc_comments(pkg)
        _rewrite(pkg, pkg)
        # The package's re-exports are rendered where they are defined, once; links to
        # ``package.name`` still resolve there (mkdocstrings registers the alias paths).
        for member in pkg.members.values():
            if member.is_alias and member.target_path.split(".")[0] == pkg.name:
                member.public = False
