"""SHA-256 of the files the tool reads: logs (a file or a bag folder) and model files."""

from __future__ import annotations

import hashlib
from pathlib import Path


def path_sha256(path: Path) -> str:
    """SHA-256 of a file, or of a folder's files in name order (each preceded by its path
    inside the folder, so that renaming a file changes the digest)."""
    path = Path(path)
    digest = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for file in files:
        if path.is_dir():
            digest.update(file.relative_to(path).as_posix().encode())
        with file.open("rb") as stream:
            for block in iter(lambda: stream.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()
