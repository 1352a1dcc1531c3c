"""The one reader of every text file spwrap parses (a ``--config`` file, a run's
``config.yaml``, a sweep's ``sweep.yaml``, the JSON results under ``RUN/evaluation/``), and
of every YAML or JSON value given on the command line: each is bounded before it is parsed.

- Only a regular file is read (never a FIFO, a device like ``/dev/zero`` or a folder), and at
  most its limit in bytes (:data:`MAX_CONFIG_BYTES` for a config file, :data:`MAX_DATA_BYTES`
  for a results file): a larger one is refused unread.
- YAML is composed by :class:`BoundedLoader`, PyYAML's safe loader counting what it builds:
  nesting deeper than :data:`MAX_DEPTH` or a document whose aliases expand past
  :data:`MAX_NODES` values is refused before anything is constructed (a 1 KB "billion laughs"
  is refused in milliseconds, not expanded to gigabytes).
- JSON and TOML nested deeper than :data:`MAX_DEPTH` are refused (never a RecursionError).

Every refusal is a :class:`~spwrap.errors.ConfigError` naming the file and the limit.

Example:
    >>> load_yaml_text("a: [1, 2]", "a value")
    {'a': [1, 2]}
"""

from __future__ import annotations

import json
import os
import stat
import tomllib
from pathlib import Path
from typing import Any

import yaml

from spwrap.errors import ConfigError

#: Largest config file (``--config``, ``config.yaml``, ``sweep.yaml``) read, in bytes.
MAX_CONFIG_BYTES = 1 << 20
#: Largest results file (``RUN/evaluation/*.json``) read, in bytes.
MAX_DATA_BYTES = 256 << 20
#: Deepest nesting of mappings and lists in any file or value read.
MAX_DEPTH = 64
#: Most values a YAML document may hold with its aliases expanded.
MAX_NODES = 100_000


def read_bounded(path: str | Path, what: str, limit: int = MAX_CONFIG_BYTES) -> bytes:
    """The bytes of the regular file ``path`` (``what`` names it in messages), refused when
    it is not a regular file or holds more than ``limit`` bytes; a FIFO never blocks.

    Raises:
        ConfigError: missing, unreadable, not a regular file, or too large.
    """
    p = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO with no writer would wait forever.
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {p}: {exc.strerror}") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ConfigError(f"cannot read {what} {p}: it is a directory, not a file")
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(
                f"cannot read {what} {p}: it is not a regular file (a device, a FIFO or a "
                f"socket); give a file"
            )
        if st.st_size > limit:
            raise ConfigError(
                f"{what} {p} is {st.st_size} bytes, more than the {limit} bytes spwrap reads"
            )
        chunks, size = [], 0
        while size <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        if size > limit:  # it grew while being read
            raise ConfigError(f"{what} {p} holds more than the {limit} bytes spwrap reads")
        return b"".join(chunks)
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {p}: {exc.strerror}") from None
    finally:
        os.close(fd)


class LimitError(yaml.YAMLError):
    """A YAML document nests too deep or expands to too many values."""


class DuplicateKeyError(yaml.YAMLError):
    """A YAML mapping holds the same key twice."""

    def __init__(self, key: str, first: int, second: int) -> None:
        super().__init__(f"key {key!r} appears twice (lines {first} and {second}); keep one")


class BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader that refuses, while composing, a nesting deeper than
    :data:`MAX_DEPTH`, a document whose aliases expand past :data:`MAX_NODES` values, and a
    key that appears twice in one mapping (PyYAML keeps the last silently; keys merged in by
    ``<<: *anchor`` may be overridden, as YAML says).

    An alias is a reference to a node already composed: the composed graph stays small
    however often it is referred to, but anything that walks the constructed data (merging,
    validation, dumping) walks it expanded. So the expanded size is counted, each node's
    once (memoised), and refused before anything is constructed."""

    def __init__(self, stream: Any) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise LimitError(f"it nests deeper than {MAX_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_document(self, node: yaml.Node) -> Any:
        _expanded_size(node, {})
        self._check_keys(node, (), set())
        return super().construct_document(node)

    def _check_keys(self, node: yaml.Node, path: tuple[str, ...], seen_nodes: set[int]) -> None:
        if id(node) in seen_nodes:
            return
        seen_nodes.add(id(node))
        if isinstance(node, yaml.SequenceNode):
            for i, child in enumerate(node.value):
                self._check_keys(child, (*path, str(i)), seen_nodes)
        elif isinstance(node, yaml.MappingNode):
            lines: dict[str, int] = {}
            for key_node, value_node in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = None
                if isinstance(key_node, yaml.ScalarNode):  # as normalize() will see it
                    key = str(self.construct_object(key_node))
                    line = key_node.start_mark.line + 1
                    if key in lines:
                        raise DuplicateKeyError(".".join((*path, key)), lines[key], line)
                    lines[key] = line
                self._check_keys(value_node, (*path, key or "?"), seen_nodes)


def _expanded_size(node: yaml.Node, sizes: dict[int, int]) -> int:
    """Values under ``node`` with every alias expanded; :class:`LimitError` past the limit.
    Iterative over the (acyclic after memoisation) node graph, so depth is no issue."""
    stack: list[tuple[yaml.Node, bool]] = [(node, False)]
    on_stack: set[int] = set()
    while stack:
        n, children_done = stack.pop()
        if id(n) in sizes:
            continue
        kids: list[yaml.Node]
        if isinstance(n, yaml.SequenceNode):
            kids = list(n.value)
        elif isinstance(n, yaml.MappingNode):
            kids = [x for pair in n.value for x in pair]
        else:
            kids = []
        if not children_done:
            if id(n) in on_stack:  # a recursive alias: &a [*a]
                raise LimitError("an alias refers to the node it is in (a recursive document)")
            on_stack.add(id(n))
            stack.append((n, True))
            stack.extend((k, False) for k in kids if id(k) not in sizes)
            continue
        on_stack.discard(id(n))
        total = 1 + sum(sizes[id(k)] for k in kids)
        if total > MAX_NODES:
            raise LimitError(f"its aliases expand to more than {MAX_NODES} values (an alias bomb?)")
        sizes[id(n)] = total
    return sizes[id(node)]


def check_depth(data: Any, what: str) -> Any:
    """``data`` (parsed JSON or TOML), refused when nested deeper than :data:`MAX_DEPTH`."""
    stack = [(data, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict | list):
            if depth > MAX_DEPTH:
                raise ConfigError(f"{what} nests deeper than {MAX_DEPTH} levels")
            values = item.values() if isinstance(item, dict) else item
            stack.extend((v, depth + 1) for v in values)
    return data


def load_yaml_text(text: str, what: str) -> Any:
    """``text`` as YAML through :class:`BoundedLoader`; errors name ``what``.

    Raises:
        ConfigError: the YAML is invalid or past a limit.
    """
    try:
        return yaml.load(text, Loader=BoundedLoader)
    except LimitError as exc:
        raise ConfigError(f"{what} is refused: {exc}") from None
    except DuplicateKeyError as exc:
        raise ConfigError(f"{what}: {exc}") from None
    except yaml.YAMLError as exc:
        msg = " ".join(str(exc).split())
        raise ConfigError(f"{what} is not valid YAML: {msg}") from None


def load_json_text(text: str | bytes, what: str) -> Any:
    """``text`` as JSON, refused past :data:`MAX_DEPTH`; errors name ``what``."""
    try:
        data = json.loads(text)
    except RecursionError:
        raise ConfigError(f"{what} nests deeper than {MAX_DEPTH} levels") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{what} is not valid JSON: {exc}") from None
    return check_depth(data, what)


def load_toml_text(text: str, what: str) -> Any:
    """``text`` as TOML, refused past :data:`MAX_DEPTH`; errors name ``what``."""
    try:
        data = tomllib.loads(text)
    except RecursionError:
        raise ConfigError(f"{what} nests deeper than {MAX_DEPTH} levels") from None
    except tomllib.TOMLDecodeError as exc:
        msg = " ".join(str(exc).split())
        raise ConfigError(f"{what} is not valid: {msg}") from None
    return check_depth(data, what)


def decode_utf8(raw: bytes, what: str) -> str:
    """``raw`` as UTF-8 text (a BOM dropped); the message names the first bad byte's line."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"{what} is not UTF-8 text: byte {raw[exc.start]:#04x} on line {line}; save it as UTF-8"
        ) from None


def read_json_file(path: str | Path, what: str, limit: int = MAX_DATA_BYTES) -> Any:
    """A JSON file, bounded (:func:`read_bounded`, :func:`load_json_text`)."""
    raw = read_bounded(path, what, limit)
    return load_json_text(decode_utf8(raw, f"{what} {path}"), f"{what} {path}")
