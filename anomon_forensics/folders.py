"""Outputs written whole: a file or folder is built under a temporary name beside its
target (same file system) and renamed into place when complete, so an interrupted run never
leaves a half-written output that looks whole."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def partial_name(target: Path) -> Path:
    """The temporary name an output is built under before it is renamed to ``target``."""
    return target.with_name(f".{target.name}.partial-{os.getpid()}")


@contextmanager
def atomic_file(target: Path) -> Iterator[Path]:
    """A temporary path beside ``target`` to write; renamed onto ``target`` when the block
    completes, removed when it fails."""
    target = Path(target)
    tmp = partial_name(target)
    try:
        yield tmp
        tmp.replace(target)
    finally:
        tmp.unlink(missing_ok=True)


def staging_for(out: Path) -> Path:
    """An empty staging folder beside ``out`` (same file system, so the rename is atomic)."""
    staging = partial_name(out)
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    return staging


def replace_folder(staging: Path, out: Path) -> None:
    """Move the finished ``staging`` folder to ``out``, replacing an earlier one there."""
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        out.rename(old)
        staging.rename(out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        staging.rename(out)
