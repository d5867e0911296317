"""Configuration from dataclasses: flags, environment and YAML derived from the fields (as lerobot does).

A service's config is a dataclass whose fields are its own settings and *sections*: the config of
its logic (a ``CaregiverSettings``, a ``BusConfig``) nested whole. Each field says what it means in
its metadata::

    @dataclass
    class Config(ServiceConfig):
        calibration: str = setting("", "grasp-rule YAML; empty = the shipped calibration.yaml")
        person: CaregiverSettings = section(CaregiverSettings, flags={"noise_m": "m, std of the aim"})

Every leaf an operator may set gets a flat name, its own field name unless ``name=`` gives another:
the flag ``--noise-m`` and the variable ``GRASPLING_NOISE_M``. Flat names must be unique in a
config (:func:`flag_leaves` raises :class:`ConfigError` otherwise). The sources, each overriding
the one before: the dataclass defaults, a YAML file (``--config FILE``; nested mappings for
sections, or the flat names at the top), the environment, the flags::

    graspling run caregiver-sim --config person.yaml --noise-m 0.005
    GRASPLING_NOISE_M=0.005 graspling run caregiver-sim

The bus flags every command takes (``--ns --mode --connect --listen --zenoh-config``) are the flag
leaves of :class:`~graspling.shared.session.BusConfig`; :func:`add_bus_arguments` adds them to any
parser, so the services and the CLI read them the same way.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import types
import typing
from collections.abc import Iterator, Mapping
from dataclasses import MISSING, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import yaml

if TYPE_CHECKING:  # shared.session declares BusConfig's fields with setting(): imported where used
    from graspling.shared.session import BusConfig

C = TypeVar("C")

ENV_PREFIX = "GRASPLING_"

_HELP = "help"  # what the field means, units first
_NAME = "flat_name"  # the leaf's flat name when its field name would not do (renamed, or unclear)
_ALIASES = "aliases"  # more flags for the same leaf, e.g. --ns for --namespace
_CHOICES = "choices"
_METAVAR = "metavar"
_FLAG = "flag"  # False: set by YAML only
_SECTION_FLAGS = "section_flags"  # a section's leaves (dotted paths) that are flags, with their help
_SECTION_NAMES = "section_names"  # a section's leaves (dotted paths) with another flat name


class ConfigError(ValueError):
    """A config dataclass that cannot be turned into flags (two leaves with one flat name, ...)."""


def setting(
    default: Any = MISSING,
    help: str = "",
    *,
    default_factory: Any = MISSING,
    name: str | None = None,
    aliases: tuple[str, ...] = (),
    choices: tuple[str, ...] | None = None,
    metavar: str | None = None,
    flag: bool = True,
) -> Any:
    """A config field with its help (units first): ``rate_hz: float = setting(30.0, "Hz, frames ...")``.

    ``name`` gives the flat name (flag and variable) when the field's own would not do; ``aliases``
    more flags for it; ``flag=False`` leaves it to YAML.
    """
    metadata = {_HELP: help, _NAME: name, _ALIASES: aliases, _CHOICES: choices, _METAVAR: metavar, _FLAG: flag}
    if default_factory is not MISSING:
        return field(default_factory=default_factory, metadata=metadata)
    return field(default=default, metadata=metadata)


def section(
    config_type: type,
    *,
    default_factory: Any = None,
    flags: Mapping[str, str] | None = None,
    names: Mapping[str, str] | None = None,
) -> Any:
    """A nested config: the whole ``config_type`` of a service's logic as one field.

    ``flags`` picks the leaves an operator sets by flag and environment (dotted paths inside
    ``config_type``) and gives each its help; the others are set by YAML only. Without ``flags``
    every leaf is a flag, helped by its own :func:`setting` metadata. ``names`` renames leaves
    (dotted path -> flat name), e.g. ``{"eye": "camera_eye"}``. ``default_factory`` builds the
    default when it is not ``config_type()``.
    """
    metadata = {_SECTION_FLAGS: dict(flags) if flags is not None else None, _SECTION_NAMES: dict(names or {})}
    return field(default_factory=default_factory or config_type, metadata=metadata)


@dataclass(frozen=True)
class Leaf:
    """One setting of a config an operator can give by flag, environment or YAML."""

    path: tuple[str, ...]  # field names from the root config down to this one
    name: str  # flat name: the flag --name-with-dashes, the variable GRASPLING_NAME
    hint: Any  # the field's type
    help: str
    aliases: tuple[str, ...] = ()
    choices: tuple[str, ...] | None = None
    metavar: str | None = None

    @property
    def flag(self) -> str:
        """The command-line flag, e.g. ``--noise-m``."""
        return "--" + self.name.replace("_", "-")

    @property
    def env(self) -> str:
        """The environment variable, e.g. ``GRASPLING_NOISE_M``."""
        return ENV_PREFIX + self.name.upper()

    @property
    def repeatable(self) -> bool:
        """Whether it holds several values (a list or tuple: the flag repeats, the variable has commas)."""
        return _sequence_origin(self.hint) is not None


def _is_section(hint: Any) -> bool:
    return isinstance(hint, type) and dataclasses.is_dataclass(hint)


def _walk(
    config_type: type, path: tuple[str, ...], flags: Mapping[str, str] | None, names: Mapping[str, str]
) -> Iterator[tuple[Leaf, bool]]:
    """Every leaf under ``config_type``, with whether it is a flag.

    ``flags`` and ``names`` are those of the section being walked, relative to it: ``flags`` None
    means every leaf is a flag unless its own metadata says ``flag=False``.
    """
    hints = typing.get_type_hints(config_type)
    known = {f.name for f in dataclasses.fields(config_type)}
    for picked in (*(flags or {}), *names):
        if picked.split(".")[0] not in known:
            where = ".".join(path) or "the config"
            raise ConfigError(f"{config_type.__name__} has no field {picked!r} (picked for {where})")
    for f in dataclasses.fields(config_type):
        here = (*path, f.name)
        hint = hints[f.name]
        if _is_section(hint):
            # a section inside a section that picked its flags: the outer pick holds
            inner_flags = f.metadata.get(_SECTION_FLAGS) if flags is None else _within(flags, f.name)
            inner_names = {**_within(names, f.name), **f.metadata.get(_SECTION_NAMES, {})}
            yield from _walk(hint, here, inner_flags, inner_names)
            continue
        own_help = f.metadata.get(_HELP, "")
        if flags is None:
            exposed, help_text = f.metadata.get(_FLAG, True), own_help
        else:
            exposed, help_text = f.name in flags, flags.get(f.name) or own_help
        leaf = Leaf(
            path=here,
            name=names.get(f.name) or f.metadata.get(_NAME) or f.name,
            hint=hint,
            help=help_text,
            aliases=tuple(f.metadata.get(_ALIASES, ())),
            choices=f.metadata.get(_CHOICES),
            metavar=f.metadata.get(_METAVAR),
        )
        yield leaf, exposed


def _within(mapping: Mapping[str, str], prefix: str) -> dict[str, str]:
    """The entries of ``mapping`` under ``prefix.`` with that prefix taken off."""
    return {key[len(prefix) + 1 :]: value for key, value in mapping.items() if key.startswith(prefix + ".")}


def flag_leaves(config_type: type) -> list[Leaf]:
    """The leaves of ``config_type`` that are flags, in field order.

    ConfigError if two share a flat name, or if a flat name is another top-level field's (a YAML key
    at the top would not know which one it sets).
    """
    found = [leaf for leaf, exposed in _walk(config_type, (), None, {}) if exposed]
    top_level = {f.name for f in dataclasses.fields(config_type)}
    seen: dict[str, Leaf] = {}
    for leaf in found:
        if leaf.name in top_level and leaf.path != (leaf.name,):
            raise ConfigError(
                f"{config_type.__name__}: {'.'.join(leaf.path)}'s flat name {leaf.name!r} is a field of the config"
            )
        for name in (leaf.name, *(alias.lstrip("-").replace("-", "_") for alias in leaf.aliases)):
            other = seen.setdefault(name, leaf)
            if other is not leaf:
                raise ConfigError(
                    f"{config_type.__name__}: {'.'.join(leaf.path)} and {'.'.join(other.path)} "
                    f"both want the flat name {name!r}; give one another with name="
                )
    return found


# ------------------------------------------------------------------------------------------ values


def _sequence_origin(hint: Any) -> type | None:
    """list or tuple when ``hint`` is one (or one or None), else None."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        inner = [arg for arg in typing.get_args(hint) if arg is not type(None)]
        return _sequence_origin(inner[0]) if len(inner) == 1 else None
    origin = typing.get_origin(hint)
    return origin if origin in (list, tuple) else None


