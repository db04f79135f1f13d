"""Load a YAML config file into a validated :class:`StabmonConfig`.

Every problem is one :class:`~monitor.errors.ConfigError` paragraph naming the
file, the line where known, the key path and what was expected: YAML syntax
errors, duplicate keys, unknown keys, wrong types, out-of-range values, and a
mapping that names messages or signals missing from the database (all such
names are listed at once). Relative paths in the file are resolved against
the file's directory.
"""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path
from typing import Any

import yaml

from monitor.config.model import StabmonConfig
from monitor.config.schema import build
from monitor.errors import ConfigError

__all__ = ["load_config", "load_config_and_mapping", "model_config", "default_config_path", "parse_yaml"]

#: (section, field) pairs holding file paths, resolved against the config file
_PATH_FIELDS: tuple[tuple[str, str], ...] = (
    ("database", "path"),
    ("database", "output_path"),
    ("tires", "tir_file_front"),
    ("tires", "tir_file_rear"),
    ("table", "path"),
    ("logging", "file"),
    ("security", "key_file"),
)
_PATH_LIST_FIELDS: tuple[tuple[str, str], ...] = (("database", "extra_paths"),)


def default_config_path() -> Path:
    """The default config shipped with the package (monitor.resources: the
    source tree's config/default.yaml, or its copy inside an installed wheel)."""
    from monitor.resources import data_path

    return data_path("config")


class _LineLoader(yaml.SafeLoader):
    """SafeLoader that records the line of every mapping key and rejects
    duplicate keys."""

    key_lines: dict[int, dict]  #: id(mapping) -> key -> 0-based line


def _construct_mapping(loader: _LineLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    loader.flatten_mapping(node)
    out: dict = {}
    lines: dict = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping", node.start_mark, "found an unhashable key", key_node.start_mark
            ) from None
        if key in out:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (first at line {lines[key] + 1})", key_node.start_mark
            )
        out[key] = loader.construct_object(value_node, deep=deep)
        lines[key] = key_node.start_mark.line
    loader.key_lines[id(out)] = lines
    return out


_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)

#: most YAML nodes a config may expand to with its aliases resolved (a config
#: has a few thousand; an alias bomb, billions)
MAX_EXPANDED_NODES = 200_000


def _expanded_nodes(root: yaml.Node) -> int:
    """Number of nodes of ``root`` with every alias expanded, counted over the
    node graph once per node (linear in its size, not in the expansion)."""
    size: dict[int, int] = {}
    order: list[yaml.Node] = []
    stack = [root]
    seen = set()
    while stack:  # depth-first order without recursion; children before parents in ``order`` reversed
        node = stack.pop()
        if id(node) in seen:
            continue
        seen.add(id(node))
        order.append(node)
        if isinstance(node, yaml.SequenceNode):
            stack.extend(node.value)
        elif isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                stack.extend((k, v))
    for node in reversed(order):
        n = 1
        if isinstance(node, yaml.SequenceNode):
            n += sum(size.get(id(c), 1) for c in node.value)
        elif isinstance(node, yaml.MappingNode):
            n += sum(size.get(id(k), 1) + size.get(id(v), 1) for k, v in node.value)
        size[id(node)] = min(n, 1 << 62)
    return size[id(root)]


def parse_yaml(text: str, file: str) -> tuple[Any, dict[str, int]]:
    """Parse YAML text; return the data and a key-path -> 1-based line index."""
    loader = _LineLoader(text)
    loader.key_lines = {}
    try:
        node = loader.get_single_node()
        if node is not None:
            n = _expanded_nodes(node)
            if n > MAX_EXPANDED_NODES:
                raise ConfigError(f"{file}: invalid YAML: its aliases expand to {n:.3g} nodes, more than "
                                  f"{MAX_EXPANDED_NODES}; expected a config without self-multiplying anchors "
                                  "(an alias bomb)")
        data = loader.construct_document(node) if node is not None else None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{file}:{mark.line + 1}:{mark.column + 1}" if mark else file
        problem = " ".join(p for p in (exc.context, exc.problem) if p)
        raise ConfigError(f"{where}: invalid YAML: {problem}; expected a YAML mapping of config sections") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{file}: invalid YAML: {exc}") from None
    finally:
        loader.dispose()
    index: dict[str, int] = {}

    def walk(obj: Any, prefix: str) -> None:
        if isinstance(obj, dict):
            lines = loader.key_lines.get(id(obj), {})
            for k, v in obj.items():
                path = f"{prefix}.{k}" if prefix else str(k)
                if k in lines:
                    index[path] = lines[k] + 1
                walk(v, path)
        elif isinstance(obj, list):
            for i, v in enumerate(obj):
                walk(v, f"{prefix}[{i}]")

    walk(data, "")
    return data, index


