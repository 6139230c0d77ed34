"""Recipes: the one path every front end's YAML takes, and the pieces their schemas share.

    read (``read_yaml``) -> ``base:`` inheritance (``resolve_bases``) -> command-line overrides
    (``apply_overrides``) -> validation (the kind's ``recipe_from_dict``, built on ``build``)

``load(path, overrides, kind)`` is that path; ``mpo validate``, every ``--dry-run`` and every run
command call it, so a recipe that validates is the recipe that runs.

A schema is a tree of dataclasses whose fields carry type hints: ``int``, ``float``, ``str``, ``bool``,
``Literal[...]``, ``X | None``, ``list[X]``, ``dict[str, X]``, ``Any`` or another dataclass.
``build(Schema, data, source)`` checks every key and value and fails with the file, the key path, what
was expected and the nearest valid key:

    recipes/llm/x.yaml: training.learnig_rate: unknown key. Did you mean 'learning_rate'?

No number anywhere in a recipe may be NaN or infinite (``Any``-typed values included): write null
where a schema means "no limit".

``base:`` names one recipe file or a list of them (paths relative to the recipe's folder) whose keys
are merged under this file's: mappings merge key by key, everything else (lists included) is replaced.
Overrides are ``key.sub=value`` (values read as YAML; list items by index, ``stages.1.epochs=2``),
applied after the merge, so they reach keys that only a base defines.

Shared by the schemas: ``ObjectiveSpec`` (a named objective or an objective file, with parameters)
and ``objective_from_spec``, ``find_path``, ``fail`` (the error format), ``print_resolved``.

Every recipe names its ``kind`` at the top. The kinds come from the ``mpo.recipe_kinds`` entry points
of installed front ends (``pyproject.toml``) plus the core's own (``CORE_KINDS``): the core names no
front end.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Mapping

import yaml

from .errors import ConfigError, MPOError, nearest
from .inputs import first_non_finite  # noqa: F401  (part of this module's API)
from .yaml_text import yaml_load

CORE_KINDS: dict[str, str] = {"rl": "mpo.rl.recipe:recipe_from_dict"}


def kinds() -> dict[str, str]:
    """kind -> "module:function" returning the validated recipe for (data, source)."""
    from importlib.metadata import entry_points

    return {**{ep.name: ep.value for ep in entry_points(group="mpo.recipe_kinds")}, **CORE_KINDS}


def fail(source: str, where: str, message: str) -> ConfigError:
    """The one error format: ``file: key.path: what is wrong and the fix``."""
    return ConfigError(f"{source}: {where}: {message}")


# -- loading and overrides -----------------------------------------------------------------------------


def read_yaml(path) -> dict:
    path = Path(path)
    try:
        data = yaml_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such recipe file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder; give the recipe's YAML file") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not UTF-8 text ({e.reason} at byte {e.start}); save the recipe as UTF-8") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot be read ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a recipe is a mapping of keys at the top level, got {type(data).__name__}")
    return data


def _names_other(base: Mapping, top: Mapping) -> bool:
    keys = [k for k in ("name", "file") if k in top]
    return bool(keys) and any(top.get(k) != base.get(k) for k in ("name", "file"))


def _deep_merge(base: Any, top: Any, root: bool = False) -> Any:
    """``top`` over ``base``: mappings merge key by key, except that a mapping naming something else
    (another ``name`` or ``file``: a different objective, stage or dataset) replaces the base's; a
    mapping of list indices patches a list; anything else replaces."""
    if isinstance(base, Mapping) and isinstance(top, Mapping) and (root or not _names_other(base, top)):
        out = dict(base)
        for k, v in top.items():
            out[k] = _deep_merge(base[k], v) if k in base else copy.deepcopy(v)
        return out
    if isinstance(base, list) and isinstance(top, Mapping) and top and all(str(k).isdigit() for k in top):
        out = copy.deepcopy(base)
        for k, v in top.items():
            i = int(k)
            if i >= len(out):
                raise ConfigError(f"list index {i} is out of range (the list has {len(out)} items)")
            out[i] = _deep_merge(out[i], v)
        return out
    return copy.deepcopy(top)


def resolve_bases(data: Mapping, source: str, _seen: tuple = ()) -> dict:
    """``data`` with its ``base:`` files merged underneath (recursively), ``base`` removed."""
    data = dict(data)
    bases = data.pop("base", None)
    if bases is None:
        return data
    if isinstance(bases, str):
        bases = [bases]
    if not isinstance(bases, list) or not all(isinstance(b, str) for b in bases):
        raise fail(source, "base", f"expected a recipe path or a list of them, got {bases!r}")
    folder = Path(source).parent if Path(source).suffix in (".yaml", ".yml") else Path.cwd()
    merged: dict = {}
    for b in bases:
        path = (folder / b).resolve()
        if not path.is_file():
            raise fail(source, "base", f"no such recipe file {b!r} (looked for {path})")
        if str(path) in _seen or str(path) == str(Path(source).resolve()):
            raise fail(source, "base", f"{b!r} includes itself (a cycle of base: files)")
        parent = resolve_bases(read_yaml(path), str(path), _seen + (str(Path(source).resolve()),))
        merged = _deep_merge(merged, parent, root=True)
    try:
        return _deep_merge(merged, data, root=True)
    except ConfigError as e:
        raise fail(source, "base", f"cannot apply this file's keys over its base: {e}") from None


def parse_key_values(items, source: str = "command line") -> list[tuple[str, Any]]:
    """``key=value`` items as (key, value) pairs, values read as YAML (numbers, booleans,
    {name: tsallis, q: 1.5}). ``dict(...)`` of it is the flat form hyper-parameter options take."""
    out = []
    for item in items or []:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"{source}: {item!r} is not key.sub=value")
        try:
            out.append((key.strip(), yaml_load(raw)))
        except yaml.YAMLError as e:
            raise ConfigError(f"{source}: {key.strip()}: value is not valid YAML: {e}") from None
    return out


def apply_overrides(data: Mapping, overrides: list[str], source: str = "command line") -> dict:
    """A copy of ``data`` with each ``a.b.c=value`` applied (values parsed as YAML)."""
    out = copy.deepcopy(dict(data))
    for key, value in parse_key_values(overrides, source):
        parts = key.split(".")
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


def check_field_types(schema, data: Mapping, source: str, where: str) -> None:
    """The values of a partial mapping checked against the types of ``schema``'s fields of the same
    names (the caller has checked the names): for settings merged before the dataclass is built."""
    hints = typing.get_type_hints(schema)
    for key, value in data.items():
        _check(hints[key], value, f"{where}.{key}", source)


def build(schema, data, source: str, where: str = ""):
    """An instance of the dataclass ``schema`` from ``data``, every key and value checked."""
    if not where and isinstance(data, Mapping):
        bad = first_non_finite(data)
        if bad:
            raise fail(source, bad, "expected a finite number, got NaN or infinity (no recipe value may be; "
                                    "where a key allows no limit, write null)")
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
            if (name == "seed" or name.endswith("_seed")) and isinstance(kwargs[name], int) and kwargs[name] < 0:
                raise fail(source, f"{prefix}{name}", f"expected an integer >= 0, got {kwargs[name]} (seeds seed "
                                                      "NumPy's and JAX's generators, which take none below 0)")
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


# -- the one path ---------------------------------------------------------------------------------------


def start_run(r, kind: str, source: str | None = None, **info):
    """The preamble every run command shares once its recipe is resolved: the run folder at
    ``r.output_dir`` started with the resolved recipe, the run's kind, the recipe file and the seed
    (``mpo.run_folder.RunFolder.start``: a different recipe there is refused). Returns (folder, started);
    started is False when the folder holds this recipe's finished run."""
    from .run_folder import RunFolder

    folder = RunFolder(r.output_dir)
    return folder, folder.start(dump_yaml(r), kind=kind, recipe=source, seed=r.seed, **info)