def coerce(value: Any, hint: Any, name: str) -> Any:
    """Turn a YAML / environment / flag value into the field's type; ValueError if it can't.

    A list or tuple takes repeated values and comma-separated ones alike (``a,b`` or ``a`` ``b``).
    """
    origin = typing.get_origin(hint)
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if origin in (typing.Union, types.UnionType):
        if value is None or value == "":
            return None
        return coerce(value, args[0], name)
    if origin in (list, tuple):
        if isinstance(value, str):
            value = [value]
        split = (part for item in value for part in (item.split(",") if isinstance(item, str) else [item]))
        items = [part for part in split if part != ""]
        item_types = [a for a in args if a is not Ellipsis] or [str]
        converted = [coerce(item, item_types[min(i, len(item_types) - 1)], name) for i, item in enumerate(items)]
        return converted if origin is list else tuple(converted)
    if origin is typing.Literal:
        return str(value)  # the logic checks the value against its choices, with its own message
    if hint is bool:
        if isinstance(value, str):
            lowered = value.lower()
            if lowered not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
                raise ValueError(f"{name}: expected a boolean, got {value!r}")
            return lowered in ("1", "true", "yes", "on")
        return bool(value)
    if hint in (int, float, str):
        return hint(value)
    if hint is Path:
        return Path(value)
    return value


