"""Reading task inputs: a motion (BVH or JSON motion) or a keyframe document, given as a path, as the
text or bytes of a file, or as an already parsed ``dict``.

What an input is, is read off what was given, never guessed from a file's content alone when its name
says it: a ``Path`` (or a ``str`` that is not a document's text) is a file, ``.bvh`` a BVH file and
``.json`` a JSON document; a ``str``/``bytes`` whose text starts with ``HIERARCHY`` is BVH text, one
that starts with ``{`` is JSON text; a ``dict`` is a parsed JSON document.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

Input = str | bytes | os.PathLike | dict
"""A motion or keyframe input: a path, the text or bytes of a file, or a parsed JSON document."""
_BOM = "\ufeff"


@dataclass(frozen=True)
class Document:
    """A read input: ``kind`` ``"json"`` with ``value`` the parsed object, or ``"bvh"`` with ``value`` the
    BVH text."""

    kind: Literal["json", "bvh"]
    value: Any

    @property
    def is_bvh(self) -> bool:
        return self.kind == "bvh"


def read_input(source: Input) -> Document:
    """The document ``source`` holds (module docstring); ``ValueError`` for one that is neither JSON nor
    BVH, ``FileNotFoundError`` for a missing file."""
    if isinstance(source, dict):
        return Document("json", source)
    if isinstance(source, bytes):
        return _from_text(source.decode("utf-8"), "the bytes given")
    if isinstance(source, str) and _looks_like_document(source):
        return _from_text(source, "the text given")
    return read_file(Path(os.fspath(source)))


def read_file(path: Path) -> Document:
    """The document of a file: ``.bvh`` is BVH, ``.json`` JSON, any other name by its text."""
    text = path.read_text(encoding="utf-8")
    suffix = path.suffix.lower()
    if suffix == ".bvh":
        return Document("bvh", text.removeprefix(_BOM))
    if suffix == ".json":
        return Document("json", _parse_json(text, str(path)))
    return _from_text(text, str(path))


def _looks_like_document(text: str) -> bool:
    """Whether a ``str`` is a document's text rather than a path (paths have no newline or ``{``)."""
    start = text.lstrip(_BOM + " \t\r\n")
    return start.startswith(("{", "HIERARCHY")) or "\n" in text


def _from_text(text: str, where: str) -> Document:
    start = text.lstrip(_BOM + " \t\r\n")
    if start.startswith("HIERARCHY"):
        return Document("bvh", text.removeprefix(_BOM))
    if start.startswith("{"):
        return Document("json", _parse_json(text, where))
    raise ValueError(f"{where}: neither a JSON document (starting with '{{') nor a BVH file (HIERARCHY)")


def _parse_json(text: str, where: str) -> Any:
    try:
        return json.loads(text.removeprefix(_BOM))
    except json.JSONDecodeError as exc:
        raise ValueError(
            f"{where}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})"
        ) from None
