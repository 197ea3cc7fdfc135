"""How psrl-jax reads and writes its files. Every file it reads goes through `read`, so that one that
is missing, cut short, edited or of another version's schema stops in one line (errors.BrokenFile)
naming the file, what is wrong and what to do; every file it writes is written whole or not at all.

    spec = read_json(path, {"agents": [dict], "chunk": (int, None)}, fix="start the run again")
    write_json(path, spec)     # to a temporary name in path's folder, then renamed over path

A rename within a folder is atomic, so a kill at any instant leaves the last whole version of a file
(or none), never a part of one. This module knows no file names: run_folder.py does.
"""

from __future__ import annotations

import csv
import json
import os
import zipfile
from pathlib import Path
from typing import Any, Callable

import numpy as np
import yaml

from psrl_jax.errors import BrokenFile


class Invalid(Exception):
    """What a parse function found wrong with a file's contents (its schema, or how its parts agree)."""


# what `read` turns into BrokenFile: a file that is not there or not readable, or contents that do not parse
_UNREADABLE = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, yaml.YAMLError, Invalid)


def problem(error: Exception, path: Path) -> str:
    """What an exception raised while reading `path` says is wrong with it, as a phrase after the name."""
    if isinstance(error, FileNotFoundError):
        return "is missing"
    if isinstance(error, json.JSONDecodeError):
        short = " (cut short?)" if error.pos >= len(error.doc.rstrip()) or error.msg.startswith("Unterminated") else ""
        return f"is not valid JSON at line {error.lineno}, column {error.colno}{short}: {error.msg}"
    if isinstance(error, yaml.YAMLError):
        mark = getattr(error, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        return f"is not valid YAML{at}: {getattr(error, 'problem', None) or str(error).splitlines()[0]}"
    if isinstance(error, Invalid):
        return str(error)
    if isinstance(error, OSError) and error.strerror:
        return f"cannot be read: {error.strerror}"
    first = (str(error).splitlines() or [type(error).__name__])[0]
    return f"cannot be read ({'not a whole .npz file: ' if path.suffix == '.npz' else ''}{first[:200]})"


def read(path, parse: Callable[[Path], Any], fix: str | Callable[[], str] = "", name: str | None = None):
    """parse(path) -> its value. BrokenFile(name, problem, fix) where the file is missing or parse
    fails on it (raising Invalid, or the error of a JSON, YAML, CSV or .npz reader). fix: what to do,
    or a function that finds it out (called only then); name: how the message calls the file (default
    its path)."""
    path = path if hasattr(path, "read_text") else Path(path)
    try:
        return parse(path)
    except BrokenFile:  # a file read inside parse names itself
        raise
    except _UNREADABLE as e:
        raise BrokenFile(name or str(path), problem(e, path), fix() if callable(fix) else fix) from None


_NAMES = {int: "an integer", float: "a number", str: "a string", bool: "true or false", list: "a list",
          dict: "a mapping", type(None): "null"}


def _is(value, kind) -> bool:
    """isinstance, as JSON means it: a bool is no integer, an integer is a number."""
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return isinstance(value, kind)


def check(value, schema, where: str = "") -> None:
    """Invalid unless `value` fits `schema`: a type, a tuple of them (None for null), {key: schema} (a
    mapping holding at least these keys), {str: schema} (a mapping of any keys to such values) or
    [schema] (a list of them)."""
    if isinstance(schema, dict):
        if not isinstance(value, dict):
            raise Invalid(f"holds {_NAMES.get(type(value), type(value).__name__)}"
                          f"{' at ' + where if where else ''}, not a mapping")
        if list(schema) == [str]:
            for key, inner in value.items():
                check(inner, schema[str], f"{where}.{key}" if where else str(key))
            return
        for key, inner in schema.items():
            if key not in value:
                raise Invalid(f"has no key {key!r}{' in ' + where if where else ''}")
            check(value[key], inner, f"{where}.{key}" if where else key)
        return
    if isinstance(schema, list):
        check(value, list, where)
        for i, item in enumerate(value):
            check(item, schema[0], f"{where}[{i}]")
        return
    kinds = tuple(type(None) if k is None else k for k in (schema if isinstance(schema, tuple) else (schema,)))
    if not any(_is(value, k) for k in kinds):
        shown = json.dumps(value)[:40] if isinstance(value, (int, float, str, bool, type(None))) else _NAMES.get(type(value), "?")
        raise Invalid(f"has {where or 'its contents'} = {shown}, not {' or '.join(_NAMES[k] for k in kinds)}")


def read_json(path, schema=None, fix: str | Callable[[], str] = "", name: str | None = None):
    """A JSON file's value, checked against `schema` (see check)."""
    def parse(p):
        value = json.loads(p.read_text())
        if schema is not None:
            check(value, schema)
        return value

    return read(path, parse, fix, name)


def read_yaml(path, fix: str | Callable[[], str] = "", name: str | None = None) -> dict:
    """A YAML file holding a mapping (empty: {})."""
    def parse(p):
        value = yaml.safe_load(p.read_text()) or {}
        if not isinstance(value, dict):
            raise Invalid("must hold a mapping of keys to values")
        return value

    return read(path, parse, fix, name)


def read_npz(path, fix: str | Callable[[], str] = "", name: str | None = None) -> dict[str, np.ndarray]:
    """Every array of an .npz file (numpy.savez), read whole."""
    def parse(p):
        with np.load(p, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}

    return read(path, parse, fix, name)


def read_csv(path, columns: list[str], fix: str | Callable[[], str] = "", name: str | None = None) -> list[dict]:
    """A CSV file's rows, as dicts of strings; Invalid where a column of `columns` is missing or not a
    number, or a row is cut short."""
    def parse(p):
        with open(p, newline="") as f:
            reader = csv.DictReader(f)
            missing = [c for c in columns if c not in (reader.fieldnames or [])]
            if missing:
                raise Invalid(f"has no column {missing[0]!r}")
            rows = list(reader)
        for i, row in enumerate(rows, 2):
            if None in row.values() or None in row:
                raise Invalid(f"has a row of another length at line {i} (cut short?)")
            for c in columns:
                try:
                    float(row[c])
                except ValueError:
                    raise Invalid(f"has {row[c]!r} in column {c!r} at line {i}, not a number") from None
        return rows

    return read(path, parse, fix, name)


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """write(a temporary path in path's folder, ending in path's suffix), then rename it to `path`:
    a reader, or a kill at any instant, finds the old file whole or the new one, never a part.
    A write that fails leaves no temporary file."""
    partial = path.with_name(f"{path.stem}.tmp{path.suffix}")
    try:
        write(partial)
        os.replace(partial, path)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise


def write_text(path: Path, text: str) -> None:
    write_atomic(path, lambda p: p.write_text(text))


def write_json(path: Path, data, indent: int | None = 1) -> None:
    write_text(path, json.dumps(data, indent=indent))