def _line_for(path: str, index: dict[str, int]) -> int | None:
    """Line of ``path`` or of its nearest ancestor that has one."""
    while path:
        if path in index:
            return index[path]
        cut = max(path.rfind("."), path.rfind("["))
        path = path[:cut] if cut > 0 else ""
    return None


def _with_line(exc: ConfigError, file: str, index: dict[str, int]) -> ConfigError:
    from monitor.busio.mapping import MappingError

    if isinstance(exc, MappingError):
        exc.file = file
        return ConfigError(exc.format(line_of=lambda p: _line_for(p, index)))
    msg = str(exc)
    prefix = f"{file}: "
    if not msg.startswith(prefix):
        return exc
    rest = msg[len(prefix):]
    parts = rest.split(": ")
    path = parts[0].strip()
    # a section's validate() message may name a deeper key ("mapping: signals.x: ...")
    if len(parts) > 2 and re.fullmatch(r"[A-Za-z_][\w.\[\]]*", parts[1]):
        path = f"{path}.{parts[1]}"
        rest = ": ".join([path, *parts[2:]])
    line = _line_for(path, index)
    if line is None:
        return exc
    return ConfigError(f"{file}:{line}: {rest}")


PACKAGE_PREFIX = "pkg:"


def _package_path(path: str) -> str:
    """``pkg:<package>/<file>``: a file shipped inside an installed Python
    package (e.g. pkg:opendbc/dbc/hyundai_2015_ccan.dbc)."""
    import importlib.util

    spec_text = path[len(PACKAGE_PREFIX):].lstrip("/")
    package, _, rest = spec_text.partition("/")
    try:
        spec = importlib.util.find_spec(package) if package else None
    except (ImportError, ValueError):
        spec = None
    if spec is None or not spec.submodule_search_locations:
        raise ConfigError(
            f"{path}: Python package {package!r} is not installed; expected pkg:<installed package>/<file> (pip install {package})"
        )
    return str(Path(list(spec.submodule_search_locations)[0]) / rest)


def _resolve(path: str | None, base: Path) -> str | None:
    if path is None:
        return None
    if path.startswith(PACKAGE_PREFIX):
        return _package_path(path)
    p = Path(os.path.expanduser(path))
    return str(p if p.is_absolute() else (base / p).resolve())


def _resolve_paths(cfg: StabmonConfig, base: Path) -> StabmonConfig:
    changes: dict[str, Any] = {}
    sections: dict[str, dict[str, Any]] = {}
    for section, name in _PATH_FIELDS:
        value = getattr(getattr(cfg, section), name)
        if value is not None:
            sections.setdefault(section, {})[name] = _resolve(value, base)
    for section, name in _PATH_LIST_FIELDS:
        values = getattr(getattr(cfg, section), name)
        sections.setdefault(section, {})[name] = tuple(_resolve(v, base) for v in values)
    for section, fields in sections.items():
        changes[section] = dataclasses.replace(getattr(cfg, section), **fields)
    out = dataclasses.replace(cfg, **changes)
    return out


def _load(path: str | os.PathLike, check_database: bool):
    file = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{file}: no such config file; expected a YAML file (e.g. config/default.yaml)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{file}: cannot read config file ({exc}); expected a readable UTF-8 YAML file") from None
    data, index = parse_yaml(text, file)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"{file}:1: <top level>: expected a mapping of config sections (bus, database, mapping, vehicle, ...), "
            f"got {type(data).__name__}"
        )
    try:
        cfg = build(StabmonConfig, data, file=file)
    except ConfigError as exc:
        raise _with_line(exc, file, index) from None
    try:
        cfg = _resolve_paths(cfg, Path(file).resolve().parent)
    except ConfigError as exc:
        raise ConfigError(f"{file}: {exc}") from None
    object.__setattr__(cfg, "source", str(Path(file).resolve()))
    mapping = None
    if check_database:
        from monitor.busio.mapping import resolve_mapping

        try:
            mapping = resolve_mapping(cfg)
        except ConfigError as exc:
            raise _with_line(exc, file, index) from None
    return cfg, mapping


def load_config(path: str | os.PathLike, *, check_database: bool = True) -> StabmonConfig:
    """Read, validate and return the config in ``path``.

    With ``check_database`` (default) the databases are loaded and the mapping
    is checked against them (monitor.busio.mapping.resolve_mapping); every
    missing message or signal is named in one error.
    """
    return _load(path, check_database)[0]


def model_config(path: str | os.PathLike | None) -> tuple[StabmonConfig, Path | None]:
    """(config, its folder) for the analysis tools: the file at ``path``
    without its databases checked, or the built-in defaults and no folder
    when ``path`` is None."""
    if not path:
        return StabmonConfig(), None
    return load_config(path, check_database=False), Path(path).resolve().parent


def load_config_and_mapping(path: str | os.PathLike):
    """(StabmonConfig, monitor.busio.mapping.ResolvedMapping) of ``path``: the
    config and its mapping resolved against the loaded databases."""
    return _load(path, True)
