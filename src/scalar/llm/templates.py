"""Versioned prompt templates (``scalar/llm/prompts/NAME.vN.md``), loaded and filled safely.

A template file starts with a header ``<!-- template: NAME vN -->`` that must agree
with its file name, so a renamed or copied file cannot silently change what a
recorded version means. Placeholders are ``{{name}}``: single braces (the JSON
examples in every prompt) are left alone. Filling is strict: a missing or an unused
value raises :class:`TemplateError`, and filled-in text is never scanned again, so a
tutorial that happens to contain ``{{...}}`` cannot inject anything. The id
``NAME.vN`` is what outputs record (KB provenance, analysis details).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from importlib import resources
from importlib.resources.abc import Traversable

PROMPTS: Traversable = resources.files("scalar.llm") / "prompts"
"""Where the template files ship (package data, see pyproject.toml)."""

_FILE_RE = re.compile(r"^(?P<name>[a-z0-9_]+)\.v(?P<version>[0-9]+)\.md$")
_HEADER_RE = re.compile(r"\A<!--\s*template:\s*(?P<name>[a-z0-9_]+)\s+v(?P<version>[0-9]+)\s*-->\n")
_PLACEHOLDER_RE = re.compile(r"\{\{\s*([A-Za-z_][A-Za-z0-9_]*)\s*\}\}")


class TemplateError(ValueError):
    """A template that cannot be found, has a bad header, or was filled wrongly."""


@dataclass(frozen=True)
class Template:
    """One prompt template: its name, version and body (header removed)."""

    name: str
    version: int
    body: str

    @property
    def id(self) -> str:
        """``NAME.vN``: what outputs record."""
        return f"{self.name}.v{self.version}"

    @property
    def placeholders(self) -> frozenset[str]:
        return frozenset(_PLACEHOLDER_RE.findall(self.body))

    def fill(self, values: Mapping[str, object] | None = None, **more: object) -> str:
        """The body with every ``{{name}}`` replaced by ``str(values[name])``.

        Raises TemplateError naming every missing and every unused value.
        """
        given = {**(values or {}), **more}
        missing = sorted(self.placeholders - given.keys())
        unused = sorted(given.keys() - self.placeholders)
        if missing or unused:
            parts = []
            if missing:
                parts.append("missing value(s) for " + ", ".join(f"{{{{{m}}}}}" for m in missing))
            if unused:
                parts.append("value(s) the template does not use: " + ", ".join(unused))
            raise TemplateError(f"template {self.id}: {'; '.join(parts)}")
        return _PLACEHOLDER_RE.sub(lambda match: str(given[match.group(1)]), self.body)


def available() -> dict[str, tuple[int, ...]]:
    """Every shipped template name with its versions, oldest first."""
    found: dict[str, list[int]] = {}
    for entry in PROMPTS.iterdir():
        match = _FILE_RE.match(entry.name)
        if match is not None:
            found.setdefault(match["name"], []).append(int(match["version"]))
    return {name: tuple(sorted(versions)) for name, versions in sorted(found.items())}


def parse_template(text: str, name: str, version: int) -> Template:
    """A Template from file text whose header must say ``name`` and ``version``."""
    header = _HEADER_RE.match(text)
    if header is None:
        raise TemplateError(
            f"template {name}.v{version}: the first line must be '<!-- template: {name} v{version} -->'"
        )
    if header["name"] != name or int(header["version"]) != version:
        raise TemplateError(
            f"template {name}.v{version}: header says {header['name']} v{header['version']}"
        )
    return Template(name=name, version=version, body=text[header.end() :].strip() + "\n")


@cache
def load_template(name: str, version: int | None = None) -> Template:
    """The template ``name`` at ``version`` (None: the newest shipped version)."""
    versions = available().get(name)
    if not versions:
        known = ", ".join(available()) or "none"
        raise TemplateError(f"no prompt template named {name!r} (shipped: {known})")
    chosen = versions[-1] if version is None else version
    if chosen not in versions:
        raise TemplateError(
            f"template {name!r} has no version {chosen} (shipped: {', '.join(map(str, versions))})"
        )
    text = (PROMPTS / f"{name}.v{chosen}.md").read_text(encoding="utf-8")
    return parse_template(text, name, chosen)
