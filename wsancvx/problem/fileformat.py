"""The ``wsancvx-pp-v1`` JSON format of one instance of PP (see ``docs/formats.md``).

This module checks the *structure* of untrusted data (keys, JSON types, list lengths
against the sizes that ``x_hat`` and ``E_res`` declare) before any large array is built,
and hands plain fields to :class:`~wsancvx.problem.primal.PrimalProblem`, which validates
the values once, on construction.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from wsancvx.errors import ProblemError

FORMAT = "wsancvx-pp-v1"
MAX_DIMENSION = 200_000
MAX_FILE_BYTES = 1 << 30
REQUIRED = ("A", "B", "x_hat", "x_star", "alpha", "dt", "k_p", "u_min", "u_max", "E_res")
#: Every key of a v1 object; any other key is refused (a misspelt ``u_mx`` would otherwise
#: be ignored silently). Free-form data belongs in ``meta``.
KNOWN_KEYS = frozenset(("format", *REQUIRED, "delay", "meta"))
DELAY_KEYS = frozenset(("coef", "T_th", "T_d", "poi"))


def to_dict(problem: Any) -> dict[str, Any]:
    """The ``wsancvx-pp-v1`` representation of a :class:`~wsancvx.problem.primal.PrimalProblem`
    (plain JSON types)."""
    out: dict[str, Any] = {"format": FORMAT}
    for name in REQUIRED:
        value = getattr(problem, name)
        out[name] = value.tolist() if isinstance(value, np.ndarray) else value
    if problem.delay is not None:
        out["delay"] = {
            "coef": problem.delay.coef.tolist(),
            "T_th": problem.delay.T_th.tolist(),
            "T_d": problem.delay.T_d,
            "poi": problem.delay.poi.tolist(),
        }
    if problem.meta:
        out["meta"] = problem.meta
    return out


def read_json(path: str | Path) -> Any:
    """Parse a ``wsancvx-pp-v1`` file (JSON only: no pickle, no eval; size-capped)."""
    path = Path(path)
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise ProblemError("(file)", f"{size} bytes exceeds the {MAX_FILE_BYTES}-byte limit")
    try:
        return parse_json(path.read_text())
    except UnicodeDecodeError:
        raise ProblemError("(file)", "not UTF-8 text") from None


#: Integer literals longer than this cannot be a float of PP (1e308 has 309 digits).
MAX_INT_DIGITS = 309
#: Nesting deeper than this is not the format (matrices are nested twice, meta a little more).
MAX_DEPTH = 32


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ProblemError(key, "appears twice in one JSON object")
        out[key] = value
    return out


def _integer(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise ProblemError("(file)", f"integer literal of {len(text)} digits is out of range")
    return int(text)


def _depth(value: Any, limit: int) -> int:
    """Nesting depth of lists and objects, stopping past ``limit``."""
    stack, deepest = [(value, 1)], 0
    while stack:
        item, depth = stack.pop()
        if isinstance(item, list | dict):
            deepest = max(deepest, depth)
            if deepest > limit:
                return deepest
            children = item.values() if isinstance(item, dict) else item
            stack.extend((child, depth + 1) for child in children
                         if isinstance(child, list | dict))
    return deepest


def parse_json(text: str) -> Any:
    """Strict JSON: no duplicate keys, no out-of-range integer literals, bounded nesting;
    NaN and Infinity literals are read (and rejected later, by field)."""
    try:
        data = json.loads(text, object_pairs_hook=_no_duplicates, parse_int=_integer)
    except json.JSONDecodeError as exc:
        raise ProblemError("(file)", f"invalid JSON: {exc}") from None
    except RecursionError:
        raise ProblemError("(file)", f"nested deeper than {MAX_DEPTH} levels") from None
    if _depth(data, MAX_DEPTH) > MAX_DEPTH:
        raise ProblemError("(file)", f"nested deeper than {MAX_DEPTH} levels")
    return data


def _check_numbers(value: Any, name: str, depth: int) -> None:
    """Every leaf of a (nested) list is a JSON number: no strings, booleans or nulls."""
    items = [value]
    for _ in range(depth):
        items = [leaf for item in items for leaf in item]
    for leaf in items:
        if isinstance(leaf, bool) or not isinstance(leaf, int | float):
            raise ProblemError(name, f"expected numbers, found {json.dumps(leaf)[:40]}")


def read_fields(data: Any) -> dict[str, Any]:
    """Check the structure of ``wsancvx-pp-v1`` data; return the constructor's fields.

    ``delay`` is ``None`` or a dict of the :class:`~wsancvx.problem.primal.DelayRows` fields.
    """
    if not isinstance(data, dict):
        raise ProblemError("(root)", "expected a JSON object")
    if data.get("format") != FORMAT:
        raise ProblemError("format", f"expected {FORMAT!r}, got {data.get('format')!r}")
    for name in REQUIRED:
        if name not in data:
            raise ProblemError(name, "missing")
    _no_unknown_keys(data, KNOWN_KEYS, "")
    n_p = _declared_length(data, "x_hat")
    n_a = _declared_length(data, "E_res")
    _check_matrix_shape(data["A"], "A", n_p, n_p)
    _check_matrix_shape(data["B"], "B", n_p, n_a)
    for name, length in (("x_star", n_p), ("u_min", n_a), ("u_max", n_a)):
        _check_vector_shape(data, name, length)
    for name in ("x_hat", "x_star", "u_min", "u_max", "E_res"):
        _check_numbers(data[name], name, 1)
    for name in ("A", "B"):
        _check_numbers(data[name], name, 2)
    for name in ("alpha", "dt", "k_p"):
        _check_numbers([data[name]], name, 1)
    fields = {name: data[name] for name in REQUIRED}
    fields["delay"] = None if data.get("delay") is None else _delay_fields(data["delay"], n_a)
    meta = data.get("meta", {})
    if not isinstance(meta, dict):
        raise ProblemError("meta", f"expected a JSON object, got {type(meta).__name__}")
    fields["meta"] = meta
    return fields


def _no_unknown_keys(data: dict[str, Any], known: frozenset[str], prefix: str) -> None:
    unknown = sorted(set(data) - known)
    if unknown:
        raise ProblemError(prefix + unknown[0], f"not a key of {FORMAT} "
                           f"(its keys: {', '.join(sorted(known))}; free data goes in meta)")


def _declared_length(data: dict[str, Any], name: str) -> int:
    value = data[name]
    if not isinstance(value, list):
        raise ProblemError(name, "expected a list of numbers")
    if not 1 <= len(value) <= MAX_DIMENSION:
        raise ProblemError(name, f"length {len(value)} outside 1..{MAX_DIMENSION}")
    return len(value)


def _check_vector_shape(data: dict[str, Any], name: str, length: int) -> None:
    value = data[name]
    if not isinstance(value, list) or len(value) != length:
        got = len(value) if isinstance(value, list) else type(value).__name__
        raise ProblemError(name, f"expected a list of {length} numbers, got {got}")


def _check_matrix_shape(value: Any, name: str, rows: int, cols: int) -> None:
    if not isinstance(value, list) or len(value) != rows:
        got = len(value) if isinstance(value, list) else type(value).__name__
        raise ProblemError(name, f"expected {rows} rows, got {got}")
    for i, row in enumerate(value):
        if not isinstance(row, list) or len(row) != cols:
            raise ProblemError(name, f"row {i}: expected {cols} numbers")


def _delay_fields(raw: Any, n_a: int) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise ProblemError("delay", "expected an object with coef, T_th, T_d")
    for key in ("coef", "T_th", "T_d"):
        if key not in raw:
            raise ProblemError(f"delay.{key}", "missing")
    _no_unknown_keys(raw, DELAY_KEYS, "delay.")
    if not isinstance(raw["T_th"], list) or len(raw["T_th"]) > MAX_DIMENSION:
        raise ProblemError("delay.T_th", "expected a list of numbers")
    m = len(raw["T_th"])
    _check_matrix_shape(raw["coef"], "delay.coef", m, n_a)
    _check_numbers(raw["coef"], "delay.coef", 2)
    _check_numbers(raw["T_th"], "delay.T_th", 1)
    _check_numbers([raw["T_d"]], "delay.T_d", 1)
    if "poi" in raw:
        poi = raw["poi"]
        if not isinstance(poi, list) or len(poi) != m or any(
                isinstance(p, bool) or not isinstance(p, int) for p in poi):
            raise ProblemError("delay.poi", f"expected a list of {m} integer POI indices")
    return {"coef": raw["coef"], "T_th": raw["T_th"], "T_d": raw["T_d"],
            "poi": raw.get("poi", list(range(m)))}
