"""Validated YAML files with dotted command-line overrides: the one loader behind the app's
config and the stub's scenarios. Errors name the key, the bad value and what was expected.

Malformed input fails fast with one ``error`` naming the file (and the line, for YAML):

- only a regular file is read (a FIFO or a device such as ``/dev/zero`` is refused without
  blocking), and at most ``MAX_BYTES`` of it;
- it must be UTF-8 text (a binary file is refused, not decoded with a traceback);
- the YAML may not use aliases or merge keys (``*name``, ``<<``: an alias bomb expands a few
  hundred bytes into gigabytes), may not repeat a key in one mapping (YAML's last-wins would
  silently drop the first value) and may not nest deeper than ``MAX_DEPTH``.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError
from pydantic_core import InitErrorDetails, PydanticCustomError

M = TypeVar("M", bound=BaseModel)

MAX_BYTES = 64 * 1024
"""Largest file read. The biggest config here is 3.5 kB; the pure-Python YAML parser (needed to
refuse aliases and duplicates) takes about 0.7 s for 64 kB of the densest YAML, so a file at the
limit is still refused or accepted within the 2 s a bad config may take."""
MAX_DEPTH = 16
"""Deepest nesting of mappings and sequences (a config has 3 levels); deeper input would exhaust
the parser's recursion."""
_REPR_MAX = 80
"""Longest ``repr`` of a bad value quoted in a message."""


def short_repr(value: object) -> str:
    text = repr(value)
    return text if len(text) <= _REPR_MAX else f"{text[: _REPR_MAX - 5]}...{text[-2:]}"


def key_error(key: str, message: str, value: object) -> ValidationError:
    """A validation error at ``key`` inside the field or model being validated: raised from a
    pydantic validator, ``describe`` reports it as ``field.key: message (got value)``."""
    error = PydanticCustomError("config_value", "{message}", {"message": message})
    return ValidationError.from_exception_data(
        "config", [InitErrorDetails(type=error, loc=(key,), input=value)]
    )


def describe(err: ValidationError) -> str:
    """``key.path: what was wrong (got value)`` for each error, joined by ``; ``."""
    lines = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "(top level)"
        msg = str(e["msg"]).removeprefix("Value error, ")
        got = "" if e["type"] == "value_error" else f" (got {short_repr(e.get('input'))})"
        lines.append(f"{key}: {msg}{got}")
    return "; ".join(lines)


