"""Files that are complete or absent: written beside their place under a temporary name, renamed onto it at the end
(a rename within one folder is atomic), removed if the writing fails."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def check_can_make(path, error: type[ValueError] = ValueError, field: str = "out", folder: bool = False) -> None:
    """Bad input, found before anything is written: ``path`` (a file, or with ``folder`` a folder, to be made,
    folders on the way included) cannot lie under a file, nor be (with ``folder``) an existing file or a dangling
    link, and the folder it would be made in must be writable."""
    target = Path(path).absolute()
    if folder and (target.exists() or target.is_symlink()) and not target.is_dir():
        raise error(f"{field}: {target} exists and is not a folder")
    existing = next(p for p in (target, *target.parents) if p.exists())
    if existing != target and not existing.is_dir():
        raise error(f"{field}: {existing} is a file, not a folder, so {target} cannot be made")
    where = existing if existing.is_dir() else existing.parent
    if not os.access(where, os.W_OK | os.X_OK):
        raise error(f"{field}: the folder {where} is not writable")


@contextmanager
def atomic_path(path) -> Iterator[Path]:
    """A temporary path to write ``path`` through; it keeps the suffix (matplotlib picks the format by it)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        yield tmp
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
