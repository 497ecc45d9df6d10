"""Parameter files: TOML under assets/params/ (twin/shipped.py finds them) loaded into frozen dataclasses.

One file per parameter set is the single source of truth (docs/design.md,
Parameters). Each dataclass field name carries its unit; every value in the
TOML files carries its origin in a comment beside it.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from pathlib import Path
from typing import Any, TypeVar

from twin import shipped
from twin.errors import InputError

T = TypeVar("T")


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning every failure into one InputError line."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise InputError(f"{path}: no such parameter file") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: not valid TOML ({e})") from None
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not a TOML text file (byte {e.start} is not UTF-8)") from None


def set_keys(text: str, values: dict[str, str], where: str) -> str:
    """A parameter file's text with its ``key = value`` lines replaced (comments kept); each key must be there once."""
    for key, value in values.items():
        text, n = re.subn(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
        if n != 1:
            raise RuntimeError(f"{where}: key {key} not found once")
    return text


def default_path(name: str) -> Path:
    """The parameter file NAME.toml (e.g. 'ship'): TWIN_RIG_DIR's params/ if it holds one, else the shipped one."""
    return shipped.asset(f"params/{name}.toml")


def build(cls: type[T], table: dict[str, Any], where: str) -> T:
    """Make the frozen dataclass `cls` from a TOML table, checking every key.

    Unknown keys, missing keys and values of the wrong kind are refused with a
    message naming `where` (file and table) and the key. Floats accept TOML
    integers; non-finite numbers are refused.
    """
    if not isinstance(table, dict):
        raise InputError(f"{where}: expected a table, got {type(table).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in table:
        if key not in fields:
            raise InputError(f"{where}: unknown key '{key}'")
    values = {}
    for name, field in fields.items():
        if name not in table:
            if field.default is not dataclasses.MISSING:
                continue
            if field.default_factory is not dataclasses.MISSING:
                continue
            raise InputError(f"{where}: missing key '{name}'")
        values[name] = _convert(table[name], field.type, f"{where}: key '{name}'")
    return cls(**values)


def _convert(value: Any, type_name: Any, where: str) -> Any:
    # Field types are strings under `from __future__ import annotations`.
    t = type_name if isinstance(type_name, str) else getattr(type_name, "__name__", str(type_name))
    if t == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise InputError(f"{where}: must be finite, got {value!r}")
        return float(value)
    if t == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"{where}: expected an integer, got {value!r}")
        return value
    if t == "bool":
        if not isinstance(value, bool):
            raise InputError(f"{where}: expected true or false, got {value!r}")
        return value
    if t == "str":
        if not isinstance(value, str):
            raise InputError(f"{where}: expected a string, got {value!r}")
        return value
    if t.startswith("tuple[float"):
        if not isinstance(value, list) or not value:
            raise InputError(f"{where}: expected a non-empty array of numbers")
        return tuple(_convert(v, "float", where) for v in value)
    raise TypeError(f"unsupported parameter type {t} at {where}")


def load(cls: type[T], name: str, path: str | Path | None = None) -> T:
    """The [NAME] table of a parameter file (default assets/params/NAME.toml) as a frozen cls, checked.

    The one loader of the single-table parameter files (encoder, motor, mount,
    imu): build() refuses unknown, missing and mistyped keys, then the
    dataclass's own check(where) the values out of range. Every message names
    the file and the table.
    """
    path = Path(path) if path is not None else default_path(name)
    where = f"{path} [{name}]"
    table = read_toml(path).get(name)
    if table is None:
        raise InputError(f"{path}: no [{name}] table")
    params = build(cls, table, where)
    params.check(where)
    return params


def as_dict(obj: Any) -> dict[str, Any]:
    """A parameter dataclass as plain JSON-ready data (tuples become lists)."""
    return json_ready(dataclasses.asdict(obj))


def json_ready(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_ready(v) for v in x]
    return x


def require_positive(value: float, where: str) -> None:
    if not value > 0:
        raise InputError(f"{where}: must be positive, got {value!r}")
