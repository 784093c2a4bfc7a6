"""Frozen-dataclass configs: JSON round trips and dotted-path overrides.

Every run writes its resolved config as JSON (:func:`to_dict`); :func:`from_dict` rebuilds
the exact dataclass (nested dataclasses and tuples included) and refuses unknown fields, and
:func:`override` sets fields by dotted path (``"env.scene.clearance"``, ``"sac.actor_lr"``),
which is what ``--set`` and the sweep grid use.

A field that holds one of several dataclasses (an env config's scene: each task has its own)
is annotated ``Annotated[Protocol, Tagged(key, classes)]``: :func:`to_dict` writes the value's
tag beside its fields and :func:`from_dict` builds the class the tag names (:class:`Tagged`).
"""

from __future__ import annotations

import dataclasses
import json
import typing
from collections.abc import Callable
from typing import Any


@dataclasses.dataclass(frozen=True)
class Tagged:
    """Annotation of a field that holds one of several dataclasses, told apart in JSON by a tag
    (``scene: Annotated[Scene, Tagged("task", scene_classes)]``).

    ``classes()`` maps each tag to its class (called when a dict is read, so classes may
    register after the field is declared); a class's tag is its class attribute ``key``.
    :func:`to_dict` writes ``{key: tag, **fields}``; :func:`from_dict` builds ``classes()[tag]``
    from the other entries. A dict without the tag (written before there were tags) is read
    as the first class, in ``classes()``'s order, whose fields accept it."""

    key: str
    classes: Callable[[], dict[str, type]]

    def tag_of(self, value: Any) -> str:
        return getattr(type(value), self.key)

    def read(self, value: dict, where: str) -> Any:
        """The dataclass a dict written by :func:`to_dict` (tagged or not) describes; a dict
        that no class accepts is returned as it is (the caller reports the type mismatch)."""
        classes = self.classes()
        if self.key in value:
            tag = value[self.key]
            if tag not in classes:
                raise ValueError(f"{where}: unknown {self.key} {tag!r}; registered: {sorted(classes)}")
            return from_dict(classes[tag], {k: v for k, v in value.items() if k != self.key}, where)
        for cls in classes.values():  # untagged (older JSON): the first class that accepts the fields
            try:
                return from_dict(cls, value, where)
            except (TypeError, ValueError):
                continue
        return value


def _tag_of_hint(tp) -> Tagged | None:
    """The :class:`Tagged` annotation of a field type, if any."""
    if typing.get_origin(tp) is typing.Annotated:
        return next((m for m in tp.__metadata__ if isinstance(m, Tagged)), None)
    return None


def to_dict(cfg: Any) -> dict:
    """Plain-JSON dict of a (nested) dataclass config (with the tag of every :class:`Tagged` field)."""
    return json.loads(json.dumps(_with_tags(cfg, dataclasses.asdict(cfg)), default=str))


def _with_tags(obj: Any, d: dict) -> dict:
    """``d`` (``dataclasses.asdict(obj)``) with each :class:`Tagged` field's tag written first among its fields."""
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            sub = _with_tags(v, d[f.name])
            tag = _tag_of_hint(hints[f.name])
            if tag is not None:
                if tag.key in sub:
                    raise ValueError(f"{type(v).__name__} has a field named {tag.key!r}, the key of its tag")
                sub = {tag.key: tag.tag_of(v), **sub}
            d[f.name] = sub
    return d


def _hints(cls) -> dict:
    return typing.get_type_hints(cls, include_extras=True)


def _coerce(tp, value, where: str):
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Annotated:
        tag = _tag_of_hint(tp)
        if tag is not None:
            return tag.read(value, where) if isinstance(value, dict) else value
        return _coerce(args[0], value, where)
    if dataclasses.is_dataclass(tp) and isinstance(value, dict):
        return from_dict(tp, value, where)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", typing.Union)):
        if value is None:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(a, value, where)
            except (TypeError, ValueError):
                continue
        return value
    if origin is tuple and isinstance(value, (list, tuple)):
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, where) for v in value)
        return tuple(_coerce(a, v, where) for a, v in zip(args, value)) if args else tuple(value)
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def type_name(tp) -> str:
    """A readable name of a field type (``float``, ``tuple[float, ...]``, ``int | None``)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Annotated:
        return type_name(args[0])
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", typing.Union)):
        return " | ".join(type_name(a) for a in args)
    if origin is typing.Literal:
        return " | ".join(repr(a) for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"tuple[{type_name(args[0])}, ...]"
        return f"tuple[{', '.join(type_name(a) for a in args)}]"
    if tp is type(None):
        return "None"
    return getattr(tp, "__name__", str(tp))


def conforms(tp, value) -> bool:
    """Whether ``value`` (after :func:`_coerce`) is of field type ``tp``."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is typing.Any:
        return True
    if origin is typing.Annotated:
        tag = _tag_of_hint(tp)
        if tag is not None:
            return isinstance(value, tuple(tag.classes().values()))
        return conforms(args[0], value)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", typing.Union)):
        return any(conforms(a, value) for a in args)
    if origin is typing.Literal:
        return value in args
    if tp is type(None):
        return value is None
    if tp is bool:
        return isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is str:
        return isinstance(value, str)
    if origin is tuple:
        if not isinstance(value, tuple):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(conforms(args[0], v) for v in value)
        return not args or (len(args) == len(value) and all(conforms(a, v) for a, v in zip(args, value)))
    if dataclasses.is_dataclass(tp):
        return isinstance(value, tp)
    return True


