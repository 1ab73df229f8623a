"""The TOML edge of a config: the key schema, its checks, and TOML text in and out.

A record field made by `toml_key` is a TOML key: its `KeySpec` (type, default, check,
doc) sits in the field's metadata, `schema` lists a record's keys, and `check_section`
validates a TOML table against them, one key at a time (`check_value`), with one-line
`ConfigError` messages that name the field and the allowed values. The run config
(`dpdjax.config.records`) and ``dpdjax fit`` (`dpdjax.commands.fit`) share this
machinery. Nothing here imports jax: the CLI's parser reads it at startup.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import re
import tomllib
from collections.abc import Mapping
from typing import Any


class ConfigError(ValueError):
    """A config that cannot be run: one line naming the field and the allowed values."""


# --------------------------------------------------------------------------- key schema
REQUIRED = object()     # a key without a default: it must be given
NUMBER = (int, float)   # an int or a float (not a bool), stored as a float


@dataclasses.dataclass(frozen=True)
class KeySpec:
    """What a TOML key may hold.

    Attributes:
      kind: python type(s) accepted (``NUMBER`` for int or float), or ``"vec3"`` (3
        numbers), ``"list"`` (strings), ``"pairs"`` (a number or a table of ``"a_b"``
        keys).
      default: `REQUIRED`, or the value when the key is absent (None: optional).
      check: None, ``"positive"``, ``"nonnegative"``, ``"positive_int"``,
        ``"nonempty"``, ``"seed"``, or a tuple of the allowed values.
      doc: what the key is (shown when a required key is missing).
    """

    kind: Any
    default: Any = REQUIRED
    check: Any = None
    doc: str = ""


def toml_key(kind, default=REQUIRED, check=None, doc="") -> Any:
    """A record field that is a TOML key (`KeySpec` in the field's metadata)."""
    return dataclasses.field(metadata={"key": KeySpec(kind, default, check, doc)})


def schema(record) -> dict[str, KeySpec]:
    """``{key: KeySpec}`` of a record type (or instance), in field order."""
    return {f.name: f.metadata["key"] for f in dataclasses.fields(record)
            if "key" in f.metadata}


# --------------------------------------------------------------------------- TOML in
def read_text(path) -> str:
    """The text of a config file (`ConfigError` if it cannot be read)."""
    path = pathlib.Path(path)
    try:
        return path.read_text()
    except OSError as err:
        raise ConfigError(f"config: cannot read {path}: {err.strerror}") from None


def parse_toml(text: str) -> dict:
    """The tables of a TOML string (`ConfigError` if it is not TOML)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"config: not valid TOML: {err}") from None


# --------------------------------------------------------------------------- checking
def _type_name(kind) -> str:
    if kind == "vec3":
        return "a list of 3 numbers"
    if kind == "list":
        return "a list of strings"
    if kind == "pairs":
        return "a number or a table of 'a_b' keys"
    if kind is NUMBER:
        return "a number"
    return {int: "an integer", str: "a string", bool: "true or false",
            dict: "a table"}[kind]


def check_value(section: str, key: str, spec: KeySpec, value):
    """``value`` of ``section.key`` checked against ``spec`` and normalised (numbers to
    float, vectors and lists to tuples); `ConfigError` naming ``section.key``."""
    where = f"{section}.{key}"
    kind = spec.kind
    if kind == "vec3":
        if not (isinstance(value, (list, tuple)) and len(value) == 3 and all(
                isinstance(v, NUMBER) and not isinstance(v, bool) for v in value)):
            raise ConfigError(f"{where}: {value!r}; allowed: {_type_name(kind)}")
        value = tuple(float(v) for v in value)
        if spec.check == "positive" and not all(v > 0 and math.isfinite(v) for v in value):
            raise ConfigError(f"{where}: {list(value)}; allowed: every entry > 0")
        return value
    if kind == "list":
        if not (isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value)):
            raise ConfigError(f"{where}: {value!r}; allowed: {_type_name(kind)}")
        if spec.check == "nonempty" and not value:
            raise ConfigError(f"{where}: {list(value)}; allowed: a non-empty list of strings")
        return tuple(value)
    if kind == "pairs":
        if isinstance(value, dict):
            return dict(value)     # keys and values: records.dpd_record
        if isinstance(value, bool) or not isinstance(value, NUMBER):
            raise ConfigError(f"{where}: {value!r}; allowed: {_type_name(kind)}")
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{where}: {value}; allowed: {key} > 0")
        return float(value)
    if isinstance(value, bool) and kind is not bool:
        raise ConfigError(f"{where}: {value!r}; allowed: {_type_name(kind)}")
    if not isinstance(value, kind):
        raise ConfigError(f"{where}: {value!r} ({type(value).__name__}); allowed: "
                          f"{_type_name(kind)}")
    if kind is NUMBER:
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{where}: {value}; allowed: a finite number")
    check = spec.check
    if isinstance(check, tuple) and value not in check:
        raise ConfigError(f"{where}: {value!r}; allowed: {', '.join(map(repr, check))}")
    if check == "positive" and not value > 0:
        raise ConfigError(f"{where}: {value}; allowed: {key} > 0")
    if check == "nonnegative" and not value >= 0:
        raise ConfigError(f"{where}: {value}; allowed: {key} >= 0")
    if check == "seed" and not 0 <= value < 2**32:
        # the pair noise is keyed on a uint32 seed (dpdjax.dpd.noise)
        raise ConfigError(f"{where}: {value}; allowed: 0 <= {key} < 2**32")
    if check == "positive_int" and not value >= 1:
        raise ConfigError(f"{where}: {value}; allowed: an integer >= 1")
    return value


def check_section(name: str, fields, given, unknown: str = "unknown key") -> dict:
    """The values of table ``name``: every key of ``fields`` (a record type or ``{key:
    KeySpec}``) checked (`check_value`) or defaulted; `ConfigError` on a key not in
    ``fields`` (``unknown`` says what it is not), a missing required key, or a
    ``given`` that is not a table."""
    if not isinstance(fields, Mapping):
        fields = schema(fields)
    if not isinstance(given, dict):
        raise ConfigError(f"{name}: must be a table [{name}]")
    for key in given:
        if key not in fields:
            raise ConfigError(f"{name}.{key}: {unknown}; allowed: "
                              f"{', '.join(sorted(fields))}")
    out = {}
    for key, spec in fields.items():
        if key in given:
            out[key] = check_value(name, key, spec, given[key])
        elif spec.default is REQUIRED:
            raise ConfigError(f"{name}.{key}: missing; allowed: {_type_name(spec.kind)}"
                              + (f" ({spec.doc})" if spec.doc else ""))
        else:
            out[key] = spec.default
    return out


def check_sections(raw: Mapping, allowed) -> None:
    """`ConfigError` if a TOML file has a section not in ``allowed``."""
    for key in raw:
        if key not in allowed:
            raise ConfigError(f"config: unknown section [{key}]; allowed: "
                              f"{', '.join(sorted(allowed))}")


# --------------------------------------------------------------------------- TOML out
def toml_text(raw: Mapping) -> str:
    """TOML for parsed tables (``tomllib.loads`` gives ``raw`` back): a ``[name]`` per
    table, nested tables inline, arrays of tables (``[[load]]``) last."""
    lines = []
    for name, table in raw.items():
        if isinstance(table, dict):
            lines.append(f"[{_toml_key(name)}]")
            lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in table.items()]
    for name, tables in raw.items():
        if isinstance(tables, list):
            for table in tables:
                lines.append(f"[[{_toml_key(name)}]]")
                lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key,
                                                                        ensure_ascii=False)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)           # Python's float repr is TOML (1e-05, inf, nan)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)    # JSON's escapes are TOML's
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}"
                               for k, v in value.items()) + "}"
    raise TypeError(f"no TOML for {value!r}")
