"""Strict loading of nested dataclass configurations from YAML, dicts and ``key=value`` overrides.

Shared by scenarios (``mrta.envs.scenario``) and training configs: an unknown key, a wrong type
or a malformed value raises ``ConfigError`` naming the dotted key (``lidar.range_max``), so a
typo never silently falls back to a default.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import numbers
import os
import shutil
import signal
import sys
import types
import typing
from pathlib import Path
from typing import Any, Literal


class ConfigError(ValueError):
    """A configuration key is unknown, of the wrong type, or out of range."""


Seed = typing.NewType("Seed", int)
"""A random seed field: an integer in ``[0, 2**63)``, what every generator seeded from it takes
(torch's ``manual_seed``, NumPy's ``SeedSequence``, which the evaluation's episode seeds use)."""


def first_line(e: BaseException) -> str:
    """The first line of ``e``'s message (its type's name if it has none): what a one-line
    error message quotes of an exception from a library."""
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def require_extra(module: str, what: str, extra: str) -> None:
    """A ``ConfigError`` of one line, before any work, where ``what`` needs ``module``: an
    optional dependency (of ``mrta[extra]``) that is not installed."""
    import importlib.util

    if importlib.util.find_spec(module) is None:
        raise ConfigError(f"{what} needs {module}, which is not installed: pip install 'mrta[{extra}]'")


def new_output(key: str, path: str | Path, *, directory: bool = False, empty: bool = False) -> Path:
    """``path`` checked as a command's new output (``key`` names it in errors): ``ConfigError``
    when a file already stands there (a directory too, unless ``directory``: a directory output
    may exist, and with ``empty`` only an empty one), or where one of its parent directories
    would go. Checked before the work runs, so bad output paths fail in one line and nothing is
    overwritten."""
    p = Path(path)
    if p.exists() and not (directory and p.is_dir()):
        raise ConfigError(f"{key}={p} exists: choose another {'directory' if directory else 'file'}")
    try:
        if empty and p.is_dir() and any(p.iterdir()):  # an earlier report, its pictures or a user's files
            raise ConfigError(f"{key}={p} exists and is not an empty directory: choose another {key}=")
    except PermissionError as e:
        raise ConfigError(f"{key}={p}: cannot read the directory ({e.strerror})") from None
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"{key}={p}: {parent} is a file, not a directory")
            break
    return p


@contextlib.contextmanager
def undone_on_failure(path: str | Path, *, existed: bool) -> typing.Iterator[None]:
    """If the block raises (or is interrupted), ``path`` goes back to how the command found it:
    removed (``existed`` False: the command made it), or emptied (an empty directory before). No
    half-written output stays, and the same command can run again."""
    p = Path(path)
    try:
        yield
    except BaseException:
        if p.is_dir():
            if not existed:
                shutil.rmtree(p, ignore_errors=True)
            for f in p.iterdir() if existed else ():
                if f.is_dir():
                    shutil.rmtree(f, ignore_errors=True)
                else:
                    f.unlink(missing_ok=True)
        elif not existed:
            p.unlink(missing_ok=True)
        raise


def load_yaml(path: str | Path, what: str) -> dict[str, Any]:
    """The mapping in the YAML file ``path`` (a ``what``: preset, scenario, curriculum), or a
    ``ConfigError`` of one line naming the file and what is wrong: missing, a directory,
    unreadable, not UTF-8, a syntax error (with its line and column), empty, or not a mapping."""
    import yaml

    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{what} {path}: is a directory, not a YAML file")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{what} {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{what} {path}: cannot read it ({e})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ConfigError(f"{what} {path}: YAML syntax error{where}: {problem}") from None
    if data is None:
        raise ConfigError(f"{what} {path}: the file is empty (expected a mapping of keys)")
    if not isinstance(data, dict):
        raise ConfigError(f"{what} {path}: expected a mapping of keys, got a {type(data).__name__}")
    return data


def to_dict(spec: Any) -> dict[str, Any]:
    """The spec as plain nested dicts and lists (YAML-ready)."""

    def plain(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple):
            return list(v)
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    return plain(spec)


def nest(flat: dict[str, Any]) -> dict[str, Any]:
    """``{"a.b": 1}`` to ``{"a": {"b": 1}}``; ``ConfigError`` naming both keys where one sets
    a value that another key needs as a section (``a=1`` with ``a.b=2``)."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        *sections, name = key.split(".")
        node = out
        for p in sections:
            if p in node and not isinstance(node[p], dict):
                _conflict(flat, key)
            node[p] = dict(node.get(p, {}))  # a copy: the caller's own dicts stay as they were
            node = node[p]
        if isinstance(node.get(name), dict):
            _conflict(flat, key)
        node[name] = value
    return out


def _conflict(flat: dict[str, Any], key: str) -> typing.NoReturn:
    other = next(k for k in flat if k != key and (k.startswith(f"{key}.") or key.startswith(f"{k}.")))
    raise ConfigError(f"overrides {other!r} and {key!r} conflict: one sets a value the other needs as a section")


def merge(base: dict[str, Any], over: dict[str, Any], replace: tuple[str, ...] = ()) -> dict[str, Any]:
    """``over`` on top of ``base``, recursively; mappings under a key in ``replace`` are replaced whole."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict) and k not in replace:
            out[k] = merge(out[k], v, replace)
        else:
            out[k] = v
    return out


