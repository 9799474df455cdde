"""Reading a YAML file a user points codesign at: task files and catalogs.

The file may be anything: a named pipe, a device, a 50 MB log, a billion-laughs
alias bomb, a list nested a thousand deep.  Each is refused in one line before
any value is built, in a time that does not grow with what the file pretends to
hold:

* only a regular file is opened, never blocking (``O_NONBLOCK``), and at most
  :data:`MAX_BYTES` of it is read;
* a first pass over the parser's events (in C when libyaml is there) bounds the
  nesting depth and the number of values, counting every alias as the values it
  stands for, and refuses an alias inside its own anchor;
* the document is composed, every mapping is checked for duplicated keys (at any
  depth, named by their dotted path and line), and only then are values built.

Values are read with YAML 1.2 semantics for scalars: ``190:20:30`` is a string,
not 685230 (YAML 1.1's base 60); ``yes``/``no``/``on``/``off`` are strings,
only ``true``/``false`` are booleans; ``1e5`` is a number; numbers are decimal
(``017`` is seventeen; ``0o17`` and ``0x1f`` stay strings, and a quantity
field refuses them).  Merge keys (``<<``, a YAML 1.1 type) are not supported.
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path
from typing import Any

import yaml
from yaml.constructor import ConstructorError, SafeConstructor
from yaml.nodes import MappingNode, ScalarNode, SequenceNode
from yaml.resolver import BaseResolver

from .errors import SpecError

__all__ = ["read_yaml", "read_text", "MAX_BYTES", "MAX_DEPTH", "MAX_VALUES"]

#: Largest file read, in bytes (a task file is a few kB; a catalog of ten thousand parts, ~1.5 MB).
MAX_BYTES = 4 * 1024 * 1024

#: Deepest nesting of mappings and lists (a task file needs 4).
MAX_DEPTH = 32

#: Most values (scalars, mappings, lists) a file may stand for, aliases expanded.
MAX_VALUES = 100_000

#: Longest scalar read as a number, in characters.
_MAX_NUMBER = 400


class _Resolver(BaseResolver):
    """YAML 1.2 core schema, decimal numbers only."""


_Resolver.add_implicit_resolver(
    "tag:yaml.org,2002:null", re.compile(r"^(?:~|null|Null|NULL|)$"), ["~", "n", "N", ""])
_Resolver.add_implicit_resolver(
    "tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))
_Resolver.add_implicit_resolver(
    "tag:yaml.org,2002:int", re.compile(r"^[-+]?[0-9]+$"), list("-+0123456789"))
_FLOAT = re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
                    r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$")
_Resolver.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


class _Constructor(SafeConstructor):
    """The safe constructor, restricted to null, bool, int, float, str, list and mapping."""

    yaml_constructors: dict = {}

    def construct_yaml_null(self, node):
        self.construct_scalar(node)
        return None

    def construct_yaml_bool(self, node):
        value = self.construct_scalar(node)
        if value in ("true", "True", "TRUE"):
            return True
        if value in ("false", "False", "FALSE"):
            return False
        raise ConstructorError(None, None, f"'{value}' is not a boolean (true or false)", node.start_mark)

    def construct_yaml_int(self, node):
        value = self.construct_scalar(node)
        if len(value) > _MAX_NUMBER:
            return value  # left as text: the field that reads it names it and refuses it
        if not re.fullmatch(r"[-+]?[0-9]+", value):
            raise ConstructorError(None, None, f"'{value}' is not a decimal whole number", node.start_mark)
        return int(value)

    def construct_yaml_float(self, node):
        value = self.construct_scalar(node)
        if len(value) > _MAX_NUMBER:
            return value
        if not _FLOAT.match(value):
            raise ConstructorError(None, None, f"'{value}' is not a decimal number", node.start_mark)
        return float(value.replace(".inf", "inf").replace(".Inf", "inf").replace(".INF", "inf")
                     .replace(".nan", "nan").replace(".NaN", "nan").replace(".NAN", "nan"))

    def flatten_mapping(self, node):
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                raise ConstructorError(None, None, "merge keys (<<) are not supported", key_node.start_mark)


for _tag, _method in (("null", _Constructor.construct_yaml_null), ("bool", _Constructor.construct_yaml_bool),
                      ("int", _Constructor.construct_yaml_int), ("float", _Constructor.construct_yaml_float),
                      ("str", SafeConstructor.construct_yaml_str), ("seq", SafeConstructor.construct_yaml_seq),
                      ("map", SafeConstructor.construct_yaml_map)):
    _Constructor.add_constructor(f"tag:yaml.org,2002:{_tag}", _method)
_Constructor.add_constructor(None, SafeConstructor.construct_undefined)


try:
    from yaml.cyaml import CParser as _CParser
except ImportError:  # pragma: no cover - PyYAML without libyaml
    _CParser = None

if _CParser is not None:
    class _Loader(_CParser, _Constructor, _Resolver):
        def __init__(self, stream):
            _CParser.__init__(self, stream)
            _Constructor.__init__(self)
            _Resolver.__init__(self)
else:  # pragma: no cover - pure-Python PyYAML
    from yaml.composer import Composer
    from yaml.parser import Parser
    from yaml.reader import Reader
    from yaml.scanner import Scanner

    class _Loader(Reader, Scanner, Parser, Composer, _Constructor, _Resolver):
        def __init__(self, stream):
            Reader.__init__(self, stream)
            Scanner.__init__(self)
            Parser.__init__(self)
            Composer.__init__(self)
            _Constructor.__init__(self)
            _Resolver.__init__(self)


class _Refused(Exception):
    def __init__(self, message: str, mark=None, path: str = ""):
        self.path = path
        where = f" (line {mark.line + 1})" if mark is not None and path else (
            f"line {mark.line + 1}: " if mark is not None else "")
        super().__init__(message + where if path else where + message)


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a named pipe"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a plain file"


def _read_bytes(path: Path) -> bytes:
    """At most MAX_BYTES of a regular file; _Refused for anything else."""
    try:
        info = os.stat(path)
    except (FileNotFoundError, NotADirectoryError, ValueError):
        raise _Refused("no such file") from None
    except OSError as exc:
        raise _Refused(f"cannot read the file ({exc.strerror or exc.__class__.__name__})") from None
    if not stat.S_ISREG(info.st_mode):
        raise _Refused(f"not a regular file ({_kind(info.st_mode)})")
    if info.st_size > MAX_BYTES:
        raise _Refused(f"the file has {info.st_size} bytes, more than the {MAX_BYTES} accepted")
    # O_NONBLOCK: if the path was swapped for a FIFO since the stat, open must not wait for a writer.
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise _Refused(f"cannot read the file ({exc.strerror or exc.__class__.__name__})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise _Refused(f"not a regular file ({_kind(info.st_mode)})")
        chunks, total = [], 0
        while total <= MAX_BYTES:
            chunk = os.read(fd, min(1 << 20, MAX_BYTES + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
    except OSError as exc:
        raise _Refused(f"cannot read the file ({exc.strerror or exc.__class__.__name__})") from None
    finally:
        os.close(fd)
    if total > MAX_BYTES:
        raise _Refused(f"the file has more than the {MAX_BYTES} bytes accepted")
    return b"".join(chunks)


class _Frame:
    """An open mapping or list of the event stream, and where in it the parser is."""

    __slots__ = ("mapping", "anchor", "start", "depth", "deepest", "key", "at_key", "index")

    def __init__(self, mapping: bool, anchor, start: int, depth: int):
        self.mapping, self.anchor, self.start, self.depth, self.deepest = mapping, anchor, start, depth, depth
        self.key, self.at_key, self.index = "?", True, 0


def _path(frames: list[_Frame]) -> str:
    """The dotted path of the value being read (keys as written, list items as [i])."""
    out = ""
    for frame in frames:
        if frame.mapping:
            if not frame.at_key:
                out += f".{frame.key}" if out else frame.key
        else:
            out += f"[{frame.index}]"
    return out


def _check_events(text: str) -> None:
    """Bound depth and size, aliases expanded, from the event stream alone."""
    anchors: dict[str, tuple[int, int]] = {}  # anchor -> (values, height)
    frames: list[_Frame] = []
    count = 0

    def done(frames: list[_Frame]) -> None:  # a whole node was read in the innermost frame
        if frames:
            top = frames[-1]
            if top.mapping:
                top.at_key = not top.at_key
            else:
                top.index += 1

    for event in yaml.parse(text, Loader=_Loader):
        depth = len(frames)
        if isinstance(event, yaml.ScalarEvent):
            count += 1
            if frames and frames[-1].mapping and frames[-1].at_key:
                frames[-1].key = event.value if len(event.value) <= 80 else event.value[:79] + "…"
            if event.anchor:
                anchors[event.anchor] = (1, 0)
            done(frames)
        elif isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
            count += 1
            if depth + 1 > MAX_DEPTH:
                raise _Refused(f"nested deeper than {MAX_DEPTH} levels", event.start_mark, _path(frames))
            frames.append(_Frame(isinstance(event, yaml.MappingStartEvent), event.anchor, count, depth + 1))
        elif isinstance(event, yaml.CollectionEndEvent):
            frame = frames.pop()
            if frames:
                frames[-1].deepest = max(frames[-1].deepest, frame.deepest)
            if frame.anchor:
                anchors[frame.anchor] = (count - frame.start + 1, frame.deepest - frame.depth + 1)
            done(frames)
        elif isinstance(event, yaml.AliasEvent):
            if any(frame.anchor == event.anchor for frame in frames):
                raise _Refused(f"the alias *{event.anchor} is inside its own anchor, a structure without end",
                               event.start_mark, _path(frames))
            if event.anchor in anchors:  # else the composer names the undefined alias
                values, height = anchors[event.anchor]
                count += values
                if depth + height > MAX_DEPTH:
                    raise _Refused(f"nested deeper than {MAX_DEPTH} levels (through the alias *{event.anchor})",
                                   event.start_mark, _path(frames))
                if frames:
                    frames[-1].deepest = max(frames[-1].deepest, depth + height)
            done(frames)
        if count > MAX_VALUES:
            raise _Refused(f"more than {MAX_VALUES} values, each alias counted as what it stands for",
                           event.start_mark, _path(frames))


def _duplicates(node, path: str, seen: set, errors: list[tuple[str, str]]) -> None:
    if id(node) in seen:
        return
    seen.add(id(node))
    if isinstance(node, MappingNode):
        first: dict[tuple[str, str], Any] = {}
        for key, value in node.value:
            name = key.value if isinstance(key, ScalarNode) else "?"
            where = f"{path}.{name}" if path else name
            if isinstance(key, ScalarNode):
                mark = key.start_mark
                ident = (key.tag, key.value)
                if ident in first:
                    before = first[ident]
                    at, was = f"line {mark.line + 1}", f"line {before.line + 1}"
                    if before.line == mark.line:  # a flow mapping on one line: say where on it
                        at, was = f"{at}, column {mark.column + 1}", f"column {before.column + 1}"
                    errors.append((where, f"duplicated key ({at}; first given at {was})"))
                else:
                    first[ident] = mark
            _duplicates(value, where, seen, errors)
    elif isinstance(node, SequenceNode):
        for i, item in enumerate(node.value):
            _duplicates(item, f"{path}[{i}]", seen, errors)


def _yaml_message(exc: yaml.YAMLError) -> str:
    if isinstance(exc, yaml.reader.ReaderError):
        char = exc.character if isinstance(exc.character, int) else ord(exc.character or "\0")
        return f"malformed YAML (the character U+{char:04X} at offset {exc.position} is not allowed)"
    mark = getattr(exc, "problem_mark", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
    problem = getattr(exc, "problem", None) or "cannot be parsed"
    return f"{where}malformed YAML ({problem})"


def _decode(raw: bytes) -> str:
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise _Refused(f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})") from None


def read_text(path: str | Path) -> str:
    """The text of a user's file (a design.json, a CSV), read within this module's limits.

    Raises
    ------
    SpecError
        One line naming the file: missing, not a regular file (a named pipe,
        a device, a folder: refused without blocking), larger than
        :data:`MAX_BYTES`, or not UTF-8.
    """
    try:
        return _decode(_read_bytes(Path(path)))
    except _Refused as exc:
        raise SpecError(str(path), [(exc.path, str(exc))]) from None


def read_yaml(path: str | Path) -> Any:
    """The data of a YAML file, read within the limits of this module.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Any
        Plain Python data (``dict``, ``list``, ``str``, ``int``, ``float``,
        ``bool``, ``None``).

    Raises
    ------
    SpecError
        One entry naming the file, or one per duplicated key: the file is
        missing, not a regular file, too large, not UTF-8, not YAML, too
        deep, too many values, or has a key twice in one mapping.
    """
    path = Path(path)
    source = str(path)
    try:
        text = _decode(_read_bytes(path))
        _check_events(text)
        loader = _Loader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                return None
            errors: list[tuple[str, str]] = []
            _duplicates(node, "", set(), errors)
            if errors:
                raise SpecError(source, errors)
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except _Refused as exc:
        raise SpecError(source, [(exc.path, str(exc))]) from None
    except yaml.YAMLError as exc:
        raise SpecError(source, [("", _yaml_message(exc))]) from None
