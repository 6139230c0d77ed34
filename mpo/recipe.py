"""Recipes: YAML files validated against a schema of dataclasses before any work starts.

A schema is a tree of (frozen or plain) dataclasses whose fields carry type hints: ``int``, ``float``,
``str``, ``bool``, ``Literal[...]``, ``X | None``, ``list[X]``, ``dict[str, X]``, ``Any`` or another
dataclass. ``build(Schema, data, source)`` checks every key and value and fails with the file, the key
path, what was expected and the nearest valid key:

    recipes/llm/x.yaml: training.learnig_rate: unknown key. Did you mean 'learning_rate'?

Command-line overrides are ``key.sub=value`` (values read as YAML; list items by index,
``stages.1.epochs=2``), applied to the raw mapping before validation so they are checked the same way.

Every recipe names its ``kind`` at the top (``llm``, ``mujoco``, ...); ``validate_file`` finds the
schema of that kind in ``KINDS`` (module paths, imported only when needed).
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import types
import typing
from pathlib import Path
from typing import Any, Literal, Mapping

import yaml

from .errors import ConfigError, nearest

# kind -> "module:function" returning the validated recipe for (data, source); filled by front ends.
KINDS: dict[str, str] = {
    "llm": "llm.recipe:recipe_from_dict",
    "mujoco": "bench_mujoco.recipe:recipe_from_dict",
    "rl": "mpo.rl.recipe:recipe_from_dict",
}


# -- loading and overrides -----------------------------------------------------------------------------


class _Loader(yaml.SafeLoader):
    """Safe YAML that also reads 1e-6 and 5E+3 as numbers (PyYAML's YAML 1.1 reads them as strings)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    __import__("re").compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        __import__("re").X,
    ),
    list("-+0123456789."),
)


def _no_duplicate_keys(loader, node, deep=False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"key {key!r} appears twice in one mapping (the second would silently replace the "
                            f"first); keep one", key_node.start_mark)
        seen.add(key)
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                        lambda loader, node: _no_duplicate_keys(loader, node))


def yaml_load(text: str):
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass


def read_yaml(path) -> dict:
    path = Path(path)
    try:
        data = yaml_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such recipe file") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a recipe is a mapping of keys at the top level, got {type(data).__name__}")
    return data


def apply_overrides(data: Mapping, overrides: list[str], source: str = "command line") -> dict:
    """A copy of ``data`` with each ``a.b.c=value`` applied (values parsed as YAML)."""
    out = copy.deepcopy(dict(data))
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"{source}: override {item!r} is not key.sub=value")
        try:
            value = yaml_load(raw)
        except yaml.YAMLError as e:
            raise ConfigError(f"{source}: override {key}: value is not valid YAML: {e}") from None
        parts = key.strip().split(".")
        node = out
        for i, part in enumerate(parts[:-1]):
            where = ".".join(parts[: i + 1])
            if isinstance(node, list):
                node = node[_index(part, node, where, source)]
            else:
                node = node.setdefault(part, {})
            if not isinstance(node, (dict, list)):
                raise ConfigError(f"{source}: override {key}: {where} is a value, not a section")
        last = parts[-1]
        if isinstance(node, list):
            node[_index(last, node, key, source)] = value
        else:
            node[last] = value
    return out


def _index(part, node, where, source):
    if not part.isdigit() or int(part) >= len(node):
        raise ConfigError(f"{source}: override {where}: expected a list index below {len(node)}, got {part!r}")
    return int(part)


# -- validation ----------------------------------------------------------------------------------------


def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is list:
        return f"a list of {_type_name(typing.get_args(tp)[0])}"
    if origin is dict:
        return f"a mapping of {_type_name(typing.get_args(tp)[1])}"
    if dataclasses.is_dataclass(tp):
        return f"a mapping ({tp.__name__})"
    return {int: "an integer", float: "a number", str: "a string", bool: "true or false", type(None): "null"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _check(tp, value, where: str, source: str):
    fail = lambda: ConfigError(f"{source}: {where}: expected {_type_name(tp)}, got {value!r}")  # noqa: E731
    if tp is Any:
        return value
    origin = typing.get_origin(tp)
    if origin is Literal:
        if value not in typing.get_args(tp):
            choices = [str(a) for a in typing.get_args(tp)]
            raise ConfigError(f"{source}: {where}: expected {_type_name(tp)}, got {value!r}.{nearest(str(value), choices)}")
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _check(a, value, where, source)
            except ConfigError as e:
                errors.append(e)
        if len(errors) == 1:
            raise errors[0]
        raise fail()
    if origin is list:
        if not isinstance(value, list):
            raise fail()
        (item,) = typing.get_args(tp)
        return [_check(item, v, f"{where}.{i}", source) for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, Mapping):
            raise fail()
        _, item = typing.get_args(tp)
        return {str(k): _check(item, v, f"{where}.{k}", source) for k, v in value.items()}
    if dataclasses.is_dataclass(tp):
        return build(tp, value, source, where)
    if tp is bool:
        if not isinstance(value, bool):
            raise fail()
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise fail()
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise fail()
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise fail()
        return value
    if isinstance(tp, type) and not isinstance(value, tp):
        raise fail()
    return value


def build(schema, data, source: str, where: str = ""):
    """An instance of the dataclass ``schema`` from ``data``, every key and value checked."""
    prefix = f"{where}." if where else ""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: {where or 'recipe'}: expected a mapping ({schema.__name__}), got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(schema) if f.init}
    for key in data:
        if key not in fields:
            raise ConfigError(
                f"{source}: {prefix}{key}: unknown key.{nearest(str(key), fields)} "
                f"Valid keys{' of ' + where if where else ''}: {', '.join(fields)}"
            )
    hints = typing.get_type_hints(schema)
    kwargs = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _check(hints[name], data[name], f"{prefix}{name}", source)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{source}: {prefix}{name}: required key is missing ({_type_name(hints[name])})")
    try:
        obj = schema(**kwargs)
    except ConfigError as e:
        raise ConfigError(f"{source}: {where or 'recipe'}: {e}") from None
    return obj


def to_dict(obj) -> Any:
    """A validated recipe back as plain data (what a run writes as its resolved recipe)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, list):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def dump_yaml(obj) -> str:
    return yaml.safe_dump(to_dict(obj), sort_keys=False)


# -- kinds ------------------------------------------------------------------------------------------------


def load(path, overrides: list[str] = (), kind: str | None = None):
    """Read, override and validate a recipe file; returns whatever its kind's builder returns."""
    path = Path(path)
    data = apply_overrides(read_yaml(path), list(overrides), source=f"{path} (overrides)")
    found = data.get("kind")
    if found is None:
        raise ConfigError(f"{path}: kind: required key is missing (one of {', '.join(KINDS)})")
    if kind is not None and found != kind:
        raise ConfigError(f"{path}: kind: this command takes a {kind!r} recipe, the file is {found!r}")
    if found not in KINDS:
        raise ConfigError(f"{path}: kind: expected one of {', '.join(KINDS)}, got {found!r}.{nearest(str(found), KINDS)}")
    module, func = KINDS[found].split(":")
    try:
        builder = getattr(importlib.import_module(module), func)
    except ModuleNotFoundError as e:
        raise ConfigError(f"{path}: recipes of kind {found!r} need {module}, which is not available ({e})") from None
    return builder(data, str(path))


def validate_file(path, overrides: list[str] = ()):
    """Validate without running: returns the recipe or raises ConfigError naming file and key."""
    return load(path, overrides)
