"""What every notebook shares: where it writes, and how it shows a report section.

A notebook writes into its own folder, ``notebooks/output/<notebook>/`` (git-ignored), or
into ``$WSANCVX_OUTPUT`` when that is set (the notebook test and the docs build give each
notebook a temporary folder). Quick mode unless ``WSANCVX_QUICK=0``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from IPython.display import Image, Markdown, display

IMAGE = re.compile(r"!\[[^\]]*\]\(([^)\s]+\.png)\)")


def quick() -> bool:
    """Quick mode (the default), unless ``WSANCVX_QUICK=0``."""
    return os.environ.get("WSANCVX_QUICK", "1") != "0"


def output_folder(notebook: str) -> Path:
    """The folder a notebook writes its tables, figures and cell cache into."""
    folder = Path(os.environ.get("WSANCVX_OUTPUT") or Path("output") / notebook)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def show(section: str, folder: Path) -> None:
    """Display a report section with its figures embedded as outputs: the Markdown between
    the figures as Markdown, each figure (a PNG linked relative to ``folder``) as an image."""
    start = 0
    for match in IMAGE.finditer(section):
        _markdown(section[start:match.start()])
        display(Image(filename=str(_resolve(match[1], folder))))
        start = match.end()
    _markdown(section[start:])


def _resolve(link: str, folder: Path) -> Path:
    for candidate in (folder / link, folder.parent / link, Path(link)):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"the section links {link}, which was not drawn under {folder}")


def _markdown(text: str) -> None:
    # PDF links point into the output folder, which the rendered notebook does not carry.
    text = re.sub(r"\s*\(\[PDF\]\([^)]*\)\)", "", text).strip()
    if text:
        display(Markdown(text))
