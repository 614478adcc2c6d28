"""YAML files with line numbers: one reader for every study file (protocol, controller
configuration, testbed, lab profile, analysis plan, questionnaire).

:func:`read_yaml` parses a file into plain Python data and remembers the line of every key
path, so a validator can say ``file:line: dotted.key: what is wrong``. The typed accessors
(:meth:`YamlDoc.mapping`, :meth:`YamlDoc.number`, ...) raise :class:`ProtocolError` with that
prefix. YAML 1.1 reads bare ``yes``/``no`` keys as booleans; keys are always strings here.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml

from studytool.errors import ProtocolError

_Loader = yaml.CSafeLoader if yaml.__with_libyaml__ else yaml.SafeLoader
"""libyaml's safe loader where PyYAML was built with it (PyPI's wheels are), else PyYAML's own:
the same documents, nodes and line marks; opening a study takes a third of the time."""

Key = tuple[str | int, ...]
"""A key path: mapping keys (str) and list indices (int), e.g. ``("sessions", "testbeds", 2)``."""


def describe(value: Any) -> str:
    """A short description of a value for error messages."""
    if value is None:
        return "nothing"
    return f"{type(value).__name__} {value!r}"


class YamlDoc:
    """A parsed YAML document plus the line of every key path."""

    def __init__(self, path: Path, data: Any, lines: dict[Key, int], *, kind: str) -> None:
        self.path = path
        self.data = data
        self.lines = lines
        self.kind = kind

    # -- locations ---------------------------------------------------------------------------
    def line(self, key: Key) -> int:
        k = key
        while k and k not in self.lines:
            k = k[:-1]
        return self.lines.get(k, 1)

    def where(self, key: Key) -> str:
        dotted = ".".join(str(p) if isinstance(p, str) else f"[{p}]" for p in key)
        dotted = dotted.replace(".[", "[") or "(top level)"
        return f"{self.path}:{self.line(key)}: {dotted}"

    def fail(self, key: Key, message: str) -> ProtocolError:
        return ProtocolError(f"{self.where(key)}: {message}")

    # -- typed accessors -----------------------------------------------------------------------
    def get(self, obj: Any, key: Key, *, required: bool = True, default: Any = None) -> Any:
        """``obj[key[-1]]`` where ``obj`` is the mapping at ``key[:-1]``."""
        if not isinstance(obj, dict):
            raise self.fail(key[:-1], f"expected a mapping, got {type(obj).__name__}")
        name = key[-1]
        if name not in obj:
            if required:
                raise self.fail(key[:-1], f"missing key {name!r}")
            return default
        return obj[name]

    def mapping(self, value: Any, key: Key, allowed: set[str] | None = None) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(key, f"expected a mapping, got {describe(value)}")
        if allowed is not None:
            for k in value:
                if k not in allowed:
                    raise self.fail(
                        (*key, k),
                        f"unknown key {k!r}; expected one of {', '.join(sorted(allowed))}",
                    )
        return value

    def integer(self, value: Any, key: Key, *, low: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, f"expected an integer, got {describe(value)}")
        if low is not None and value < low:
            raise self.fail(key, f"must be >= {low}, got {value}")
        return value

    def number(
        self, value: Any, key: Key, *, positive: bool = False, signed: bool = False
    ) -> float:
        """A finite number; ``> 0`` with ``positive``, any sign with ``signed``, else ``>= 0``."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"expected a number, got {describe(value)}")
        v = float(value)
        if not math.isfinite(v):
            raise self.fail(key, f"must be finite, got {v}")
        if positive and v <= 0:
            raise self.fail(key, f"must be > 0, got {v:g}")
        if not positive and not signed and v < 0:
            raise self.fail(key, f"must be >= 0, got {v:g}")
        return v

    def numbers(
        self, value: Any, key: Key, n: int, *, positive: bool = False, signed: bool = False
    ) -> tuple[float, ...]:
        """A list of exactly ``n`` numbers (see :meth:`number`)."""
        if not isinstance(value, list) or len(value) != n:
            raise self.fail(key, f"expected a list of {n} numbers, got {describe(value)}")
        return tuple(
            self.number(v, (*key, i), positive=positive, signed=signed) for i, v in enumerate(value)
        )

    def string(self, value: Any, key: Key) -> str:
        if not isinstance(value, str) or not value.strip():
            raise self.fail(key, f"expected a non-empty string, got {describe(value)}")
        return value

    def boolean(self, value: Any, key: Key) -> bool:
        if not isinstance(value, bool):
            raise self.fail(key, f"expected true or false, got {describe(value)}")
        return value

    def schema(self, top: dict[str, Any], supported: tuple[int, ...]) -> int:
        """The file's ``schema_version``; refused unless it is one of ``supported``."""
        version = self.get(top, ("schema_version",))
        if isinstance(version, bool) or version not in supported:
            readable = " or ".join(str(v) for v in supported)
            raise self.fail(
                ("schema_version",),
                f"unsupported schema_version {version!r}; this studytool reads {readable}",
            )
        return int(version)


def read_yaml(path: Path, *, kind: str) -> YamlDoc:
    """Parse ``path``; ``kind`` names the file in messages (``protocol``, ``testbed``, ...).

    A missing, unreadable, non-UTF-8 or malformed file is a one-line :class:`ProtocolError`.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProtocolError(f"{path}: {kind} file not found") from None
    except IsADirectoryError:
        raise ProtocolError(f"{path}: is a directory, not a {kind} file") from None
    except OSError as exc:
        raise ProtocolError(f"{path}: cannot read the {kind} file ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ProtocolError(
            f"{path}: not UTF-8 text (byte {exc.start}); save the {kind} file as UTF-8"
        ) from None
    return parse_yaml_text(text, path=path, kind=kind)


def parse_yaml_text(text: str, *, path: Path, kind: str) -> YamlDoc:
    """Like :func:`read_yaml` for text already read (``path`` is used in messages)."""
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        lines: dict[Key, int] = {}
        data = None if node is None else _construct(node, (), lines, loader)
    except yaml.MarkedYAMLError as exc:
        line = exc.problem_mark.line + 1 if exc.problem_mark else 1
        raise ProtocolError(f"{path}:{line}: not valid YAML: {exc.problem}") from None
    except yaml.YAMLError as exc:
        raise ProtocolError(f"{path}: not valid YAML: {exc}") from None
    finally:
        loader.dispose()
    return YamlDoc(path, data, lines, kind=kind)


def _construct(
    node: yaml.Node, key: Key, lines: dict[Key, int], loader: yaml.SafeLoader | yaml.CSafeLoader
) -> Any:
    lines.setdefault(key, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        out: dict[str, Any] = {}
        for knode, vnode in node.value:
            raw = loader.construct_object(knode)
            name = ("yes" if raw else "no") if isinstance(raw, bool) else str(raw)
            lines[(*key, name)] = knode.start_mark.line + 1
            out[name] = _construct(vnode, (*key, name), lines, loader)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_construct(v, (*key, i), lines, loader) for i, v in enumerate(node.value)]
    return loader.construct_object(node)
