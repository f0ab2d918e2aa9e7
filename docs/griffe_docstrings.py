"""A griffe extension that lets mkdocstrings render iwvi's docstrings as they are written.

The source docstrings use Google-style sections with a few reStructuredText habits that
read well in ``help()`` and the editor. Before mkdocstrings parses them, this extension

- turns ``:class:`~iwvi.models.BAMDPModel``` (and ``:func:``, ``:meth:``, ``:data:``,
  ``:mod:``, ``:attr:``) into an autorefs link to the object's canonical path, resolving
  short names the way a reader would: in the object, its class (inherited members
  included), its module, then as an absolute path. Targets outside iwvi or private ones
  stay inline code, so they never break the strict build;
- reads ``Example:`` as griffe's ``Examples:`` section (doctest blocks become code);
- ends a ``text::`` literal-block introduction with a single colon.

Loaded by ``mkdocs.yml`` (``handlers.python.options.extensions``).
"""

from __future__ import annotations

import re

import griffe

_ROLE = re.compile(r":(?:class|func|meth|data|mod|attr|obj|exc):`(~?)([^`]+)`")
_EXAMPLE_TITLE = re.compile(r"^(\s*)Example:\s*$", re.MULTILINE)
_LITERAL_INTRO = re.compile(r"(\S)::$", re.MULTILINE)


class IwviDocstrings(griffe.Extension):
    """Rewrites every docstring of the loaded package once it is completely loaded."""

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs) -> None:
        self.loader = loader
        for obj in _walk(pkg):
            if obj.docstring is not None:
                obj.docstring.value = self.rewrite(obj, obj.docstring.value)

    def rewrite(self, obj: griffe.Object, text: str) -> str:
        text = _EXAMPLE_TITLE.sub(r"\1Examples:", text)
        text = _LITERAL_INTRO.sub(r"\1:", text)

        def link(match: re.Match) -> str:
            short, target = match.group(1) == "~", match.group(2).strip()
            label = target.rsplit(".", 1)[-1] if short else target
            resolved = self.resolve(obj, target)
            if resolved is None:
                return f"`{label}`"
            return f"[`{label}`][{resolved}]"

        return _ROLE.sub(link, text)

    def resolve(self, obj: griffe.Object, target: str) -> str | None:
        """The canonical path of ``target`` seen from ``obj``, or None (external, private)."""
        scopes = []
        scope: griffe.Object | None = obj
        while scope is not None:
            scopes.append(scope.path)
            scope = scope.parent
        for candidate in [f"{s}.{target}" for s in scopes] + [target]:
            found = self.lookup(candidate)
            if found is not None:
                path = found.path
                if any(part.startswith("_") for part in path.split(".")):
                    return None
                return path
        return None

    def lookup(self, path: str) -> griffe.Object | None:
        first, *rest = path.split(".")
        try:
            current = self.loader.modules_collection.members[first]
            for name in rest:
                members = current.all_members if current.is_class else current.members
                current = members[name]
                if current.is_alias:
                    current = current.final_target
        except (KeyError, griffe.AliasResolutionError, griffe.CyclicAliasError):
            return None
        return current.final_target if current.is_alias else current


def _walk(obj: griffe.Object):
    yield obj
    for member in obj.members.values():
        if not member.is_alias:
            yield from _walk(member)
