"""Output folders written whole: built in a staging folder, then renamed into place."""

from __future__ import annotations

import os
import shutil
from pathlib import Path


def staging_for(out: Path) -> Path:
    """An empty staging folder beside ``out`` (same file system, so the rename is atomic)."""
    staging = out.with_name(f".{out.name}.partial-{os.getpid()}")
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
