"""What every sub-command shares: exit codes, the one-line-error parser, ``key=value``
options, the scenario options and small formatting helpers."""

from __future__ import annotations

import argparse
import json
import os
import re
import stat
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from wsancvx.errors import WsancvxError

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_BAD_INPUT = 2


_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``")


def plain(text: str) -> str:
    """The first paragraph of a docstring as plain text for ``--help``: reStructuredText
    roles (``:func:`x```) and literals (````x````) lose their markup, lines are joined."""
    paragraph = text.strip().split("\n\n")[0]
    paragraph = _LITERAL.sub(r"\1", _ROLE.sub(r"\1", paragraph))
    return " ".join(paragraph.split())


class Parser(argparse.ArgumentParser):
    """argparse that exits with status 2 and one line (its default), never a traceback, and
    prints its help as plain text (see :func:`plain`)."""

    def format_help(self) -> str:
        return _LITERAL.sub(r"\1", _ROLE.sub(r"\1", super().format_help()))

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"wsancvx: error: {message}\n")


def parse_options(pairs: Sequence[str]) -> dict[str, Any]:
    """``key=value`` pairs; values are read as JSON when they parse, else kept as strings."""
    options: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key:
            raise WsancvxError(f"option {pair!r}: expected key=value")
        try:
            options[key] = json.loads(raw)
        except json.JSONDecodeError:
            options[key] = raw
    return options


def non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0 (seeds)."""
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (steps, counts)."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def input_file(path: str) -> Path:
    """A readable regular file, or :class:`WsancvxError` saying what it is instead."""
    resolved = Path(path)
    if not resolved.exists():
        raise WsancvxError(f"{path}: no such file")
    mode = resolved.stat().st_mode
    if stat.S_ISDIR(mode):
        raise WsancvxError(f"{path}: is a directory, not an instance file")
    if not stat.S_ISREG(mode):
        raise WsancvxError(f"{path}: not a regular file (a device, FIFO or socket)")
    if not os.access(resolved, os.R_OK):
        raise WsancvxError(f"{path}: not readable")
    return resolved


def output_file(path: str, force: bool = False) -> Path:
    """Check, before any work is done, that ``path`` can be written atomically.

    The folder must exist and be writable (a temporary sibling is created and removed, as
    the atomic write will do); an existing file is replaced only with ``force``; a folder,
    device or FIFO is refused.
    """
    if not path:
        raise WsancvxError("output path is empty")
    target = Path(path)
    if target.exists():
        mode = target.stat().st_mode
        if stat.S_ISDIR(mode):
            raise WsancvxError(f"{path}: is a directory")
        if not stat.S_ISREG(mode):
            raise WsancvxError(f"{path}: not a regular file (a device, FIFO or socket)")
        if not force:
            raise WsancvxError(f"{path}: exists (use --force to replace it)")
    folder = target.parent
    if not folder.is_dir():
        raise WsancvxError(f"{path}: folder {str(folder)!r} does not exist")
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=f".{target.name}."):
            pass
    except OSError as exc:
        raise WsancvxError(f"{path}: cannot write there ({exc.strerror})") from None
    return target


def format_table(rows: list[tuple[str, str]]) -> str:
    width = max(len(key) for key, _ in rows)
    return "\n".join(f"  {key.ljust(width)}  {value}" for key, value in rows)


def fmt(value: float | None, spec: str = ".6g") -> str:
    return "-" if value is None else format(value, spec)


def scenario_from_args(args: argparse.Namespace) -> Any:
    from wsancvx.scenario import build_scenario, preset

    overrides: dict[str, Any] = {}
    for key in ("deployment", "energy_mode", "threshold_rule", "delay_rows", "T_th_app"):
        value = getattr(args, key, None)
        if value is not None:
            overrides[key] = value
    return build_scenario(preset(args.preset, **overrides), args.seed)


def add_scenario_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="paper",
                        help="paper | random-events | scaled-N (default: paper)")
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="deployment seed (default 0)")
    parser.add_argument("--deployment", choices=("uniform", "covered"))
    parser.add_argument("--energy-mode", dest="energy_mode", choices=("battery", "per-step"))
    parser.add_argument("--threshold-rule", dest="threshold_rule",
                        choices=("table1", "responsible", "application"))
    parser.add_argument("--delay-rows", dest="delay_rows", choices=("active", "onset", "none"))
    parser.add_argument("--T-th-app", dest="T_th_app", type=float, metavar="SECONDS",
                        help="T_th of --threshold-rule application")
