"""Validated YAML files with dotted command-line overrides: the one loader behind the app's
config and the stub's scenarios. Errors name the key, the bad value and what was expected."""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

M = TypeVar("M", bound=BaseModel)


def describe(err: ValidationError) -> str:
    """``key.path: what was wrong (got value)`` for each error, joined by ``; ``."""
    lines = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "(top level)"
        msg = str(e["msg"]).removeprefix("Value error, ")
        got = "" if e["type"] == "value_error" else f" (got {e.get('input')!r})"
        lines.append(f"{key}: {msg}{got}")
    return "; ".join(lines)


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
        try:
            loaded = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as e:
            raise error(f"cannot read {where}: {e}") from e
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
    """``["a.b=3", "c=text"]`` → ``{"a.b": 3, "c": "text"}`` (values parsed as YAML)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise error(f"--set {item!r}: expected KEY=VALUE")
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError as e:
            raise error(f"--set {key}: cannot parse {value!r}: {e}") from None
    return out
