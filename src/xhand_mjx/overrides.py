"""One override syntax for the frozen config dataclasses: "a.b.c=value".

`xhand train --set train.sac.bc_weight=0.2 --set env.physics.impratio=10` and the experiments
read their settings through `apply`: the dotted path names nested dataclass fields under a root
(a field of config.RunConfig: "train", the TrainConfig, or "env", the EnvConfig), and the value is read as that field's type:

- bool: true/false, yes/no, on/off, 1/0;
- int, float, str: as written (an int field refuses "0.5");
- a tuple: entries separated by commas (`train.net.point_mlp=64,128`), each read as the
  default's entry type; an empty value is the empty tuple;
- a field that may be None: "none" sets None.

A wrong path or value raises OverrideError naming the key and, for a wrong field, the fields
there are, before any slow work.
"""

from __future__ import annotations

import dataclasses
import types
import typing


class OverrideError(ValueError):
    """An override that names no field, or a value that is not of the field's type."""


TRUE, FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")


def _hint(config, name: str):
    """The type annotation of field `name` of dataclass instance `config`."""
    return typing.get_type_hints(type(config))[name]


def _read(hint, default, text: str, key: str):
    """`text` read as a value of type `hint` (the field's annotation; `default` its current value)."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        if text.lower() in ("none", "null"):
            if type(None) not in args:
                raise OverrideError(f"{key} cannot be none")
            return None
        (hint,) = [a for a in args if a is not type(None)][:1] or (str,)
        args = typing.get_args(hint)
    origin = typing.get_origin(hint) or hint
    if text.lower() in ("none", "null") and origin is not str:
        raise OverrideError(f"{key} cannot be none")
    try:
        if origin is bool:
            if text.lower() not in TRUE + FALSE:
                raise ValueError(f"not a truth value (use {'/'.join(TRUE[1:3])} or {'/'.join(FALSE[1:3])})")
            return text.lower() in TRUE
        if origin is tuple:
            entry = args[0] if args else (type(default[0]) if default else str)
            return tuple(_read(entry, None, t.strip(), key) for t in text.split(",") if t.strip())
        if origin is int:
            return int(text)
        if origin is float:
            return float(text)
        if origin is str:
            return text
    except ValueError as e:
        raise OverrideError(f"{key}={text}: {e}") from None
    raise OverrideError(f"{key} is a {getattr(origin, '__name__', origin)}, which --set cannot write")


def apply(roots, item: str):
    """`roots` with the one override `item` ("root.field.field=value") applied: a dataclass whose
    fields are the roots (config.RunConfig: env, train), or a dict of them ({"c": SomeConfig});
    a new one of the same kind, the configs are never changed in place."""
    if dataclasses.is_dataclass(roots):
        fields = {f.name: getattr(roots, f.name) for f in dataclasses.fields(roots)}
        return dataclasses.replace(roots, **apply(fields, item))
    key, eq, text = item.partition("=")
    key = key.strip()
    if not eq or not key:
        raise OverrideError(f"{item!r} is not of the form key=value (e.g. train.sac.bc_weight=0.2)")
    root, *path = key.split(".")
    if root not in roots:
        raise OverrideError(f"{key}: unknown root {root!r}; use one of {', '.join(sorted(roots))}")
    if not path:
        raise OverrideError(f"{key}: name a field under {root} (e.g. {root}.<field>)")

    def replaced(config, names, at):
        if not dataclasses.is_dataclass(config):
            raise OverrideError(f"{at} is not a group of settings (it is {config!r})")
        fields = [f.name for f in dataclasses.fields(config)]
        name = names[0]
        if name not in fields:
            raise OverrideError(f"{at} has no field {name!r}; its fields: {', '.join(fields)}")
        here = f"{at}.{name}"
        old = getattr(config, name)
        if len(names) > 1:
            new = replaced(old, names[1:], here)
        else:
            if dataclasses.is_dataclass(old):
                raise OverrideError(
                    f"{here} is a group of settings; set one of its fields "
                    f"({', '.join(f.name for f in dataclasses.fields(old))})"
                )
            new = _read(_hint(config, name), old, text.strip(), here)
        try:
            return dataclasses.replace(config, **{name: new})
        except (TypeError, ValueError) as e:  # a dataclass that checks its fields
            raise OverrideError(f"{key}={text}: {e}") from None

    return roots | {root: replaced(roots[root], path, root)}


def apply_all(roots, items):
    """`apply` of every override in `items`, in order (a later one wins)."""
    for item in items:
        roots = apply(roots, item)
    return roots


def changed(config, default) -> list[str]:
    """The "field.field=value" overrides that turn `default` into `config` (two instances of one
    dataclass), leaves only: what a run changed, in the syntax `apply` reads (without the root)."""
    out = []
    for f in dataclasses.fields(config):
        a, b = getattr(config, f.name), getattr(default, f.name)
        if dataclasses.is_dataclass(a) and dataclasses.is_dataclass(b) and type(a) is type(b):
            out += [f"{f.name}.{c}" for c in changed(a, b)]
        elif a != b:
            text = (
                ",".join(map(str, a))
                if isinstance(a, tuple)
                else "none"
                if a is None
                else str(a).lower()
                if isinstance(a, bool)
                else str(a)
            )
            out.append(f"{f.name}={text}")
    return out
