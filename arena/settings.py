"""Settings dataclasses whose fields carry their own help text, and command-line options built from them.

A setting's default and meaning are written once, in its dataclass field (`setting(default, help)`, or any
`dataclasses.field` with `metadata={"help": ...}`); `options_from` turns fields into typer options, so a
default cannot drift between the library and the `arena` command. Typer reads a command's options from its
signature, so `options_from` gives the command a signature with one keyword parameter per field and hands the
command each group's parsed values as a dict of field name to value.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import inspect
import types
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, NamedTuple

SCALARS = (int, float, str, bool, Path)


def setting(default: Any, help: str) -> Any:
    """A dataclass field with its `--help` text."""
    return dataclasses.field(default=default, metadata={"help": help})


class Fields(NamedTuple):
    """The fields of a settings dataclass that become options: all but `exclude` (or only `only`), each
    `--<name>` unless renamed. `cls` may be given as "module:Class", imported only when the options are built
    (so that `arena --help` does not import the learners)."""

    cls: type | str
    exclude: tuple[str, ...] = ()
    only: tuple[str, ...] | None = None
    rename: Mapping[str, str] = types.MappingProxyType({})

    def dataclass(self) -> type:
        if isinstance(self.cls, type):
            return self.cls
        module, _, name = self.cls.partition(":")
        found: type = getattr(importlib.import_module(module), name)
        return found

    def selected(self) -> list[dataclasses.Field[Any]]:
        cls = self.dataclass()
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = (set(self.exclude) | set(self.only or ()) | set(self.rename)) - set(fields)
        if unknown:
            raise TypeError(f"{cls.__name__} has no fields {sorted(unknown)}")
        names = self.only if self.only is not None else [n for n in fields if n not in self.exclude]
        return [fields[name] for name in names]


def _option_type(annotation: Any) -> tuple[Any, bool]:
    """(the type typer parses, whether the value is a comma-separated tuple of ints)."""
    if annotation in SCALARS:
        return annotation, False
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is tuple and args == (int, ...):
        return str, True
    if typing.get_origin(annotation) in (typing.Union, types.UnionType) and len(args) == 2 and type(None) in args:
        inner = next(arg for arg in args if arg is not type(None))
        if inner in SCALARS:
            return inner | None, False
    raise TypeError(f"no command-line option for a field of type {annotation!r}")


def parse_ints(text: str, option: str) -> tuple[int, ...]:
    """'64,64' -> (64, 64); a usage error naming the option otherwise."""
    import typer

    try:
        values = tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise typer.BadParameter(f"must be comma-separated integers, got {text!r}", param_hint=option) from None
    if not values:
        raise typer.BadParameter("is empty", param_hint=option)
    return values


class Option(NamedTuple):
    group: str
    field: str
    flag: str
    is_tuple: bool
    parameter: inspect.Parameter


def options(group: str, spec: Fields) -> list[Option]:
    """One keyword parameter per selected field, annotated as a typer option with the field's help."""
    import typer

    cls = spec.dataclass()
    hints = typing.get_type_hints(cls)
    built = []
    for field in spec.selected():
        if "help" not in field.metadata:
            raise TypeError(f"{cls.__name__}.{field.name} has no help text (metadata={{'help': ...}})")
        if field.default is dataclasses.MISSING:
            raise TypeError(f"{cls.__name__}.{field.name} has no default to offer as an option")
        kind, is_tuple = _option_type(hints[field.name])
        name = spec.rename.get(field.name, field.name)
        flag = "--" + name.replace("_", "-")
        default = ",".join(map(str, field.default)) if is_tuple else field.default
        annotation = typing.Annotated[kind, typer.Option(flag, help=field.metadata["help"])]  # type: ignore[valid-type]
        parameter = inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=annotation)
        built.append(Option(group, field.name, flag, is_tuple, parameter))
    return built


class CommandWithSettings:
    """A command whose signature (what typer reads) is its own parameters, less the groups, plus one option
    per field of each group; it is built on first use. Calling it groups the values back."""

    def __init__(self, command: Callable[..., Any], groups: Mapping[str, Fields]) -> None:
        self.command, self.groups = command, groups
        self.__name__, self.__qualname__ = command.__name__, command.__qualname__
        self.__doc__, self.__module__ = command.__doc__, command.__module__

    @functools.cached_property
    def options(self) -> list[Option]:
        built = [option for group, spec in self.groups.items() for option in options(group, spec)]
        names = [option.parameter.name for option in built]
        clashes = set(names) & set(inspect.signature(self.command).parameters) - set(self.groups)
        if clashes or len(set(names)) < len(names):
            raise TypeError(f"{self.__name__}: options defined twice: {sorted(clashes) or names}")
        return built

    @functools.cached_property
    def __signature__(self) -> inspect.Signature:
        written = inspect.signature(self.command, eval_str=True)
        kept = [p for name, p in written.parameters.items() if name not in self.groups]
        return written.replace(parameters=[*kept, *(option.parameter for option in self.options)])

    @property
    def __annotations__(self) -> dict[str, Any]:  # type: ignore[override]
        return {p.name: p.annotation for p in self.__signature__.parameters.values()}

    def __call__(self, **values: Any) -> Any:
        grouped: dict[str, dict[str, Any]] = {group: {} for group in self.groups}
        for option in self.options:
            value = values.pop(option.parameter.name)
            grouped[option.group][option.field] = parse_ints(value, option.flag) if option.is_tuple else value
        return self.command(**values, **grouped)


def options_from(**groups: Fields | type | str) -> Callable[[Callable[..., Any]], CommandWithSettings]:
    """Decorate a typer command: each group's fields become options, and the command is called with the
    group's values as a keyword argument of the group's name (a dict of field name to value)."""

    def decorate(command: Callable[..., Any]) -> CommandWithSettings:
        return CommandWithSettings(command, {group: spec if isinstance(spec, Fields) else Fields(spec)
                                             for group, spec in groups.items()})

    return decorate
