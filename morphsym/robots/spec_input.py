"""Reading a symmetry spec safely: bounded size, bounded YAML alias expansion, and typed fields.

A spec is at most :data:`MAX_SPEC_BYTES` long; a YAML document may use anchors and aliases, but the document
with every alias expanded may hold at most :data:`MAX_SPEC_NODES` nodes (a 1 kB "alias bomb" expands to
billions) and no recursive alias. Every field is checked for its type before it is converted, so that a
permutation entry ``3.7`` is refused rather than truncated and each message names the field.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..io import MAX_NESTING

__all__ = ["MAX_SPEC_BYTES", "MAX_SPEC_NODES", "read_spec_mapping", "FieldReader"]

#: largest spec file read (a 200-leg robot's spec is a few MB)
MAX_SPEC_BYTES = 16 * 1024 * 1024
#: most YAML/JSON nodes in a spec once aliases are expanded (a 200-leg, |G| = 400 spec has about 0.5 million)
MAX_SPEC_NODES = 4_000_000


def read_spec_mapping(path: Path, error) -> dict:
    """The top-level mapping of the spec file ``path`` (JSON for ``.json``, else YAML); ``error`` is the exception
    class raised (with a one-line message naming the file) for anything malformed."""
    from ..io import NestingError, check_nesting, read_regular_text

    text = read_regular_text(path, max_bytes=MAX_SPEC_BYTES, what="symmetry spec")
    is_json = path.suffix.lower() == ".json"
    try:
        check_nesting(text, "json" if is_json else "yaml", str(path))
        data = _load_json(text, path, error) if is_json else _load_yaml(text, path, error)
    except (RecursionError, NestingError):
        raise error(f"{path}: nested too deeply to be a symmetry spec (more than {MAX_NESTING} levels of lists "
                    "or mappings)") from None
    if not isinstance(data, dict):
        raise error(f"{path}: a symmetry spec must be a mapping with keys robot, joints, elements, ..., got "
                    f"{describe(data)}")
    return data


def _load_json(text: str, path: Path, error):
    from ..io import parse_json

    def no_constants(name):  # NaN, Infinity: refused where they are read
        raise error(f"{path}: non-finite number {name} in a JSON spec")

    try:
        data = parse_json(text, what=str(path), parse_constant=no_constants)
    except json.JSONDecodeError as exc:
        raise error(f"{path}: not valid JSON: {exc}") from None
    count = [0]

    def walk(x):
        count[0] += 1
        if count[0] > MAX_SPEC_NODES:
            raise error(f"{path}: more than {MAX_SPEC_NODES} values (the spec size limit)")
        if isinstance(x, dict):
            for v in x.values():
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)

    walk(data)
    return data


def _load_yaml(text: str, path: Path, error):
    import yaml

    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)(text)
    try:
        try:
            node = loader.get_single_node()
        except yaml.YAMLError as exc:
            raise error(f"{path}: not valid YAML: {_one_line(exc)}") from None
        if node is None:
            return None
        n = _expanded_nodes(node, path, error)
        if n > MAX_SPEC_NODES:
            raise error(f"{path}: the YAML expands to more than {MAX_SPEC_NODES} nodes through its aliases (the spec "
                        "size limit; an alias bomb?)")
        try:
            return loader.construct_document(node)
        except yaml.YAMLError as exc:
            raise error(f"{path}: not valid YAML: {_one_line(exc)}") from None
    finally:
        loader.dispose()


def _expanded_nodes(root, path: Path, error) -> int:
    """Number of nodes of the YAML graph with every alias expanded (memoized, so linear in the graph's size);
    stops counting once past the limit, and refuses recursive aliases."""
    import yaml

    size: dict[int, int] = {}
    on_stack: set[int] = set()
    stack = [(root, False)]
    while stack:
        node, done = stack.pop()
        key = id(node)
        if done:
            on_stack.discard(key)
            kids = _children(node, yaml)
            size[key] = min(1 + sum(size[id(k)] for k in kids), MAX_SPEC_NODES + 1)
            continue
        if key in size:
            continue
        if key in on_stack:
            raise error(f"{path}: a recursive YAML alias (a node that contains itself)")
        on_stack.add(key)
        stack.append((node, True))
        for k in _children(node, yaml):
            if id(k) in on_stack:
                raise error(f"{path}: a recursive YAML alias (a node that contains itself)")
            if id(k) not in size:
                stack.append((k, False))
    return size[id(root)]


def _children(node, yaml) -> list:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [x for kv in node.value for x in kv]
    return []


def _one_line(exc) -> str:
    return " ".join(str(exc).split())


def describe(x) -> str:
    """A short description of a value of the wrong type, for messages."""
    if isinstance(x, bool):
        return f"the boolean {str(x).lower()}"
    if x is None:
        return "nothing (null)"
    if isinstance(x, str):
        shown = x if len(x) <= 40 else x[:37] + "..."
        return f"the string {shown!r}"
    if isinstance(x, dict):
        return "a mapping"
    if isinstance(x, list):
        return f"a list of {len(x)}"
    return f"{x!r}" if isinstance(x, (int, float)) else f"a {type(x).__name__}"


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


class FieldReader:
    """Typed access to the fields of a spec mapping; every error names the source and the field."""

    def __init__(self, source: str, error):
        self.source, self.error = source, error

    def fail(self, field: str, what: str):
        raise self.error(f"{self.source}: {field}: {what}")

    def _number_hint(self, x) -> str:
        if isinstance(x, str):
            try:
                float(x)
            except ValueError:
                return ""
            return " (YAML 1.1 reads a number such as 1e-3 without a dot as a string: write 1.0e-3)"
        return ""

    def string(self, x, field: str) -> str:
        if not isinstance(x, str) or not x:
            self.fail(field, f"must be a non-empty string, got {describe(x)}")
        if not x.isprintable():  # names are printed to terminals: an escape sequence set the title, colours, ...
            self.fail(field, f"must be printable text, got {ascii(x)} (control characters, line breaks)")
        return x

    def integer(self, x, field: str, minimum: int | None = None) -> int:
        if not _is_int(x):
            self.fail(field, f"must be an integer, got {describe(x)}")
        if minimum is not None and x < minimum:
            self.fail(field, f"must be at least {minimum}, got {x}")
        return int(x)

    def number(self, x, field: str) -> float:
        if not _is_number(x):
            self.fail(field, f"must be a number, got {describe(x)}{self._number_hint(x)}")
        v = float(x)
        if not math.isfinite(v):
            self.fail(field, f"must be finite, got {v}")
        return v

    def sequence(self, x, field: str, length: int | None = None) -> list:
        if not isinstance(x, list):
            self.fail(field, f"must be a list, got {describe(x)}")
        if length is not None and len(x) != length:
            self.fail(field, f"needs {length} entries, got {len(x)}")
        return x

    def strings(self, x, field: str) -> list[str]:
        return [self.string(v, f"{field}[{k}]") for k, v in enumerate(self.sequence(x, field))]

    def integers(self, x, field: str, length: int) -> np.ndarray:
        vals = [self.integer(v, f"{field}[{k}]") for k, v in enumerate(self.sequence(x, field, length))]
        return np.array(vals, dtype=np.int64).reshape(length)

    def numbers(self, x, field: str, length: int | None = None) -> np.ndarray:
        vals = [self.number(v, f"{field}[{k}]") for k, v in enumerate(self.sequence(x, field, length))]
        return np.array(vals, dtype=np.float64).reshape(len(vals))

    def matrix(self, x, field: str, rows: int, cols: int) -> np.ndarray:
        return np.stack([self.numbers(r, f"{field}[{k}]", cols) for k, r in enumerate(self.sequence(x, field, rows))])

    def mapping(self, x, field: str) -> dict:
        if not isinstance(x, dict):
            self.fail(field, f"must be a mapping, got {describe(x)}")
        return x

    def keys(self, d: dict, field: str, allowed, required=()) -> None:
        unknown = [k for k in d if k not in allowed]
        if unknown:
            self.fail(field, f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(repr(k) for k in unknown)} "
                             f"(allowed: {', '.join(allowed)})")
        for k in required:
            if k not in d:
                self.fail(field, f"missing key {k!r}")