def load(path, overrides: list[str] = (), kind: str | tuple[str, ...] | None = None):
    """Read, merge ``base:`` files, apply overrides, validate: what every command does with a recipe.
    Returns whatever the kind's builder returns; ``kind`` (if given) is the kind (or the kinds) the
    command takes."""
    path = Path(path)
    data = resolve_bases(read_yaml(path), str(path))
    data = apply_overrides(data, list(overrides), source=f"{path} (overrides)")
    found, known = data.get("kind"), kinds()
    if found is None:
        raise fail(str(path), "kind", f"required key is missing (one of {', '.join(known)})")
    takes = (kind,) if isinstance(kind, str) else kind
    if takes is not None and found not in takes:
        raise fail(str(path), "kind", f"this command takes a {' or '.join(repr(k) for k in takes)} recipe, the file "
                                      f"is {found!r}")
    if found not in known:
        raise fail(str(path), "kind", f"expected one of {', '.join(known)}, got {found!r}.{nearest(str(found), known)}")
    module, func = known[found].split(":")
    try:
        builder = getattr(importlib.import_module(module), func)
    except ModuleNotFoundError as e:
        raise fail(str(path), "kind", f"recipes of kind {found!r} need {module}, which is not available ({e})") from None
    return builder(data, str(path))


def validate_file(path, overrides: list[str] = ()):
    """Validate without running: returns the recipe or raises ConfigError naming file and key."""
    return load(path, overrides)