def build(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    """An instance of dataclass ``cls`` from nested dicts; missing keys take their defaults."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        where = prefix.rstrip(".") or "the top level"
        raise ConfigError(f"unknown key {prefix}{unknown[0]!r} in {where} (allowed: {sorted(names)})")
    required = [
        f.name for f in dataclasses.fields(cls)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING and f.name not in data
    ]
    if required:
        raise ConfigError(f"missing key '{prefix}{required[0]}'")
    kwargs = {}
    for name, value in data.items():
        kwargs[name] = coerce(value, hints[name], f"{prefix}{name}")
    return cls(**kwargs)


def _is_integer(value: Any) -> bool:
    """An integer, NumPy's included (a sweep's ``np.int64``), and not a bool."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def coerce(value: Any, tp: Any, key: str) -> Any:
    """``value`` checked against the annotation ``tp`` (``key`` names it in errors)."""
    if tp is Any:
        return value
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{key} must be a mapping, got {value!r}")
        return build(tp, value, key + ".")
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) == 2 and any(typing.get_origin(a) is tuple for a in inner):  # a number or a [low, high] pair
            pair, scalar = sorted(inner, key=lambda a: typing.get_origin(a) is not tuple)
            return coerce(value, pair if isinstance(value, list | tuple) else scalar, key)
        (inner,) = inner
        return coerce(value, inner, key)
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(f"{key} must be one of {list(typing.get_args(tp))}, got {value!r}")
        return value
    if origin is tuple and typing.get_args(tp)[-1] is Ellipsis:
        if not isinstance(value, list | tuple) or not value:
            raise ConfigError(f"{key} must be a non-empty list, got {value!r}")
        return tuple(coerce(v, typing.get_args(tp)[0], key) for v in value)
    if origin is tuple:
        if not isinstance(value, list | tuple) or len(value) != 2:
            raise ConfigError(f"{key} must be a [low, high] pair, got {value!r}")
        lo, hi = (coerce(v, float, key) for v in value)
        if lo > hi:
            raise ConfigError(f"{key} must have low <= high, got {value!r}")
        return (lo, hi)
    if origin is dict and typing.get_args(tp)[1] is Any:
        if not isinstance(value, dict):
            raise ConfigError(f"{key} must be a mapping, got {value!r}")
        return dict(value)
    if origin is dict:
        if not isinstance(value, dict) or not all(isinstance(v, dict) for v in value.values()):
            raise ConfigError(f"{key} must map names to mappings, got {value!r}")
        return {str(k): dict(v) for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {value!r}")
        return value
    if tp is int:
        if not _is_integer(value):
            raise ConfigError(f"{key} must be an integer, got {value!r}")
        return int(value)
    if tp is Seed:
        if not _is_integer(value) or not 0 <= value < 2**63:
            raise ConfigError(f"{key} must be an integer in [0, 2**63), got {value!r}")
        return int(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):  # NumPy's numbers too
            raise ConfigError(f"{key} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{key} must be finite, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {value!r}")
        return value
    raise TypeError(f"unsupported field type {tp} for {key}")  # a bug in this module


def parse_overrides(args: list[str]) -> dict[str, Any]:
    """``["a.b=1", "c=x"]`` to ``{"a.b": 1, "c": "x"}``; values are YAML scalars or lists."""
    import yaml

    out: dict[str, Any] = {}
    for arg in args:
        key, eq, raw = arg.partition("=")
        if not eq or not key:
            raise ConfigError(f"argument {arg!r} is not key=value")
        try:
            out[key] = yaml.safe_load(raw) if raw else ""
        except yaml.YAMLError as e:
            raise ConfigError(f"{key}: cannot parse value {raw!r} ({first_line(e)})") from None
    return out


@contextlib.contextmanager
def held_interrupts() -> typing.Iterator[None]:
    """Ctrl-C and ``SIGTERM`` held for the block and raised as one ``KeyboardInterrupt`` when it
    ends (a signal the process ignores stays ignored). For heavy imports: a ``KeyboardInterrupt``
    raised while torch or another pybind11 extension is importing can cross a C++ frame and
    abort the process (``terminate called after throwing ... error_already_set``) instead of
    reaching the command's one-line exit."""
    held: list[int] = []
    previous = {s: signal.signal(s, lambda signum, frame: held.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM) if signal.getsignal(s) is not signal.SIG_IGN}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if held:
        raise KeyboardInterrupt(signal.Signals(held[0]).name)


def sigterm_as_interrupt(signum: int, frame: Any) -> None:
    """A ``signal.SIGTERM`` handler that raises ``KeyboardInterrupt`` as Ctrl-C does, so a
    command ends a terminated run by the same one-line path as an interrupted one."""
    raise KeyboardInterrupt(signal.Signals(signum).name)


def print_result(text: str) -> int:
    """Print a command's result on stdout; the command's exit status: 0, or 141 (a shell's status
    for SIGPIPE) where stdout's reader has gone (``... | head``), without a traceback. stdout then
    points at /dev/null, so the interpreter's last flush is silent. Commands print after writing
    their files, so a closed pipe loses nothing."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    return 0


def cli_args(argv: list[str] | None, doc: str | None) -> list[str] | None:
    """The ``key=value`` arguments of a command (``sys.argv[1:]`` unless ``argv`` is given), or
    ``None`` once ``doc`` has been printed for ``-h`` / ``--help``."""
    args = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help") for a in args):
        print((doc or "").strip())
        return None
    return args