def _checked(tp, value, where: str):
    new = _coerce(tp, value, where)
    if not conforms(tp, new):
        raise ValueError(f"{where}: expected {type_name(tp)}, got {value!r}")
    return new


def from_dict(cls, data: dict, where: str = "config"):
    """Rebuild dataclass ``cls`` from :func:`to_dict` output; unknown fields raise ``ValueError``."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected an object for {cls.__name__}, got {type(data).__name__}")
    migrate = getattr(cls, "migrate_dict", None)
    if migrate is not None:  # a class may read the dicts of older versions of itself
        data = migrate(data)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{where}: unknown {cls.__name__} fields {unknown}")
    hints = _hints(cls)
    kwargs = {k: _checked(hints[k], v, f"{where}.{k}") for k, v in data.items()}
    return cls(**kwargs)


def field_paths(cfg: Any, prefix: str = "") -> dict[str, Any]:
    """Every field of a nested dataclass by dotted path -> value."""
    out = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        out[prefix + f.name] = v
        if dataclasses.is_dataclass(v):
            out.update(field_paths(v, prefix + f.name + "."))
    return out


def resolve_path(cfg: Any, key: str) -> str:
    """The full dotted path for ``key``: itself, or the unique field whose path ends with it."""
    paths = field_paths(cfg)
    if key in paths:
        return key
    matches = [p for p in paths if p == key or p.endswith("." + key)]
    if len(matches) != 1:
        hint = f"; did you mean one of {matches}?" if matches else ""
        raise ValueError(f"unknown config field {key!r}{hint}")
    return matches[0]


class _Leaf(typing.NamedTuple):
    key: str  # the dotted path as given (for messages)
    value: Any


def override(cfg: Any, overrides: dict[str, Any] | None) -> Any:
    """``cfg`` with each ``{dotted.path: value}`` set; values are coerced to the field's type.

    All assignments land together (one ``dataclasses.replace`` per config level), so checks
    that relate fields (``replay_capacity`` must hold one step of ``num_envs`` envs) see
    the final values whatever order the assignments come in."""
    tree: dict[str, Any] = {}
    for key, value in (overrides or {}).items():
        path = resolve_path(cfg, key).split(".")
        node = tree
        for part in path[:-1]:
            node = node.setdefault(part, {})
            if isinstance(node, _Leaf):
                raise ValueError(f"{key}: {part} is set as a whole by {node.key}; set one or the other")
        if isinstance(node.get(path[-1]), dict):
            raise ValueError(f"{key} is a group of fields that other assignments set field by field")
        node[path[-1]] = _Leaf(key, value)
    return _apply(cfg, tree) if tree else cfg


def _apply(obj: Any, tree: dict[str, Any]) -> Any:
    hints = _hints(type(obj))
    changes = {}
    for name, sub in tree.items():
        if isinstance(sub, _Leaf):
            if dataclasses.is_dataclass(getattr(obj, name)) and not isinstance(sub.value, dict):
                raise ValueError(f"{sub.key} is a group of fields; set one of its fields instead")
            changes[name] = _checked(hints[name], sub.value, sub.key)
        else:
            changes[name] = _apply(getattr(obj, name), sub)
    return dataclasses.replace(obj, **changes)


def parse_assignments(items: typing.Iterable[str]) -> dict[str, Any]:
    """``["a.b=1", "c=\\"x\\""]`` -> ``{"a.b": 1, "c": "x"}`` (values JSON, else strings)."""
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"expected FIELD=VALUE (JSON value), got {item!r}")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = json.loads(v)
        except json.JSONDecodeError:
            out[k.strip()] = v
    return out