def print_resolved(recipe) -> None:
    """What ``--dry-run`` prints: the resolved recipe as YAML."""
    print(dump_yaml(recipe), end="")


def default_name(name: str | None, source: str | None, fallback: str) -> str:
    """A recipe's ``name``, else its file's stem, else ``fallback``."""
    return name or (Path(source).stem if source else fallback)


# -- shared schema parts -----------------------------------------------------------------------------------

SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


def check_folder_name(value: str, source: str, where: str) -> str:
    """A name that becomes a folder: letters, digits, '_', '.', '-', not starting with '.' (no '..', no '/')."""
    if not isinstance(value, str) or not SAFE_NAME.fullmatch(value) or ".." in value:
        raise fail(source, where, f"{value!r}: use letters, digits, '_', '.' and '-' only, starting with a letter "
                                  "or digit (it names a folder)")
    return value


def label_folder(label: str) -> str:
    """The folder a table row's label names: anything but letters, digits, '_', '.', '-' as '-', without
    leading or trailing '-' and '.' (so no label names '.', '..' or a hidden folder)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", label).strip("-.")


def check_label_folders(labels, source: str, where, folder=label_folder) -> None:
    """Refuse row labels whose folder (``folder(label)``) is empty of letters and digits, or that two labels
    share; ``where(i)`` is the i-th label's key path."""
    seen = {}
    for i, label in enumerate(labels):
        f = folder(label)
        if not re.search(r"[A-Za-z0-9]", f):
            raise fail(source, where(i), f"{label!r}: a label needs a letter or digit (it names the row's cell "
                                         "folder), e.g. 'DPO' or 'TA-MPO (t^2)'")
        if f in seen:
            raise fail(source, where(i), f"{label!r} and {labels[seen[f]]!r} both name the cell folder {f!r}; make "
                                         "the labels differ in letters or digits")
        seen[f] = i


def find_path(p: str, source: str, also=()) -> Path | None:
    """A path as a user means it: absolute, or relative to the current folder, the recipe's folder, then
    each folder in ``also``. None if it exists in none of them."""
    cand = Path(p).expanduser()
    if cand.is_absolute():
        return cand if cand.exists() else None
    for base in (Path.cwd(), Path(source).parent, *also):
        if (base / cand).exists():
            return (base / cand).resolve()
    return None


@dataclass
class ObjectiveSpec:
    """An objective in a recipe: a ``name`` from ``mpo objectives`` or an objective ``file``, with ``params``."""

    name: str | None = None
    file: str | None = None
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if (self.name is None) == (self.file is None):
            raise ConfigError("expected exactly one of 'name' (an objective, see `mpo objectives`) or 'file' "
                              "(an objective file, e.g. one `mpo discover` wrote)")


def objective_from_spec(spec: ObjectiveSpec, source: str, where: str, params: Mapping | None = None,
                        params_where: str | None = None):
    """The ``mpo.Objective`` a spec names, with ``params`` (default: the spec's) on top; errors name
    ``where.name``, ``where.file`` or ``params_where`` (default ``where.params``)."""
    from .objective_file import load_objective
    from .objectives import Objective

    params = dict(spec.params if params is None else params)
    pwhere = params_where or f"{where}.params"
    if spec.file is not None:
        found = find_path(spec.file, source)
        if found is None or not found.is_file():
            raise fail(source, f"{where}.file", f"no such objective file {spec.file!r} (looked in the current "
                                                f"folder and in {Path(source).parent})")
        try:
            obj = load_objective(found)
            return obj.replace(**params) if params else obj
        except MPOError as e:
            raise fail(source, f"{where}.file" if not params else pwhere, str(e)) from None
    try:
        return Objective(spec.name, params)
    except ConfigError as e:
        msg = str(e)
        raise fail(source, f"{where}.name" if msg.startswith("unknown objective") else pwhere, msg) from None