def _yaml_values(config_type: type, loaded: Mapping[str, Any], leaves: list[Leaf]) -> dict[tuple[str, ...], Any]:
    """The leaf values of a YAML mapping: nested mappings for sections, or flat names at the top."""
    by_name = {leaf.name: leaf.path for leaf in leaves}
    values: dict[tuple[str, ...], Any] = {}
    unknown: list[str] = []

    def visit(klass: type, mapping: Mapping[str, Any], path: tuple[str, ...]) -> None:
        hints = typing.get_type_hints(klass)
        for key, value in mapping.items():
            if key in hints and _is_section(hints[key]):
                if not isinstance(value, Mapping):
                    raise ConfigError(f"{'.'.join((*path, key))}: expected a mapping of its fields")
                visit(hints[key], value, (*path, key))
            elif key in hints:
                values[(*path, key)] = value
            elif not path and key in by_name:
                values[by_name[key]] = value
            else:
                unknown.append(".".join((*path, key)))

    visit(config_type, loaded, ())
    if unknown:
        raise ConfigError(f"unknown fields {sorted(unknown)}")
    return values


def _hint_at(config_type: type, path: tuple[str, ...]) -> Any:
    hint: Any = config_type
    for name in path:
        hint = typing.get_type_hints(hint)[name]
    return hint


def build(config_type: type[C], values: Mapping[tuple[str, ...], Any]) -> C:
    """``config_type()`` with the leaves at ``values``' paths replaced (sections keep their defaults)."""

    def replaced(config: Any, path: tuple[str, ...], value: Any) -> Any:
        head, *rest = path
        new = replaced(getattr(config, head), tuple(rest), value) if rest else value
        return dataclasses.replace(config, **{head: new})

    config = config_type()
    for path, value in values.items():
        config = replaced(config, path, value)
    return config


def environment_values(leaves: list[Leaf], environ: Mapping[str, str] | None = None) -> dict[tuple[str, ...], str]:
    """The leaves the environment sets (``GRASPLING_<FLAT NAME>``)."""
    environ = os.environ if environ is None else environ
    return {leaf.path: environ[leaf.env] for leaf in leaves if leaf.env in environ}


