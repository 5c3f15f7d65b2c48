"""YAML text from outside (configuration files, run.yaml, sweep specs, ``--set`` values), read
with limits before anything is built from it.

The text is composed into YAML nodes first (PyYAML's composer builds no Python objects) and
refused with a ValueError naming the source when

* it is longer than :data:`MAX_BYTES`;
* it is nested deeper than :data:`MAX_DEPTH`, or its aliases expand it to more than
  :data:`MAX_NODES` nodes (an "alias bomb": ten aliases of ten aliases of ... are a few lines
  that expand to 10^9 nodes once dumped or hashed), or an alias refers to its own anchor;
* a mapping has the same key twice (YAML says keys are unique; PyYAML keeps the last one).

Then Drake's ``yaml_load`` builds the data (a ``!tag`` of a mapping becomes its ``_tag`` entry;
root keys starting with ``_`` are dropped, so anchors can be kept there).
"""

from __future__ import annotations

from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load

#: Longest YAML text read (bytes): a configuration is a few kB, a run.yaml about 3 kB.
MAX_BYTES = 1 << 20
#: Most nodes after alias expansion (a run.yaml has about 150).
MAX_NODES = 100_000
#: Deepest nesting of mappings and sequences (a configuration is 3 deep).
MAX_DEPTH = 32


def _children(node) -> list:
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


def _duplicate_key(node: yaml.MappingNode):
    """The first key of ``node`` that appeared before in it, else None."""
    seen = set()
    for key, _ in node.value:
        label = key.value if isinstance(key, yaml.ScalarNode) else id(key)
        if label in seen:
            return key
        seen.add(label)
    return None


def _check_nodes(root, source: str) -> None:
    """Duplicate keys, depth, expanded size and self-reference of a composed document (each
    distinct node is visited once, so an alias bomb costs its few distinct nodes)."""
    sizes: dict[int, int] = {}  # id(node) -> nodes once expanded
    active: set[int] = set()

    def visit(node, level: int) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in active:
            raise ValueError(f"{source}: a YAML alias refers to its own anchor "
                             f"(line {node.start_mark.line + 1})")
        if level > MAX_DEPTH:
            raise ValueError(f"{source}: the YAML is nested more than {MAX_DEPTH} deep "
                             f"(line {node.start_mark.line + 1})")
        if isinstance(node, yaml.MappingNode):
            duplicate = _duplicate_key(node)
            if duplicate is not None:
                raise ValueError(f"{source}: key {duplicate.value!r} appears twice in one mapping "
                                 f"(line {duplicate.start_mark.line + 1})")
        active.add(key)
        count = 1 + sum(visit(child, level + 1) for child in _children(node))
        if count > MAX_NODES:
            raise ValueError(f"{source}: the YAML is more than {MAX_NODES} nodes once its aliases "
                             "are expanded (qfb_drake.run.yaml_input.MAX_NODES)")
        active.discard(key)
        sizes[key] = count
        return count

    visit(root, 1)


def read_yaml_text(text: str, source: str):
    """The data of YAML ``text`` (Drake's ``yaml_load``), checked as the module docstring says;
    ``source`` names the text in the errors."""
    if len(text.encode()) > MAX_BYTES:
        raise ValueError(f"{source}: {len(text.encode())} bytes of YAML; the limit is {MAX_BYTES}")
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as e:
        raise ValueError(f"{source} is not valid YAML: {e}") from None
    except RecursionError:
        raise ValueError(f"{source}: the YAML is nested too deeply") from None
    if root is None:
        return None
    _check_nodes(root, source)
    try:
        return yaml_load(data=text)
    except yaml.YAMLError as e:
        raise ValueError(f"{source} is not valid YAML: {e}") from None
    except ValueError as e:  # a scalar Python refuses to convert, e.g. an integer of 5000 digits
        raise ValueError(f"{source}: {e}") from None


def read_yaml_file(path, source: str):
    """The data of the YAML file ``path`` (:func:`read_yaml_text`), its size checked before it is
    read."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{source} does not exist")
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise ValueError(f"{source}: {size} bytes of YAML; the limit is {MAX_BYTES}")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{source} cannot be read: {e}") from None
    return read_yaml_text(text, source)
