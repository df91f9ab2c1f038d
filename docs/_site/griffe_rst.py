"""A griffe extension (``mkdocs.yml``) for the docstrings' few reStructuredText habits.

The docstrings are numpydoc, written for both ``help()`` and this site: cross-references use
Sphinx roles (``:func:`solve```), and examples follow a ``::`` paragraph or are doctest
lines. Markdown knows neither, so a role becomes inline code of the name as written (``~``
keeps the last part, as in Sphinx) and a ``::`` block or a run of doctest lines becomes a
fenced block.
"""

from __future__ import annotations

import re
from typing import Any

from griffe import Extension, Object

ROLE = re.compile(r":(?:py:)?[a-z]+:`(~?)([^`<]+?)(?:\s*<([^>]+)>)?`")
DOCTEST = re.compile(r"(?m)^(?:>>>|\.\.\.) .*(?:\n(?:>>>|\.\.\.) .*)*")
LITERAL_BLOCK = re.compile(r"::\n\n((?:(?:[ \t]+[^\n]*)?\n)+?)(?=\S|\Z)")


def _role(match: re.Match[str]) -> str:
    short, name = match[1], match[2].strip()
    return f"`{name.rsplit('.', 1)[-1] if short else name}`"


def _block(match: re.Match[str]) -> str:
    lines = match[1].rstrip("\n").split("\n")
    indent = min(len(line) - len(line.lstrip()) for line in lines if line.strip())
    body = "\n".join(line[indent:] for line in lines)
    return f":\n\n```python\n{body}\n```\n\n"


def markdown_of(text: str) -> str:
    """A docstring with Sphinx roles and ``::`` blocks written as Markdown."""
    text = LITERAL_BLOCK.sub(_block, ROLE.sub(_role, text))
    # Doctest lines outside the fences (a fenced example may hold >>> lines of its own).
    parts = re.split(r"(```.*?```)", text, flags=re.DOTALL)
    return "".join(part if part.startswith("```")
                   else DOCTEST.sub(lambda m: f"```pycon\n{m[0]}\n```", part)
                   for part in parts)


class RstToMarkdown(Extension):
    """Rewrite each docstring (see :func:`markdown_of`) before it is parsed."""

    def on_instance(self, *, obj: Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = markdown_of(obj.docstring.value)