def _flag_values(leaves: list[Leaf], args: argparse.Namespace) -> dict[tuple[str, ...], Any]:
    return {leaf.path: getattr(args, leaf.name) for leaf in leaves if getattr(args, leaf.name, None) is not None}


def _coerced(config_type: type, values: Mapping[tuple[str, ...], Any]) -> dict[tuple[str, ...], Any]:
    return {path: coerce(value, _hint_at(config_type, path), path[-1]) for path, value in values.items()}


# ------------------------------------------------------------------------------------------- flags


def add_arguments(parser: argparse.ArgumentParser | argparse._ArgumentGroup, leaves: list[Leaf]) -> None:
    """One flag per leaf (default None: a flag not given leaves the value to the other sources)."""
    for leaf in leaves:
        flags = [*leaf.aliases, leaf.flag]
        help_text = f"{leaf.help}  [env {leaf.env}]".lstrip()
        extra: dict[str, Any] = {"choices": leaf.choices, "metavar": leaf.metavar}
        if leaf.repeatable:
            parser.add_argument(*flags, dest=leaf.name, action="append", help=help_text + " (repeatable)", **extra)
        elif leaf.hint is bool:
            parser.add_argument(*flags, dest=leaf.name, action=argparse.BooleanOptionalAction, help=help_text)
        else:
            parser.add_argument(*flags, dest=leaf.name, help=help_text, **extra)


def load_config(config_type: type[C], argv: list[str] | None, prog: str, description: str = "") -> C:
    """A service's config from its defaults, ``--config`` YAML, ``GRASPLING_*`` variables and flags.

    Bad values and unknown YAML fields end the program with a usage message (exit code 2).
    """
    leaves = flag_leaves(config_type)
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--config", help="YAML file of config fields (overridden by env and flags)")
    add_arguments(parser, leaves)
    args = parser.parse_args(argv)
    values: dict[tuple[str, ...], Any] = {}
    try:
        if args.config:
            loaded = yaml.safe_load(Path(args.config).read_text()) or {}
            if not isinstance(loaded, Mapping):
                parser.error(f"{args.config}: expected a mapping of config fields")
            values.update(_yaml_values(config_type, loaded, leaves))
        values.update(environment_values(leaves))
        values.update(_flag_values(leaves, args))
        return build(config_type, _coerced(config_type, values))
    except (ValueError, TypeError) as error:
        where = f"{args.config}: " if isinstance(error, ConfigError) and args.config else ""
        parser.error(f"{where}{error}")


# --------------------------------------------------------------------------------------------- bus


def bus_leaves() -> list[Leaf]:
    """The bus flags: the flag leaves of BusConfig."""
    from graspling.shared.session import BusConfig

    return flag_leaves(BusConfig)


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the bus flags (--ns, --mode, --connect, --listen, --zenoh-config) as a "bus" group.

    Read them back with :func:`bus_config_from`, which takes a flag not given from its ``GRASPLING_*``
    variable, then from BusConfig's default.
    """
    add_arguments(parser.add_argument_group("bus"), bus_leaves())


def bus_config_from(args: argparse.Namespace, environ: Mapping[str, str] | None = None) -> BusConfig:
    """The BusConfig the parsed bus flags describe (flags over environment over defaults)."""
    from graspling.shared.session import BusConfig

    leaves = bus_leaves()
    values = {**environment_values(leaves, environ), **_flag_values(leaves, args)}
    try:
        return build(BusConfig, _coerced(BusConfig, values))
    except ValueError as error:
        raise SystemExit(f"bus flags: {error}") from None


def service_flags(config: BusConfig) -> list[str]:
    """The flags that give a child ``graspling run SERVICE`` the same bus as ``config``."""
    flags: list[str] = []
    for leaf in bus_leaves():
        value = getattr(config, leaf.path[-1])
        for item in value if leaf.repeatable else [value]:
            if item not in (None, ""):
                flags += [leaf.aliases[0] if leaf.aliases else leaf.flag, str(item)]
    return flags