class _StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses aliases and merge keys, duplicate keys in a mapping and
    nesting deeper than ``MAX_DEPTH``; each with the line it is on."""

    def __init__(self, stream: str, name: str) -> None:
        super().__init__(stream)
        self.name = name  # the marks (line, column) carry it
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None,
                None,
                f"alias *{event.anchor} refused: aliases are not allowed (write the value out)",
                event.start_mark,
            )
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise yaml.composer.ComposerError(
                    None,
                    None,
                    f"nested deeper than {MAX_DEPTH} levels",
                    self.peek_event().start_mark,
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            first_line: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    raise yaml.constructor.ConstructorError(
                        None, None, "merge keys (<<) are not allowed", key_node.start_mark
                    )
                key = self.construct_object(key_node, deep=True)
                try:
                    seen = key in first_line
                except TypeError:  # a list or a mapping as a key
                    raise yaml.constructor.ConstructorError(
                        None, None, "a key must be a plain value", key_node.start_mark
                    ) from None
                line = key_node.start_mark.line + 1
                if seen:
                    raise yaml.constructor.ConstructorError(
                        None,
                        None,
                        f"duplicate key {short_repr(key)} (first on line {first_line[key]})",
                        key_node.start_mark,
                    )
                first_line[key] = line
        return super().construct_mapping(node, deep)


def _yaml_problem(e: yaml.YAMLError) -> str:
    """One line: ``line L, column C: problem`` (PyYAML's own text spans several lines and
    quotes the input, which may be binary)."""
    if isinstance(e, yaml.reader.ReaderError):
        return f"character #x{e.character:04x} at offset {e.position}: {e.reason}"
    if isinstance(e, yaml.MarkedYAMLError) and e.problem_mark is not None:
        m = e.problem_mark
        problem = e.problem or e.context or "invalid YAML"
        return f"line {m.line + 1}, column {m.column + 1}: {problem}"
    return str(e).replace("\n", " ")


def parse_yaml(text: str, where: str, error: type[Exception]) -> Any:
    """Parse one YAML document with ``_StrictLoader``; any failure raises ``error`` naming
    ``where`` (PyYAML's own ``int()``/``date()`` calls can raise ValueError, e.g. for 2001-02-30
    or an integer of 5000 digits)."""
    loader = None
    try:
        loader = _StrictLoader(text, where)  # its reader refuses control characters at once
        return loader.get_single_data()
    except yaml.YAMLError as e:
        raise error(f"{where}: {_yaml_problem(e)}") from None
    except (ValueError, OverflowError, RecursionError) as e:
        raise error(f"{where}: a value YAML cannot convert: {str(e)[:_REPR_MAX]}") from None
    finally:
        if loader is not None:
            loader.dispose()


def read_text(path: Path, where: str, error: type[Exception]) -> str:
    """The text of a regular file of at most ``MAX_BYTES``, decoded as UTF-8. Opened without
    blocking (a FIFO with no writer would hang the open) and read with a bound (``/dev/zero``
    never ends); anything that is not a regular file is refused."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags | getattr(os, "O_CLOEXEC", 0))
    except (OSError, ValueError) as e:  # ValueError: a NUL byte in the path
        reason = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
        raise error(f"cannot read {where}: {reason}") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise error(f"cannot read {where}: it is a directory, not a YAML file")
        if not stat.S_ISREG(st.st_mode):
            raise error(f"cannot read {where}: not a regular file (a FIFO, socket or device)")
        if st.st_size > MAX_BYTES:
            raise error(
                f"cannot read {where}: {st.st_size} bytes, more than the {MAX_BYTES} allowed"
            )
        chunks: list[bytes] = []
        size = 0
        while size <= MAX_BYTES:  # the size can grow, or lie (/proc): read with a bound
            chunk = os.read(fd, MAX_BYTES + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        if size > MAX_BYTES:
            raise error(f"cannot read {where}: more than the {MAX_BYTES} bytes allowed")
    except OSError as e:
        raise error(f"cannot read {where}: {e.strerror or e}") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if b"\x00" in data:
        raise error(f"cannot read {where}: a binary file (NUL bytes), not YAML text")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise error(
            f"cannot read {where}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset "
            f"{e.start}): is it a YAML file?"
        ) from None


def load_model(
    model: type[M],
    path: Path | None,
    overrides: dict[str, Any] | None,
    what: str,
    error: type[Exception],
) -> M:
    """Read ``path`` (may be None: defaults only), apply ``{"a.b": value}`` overrides, validate.
    Every failure raises ``error`` with a message that starts with ``what`` and the path."""
    where = f"{what} {path}" if path is not None else what
    data: dict[str, Any] = {}
    if path is not None:
        loaded = parse_yaml(read_text(path, where, error), where, error)
        if loaded is not None and not isinstance(loaded, dict):
            raise error(f"{where}: expected a mapping at the top level")
        data = loaded or {}
    for dotted, value in (overrides or {}).items():
        node = data
        *parents, leaf = dotted.split(".")
        for p in parents:
            child = node.setdefault(p, {})
            if not isinstance(child, dict):
                raise error(f"{where}: {dotted}: {p} is not a section")
            node = child
        node[leaf] = value
    try:
        return model.model_validate(data)
    except ValidationError as e:
        raise error(f"{where}: {describe(e)}") from e


def parse_set(items: list[str], error: type[Exception]) -> dict[str, Any]:
    """``["a.b=3", "c=text"]`` → ``{"a.b": 3, "c": "text"}`` (values parsed as YAML, with the
    same refusals as a file's)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise error(f"--set {item!r}: expected KEY=VALUE")
        out[key.strip()] = parse_yaml(value, f"--set {key.strip()}", error)
    return out
