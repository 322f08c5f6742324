"""Outputs written whole, and only where the tool may write.

A file is built under a temporary name beside its target and renamed into place. A folder
(a report, an evaluation, an index of reports) is built in a staging folder inside it and
then moved in file by file; it carries a manifest, ``anomon-forensics.json``, listing every
file the tool wrote there. A later run may replace exactly those files and nothing else:
a folder without the manifest is written into only when it is empty, and a file of the
user's in an owned folder is never touched. A run killed while publishing leaves a manifest
that lists the old and the new files together, so the next run can still clean up.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager, suppress
from glob import escape as glob_escape
from pathlib import Path
from typing import Any

from anomon_forensics.errors import UsageError

MANIFEST = "anomon-forensics.json"
TOOL = "anomon-forensics"
STAGING_PREFIX = ".anomon-staging-"


def partial_name(target: Path) -> Path:
    """The temporary name an output is built under before it is renamed to ``target``."""
    return target.with_name(f".{target.name}.partial-{os.getpid()}")


@contextmanager
def atomic_file(target: Path) -> Iterator[Path]:
    """A temporary path beside ``target`` to write; renamed onto ``target`` when the block
    completes, removed when it fails."""
    target = Path(target)
    remove_dead_partials(target)
    tmp = partial_name(target)
    try:
        yield tmp
        tmp.replace(target)
    finally:
        tmp.unlink(missing_ok=True)


def staging_for(out: Path) -> Path:
    """An empty staging folder beside ``out`` (same file system, so the rename is atomic)."""
    remove_dead_partials(out)
    staging = partial_name(out)
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    return staging


def remove_dead_partials(target: Path) -> None:
    """Remove ``target``'s temporary files or folders left by runs that were killed (their
    process is gone); a live run's are left alone."""
    prefix = f".{target.name}.partial-"
    if not target.parent.is_dir():
        return
    for entry in target.parent.glob(f"{glob_escape(prefix)}*"):
        if entry.is_symlink() or not _dead_run(entry.name, prefix):
            continue
        if entry.is_dir():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)


def _read_manifest(folder: Path) -> dict[str, Any] | None:
    """The folder's manifest, or None when it has none (or one that is not ours)."""
    path = folder / MANIFEST
    if path.is_symlink() or not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("tool") != TOOL:
        return None
    files = record.get("files")
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return None
    return record


def owned_files(folder: Path) -> set[str]:
    """The files (relative paths) the manifest of ``folder`` says the tool wrote."""
    record = _read_manifest(folder)
    if record is None:
        return set()
    return {f for f in record["files"] if _is_safe_relative(f)}


def _is_safe_relative(name: str) -> bool:
    path = Path(name)
    return bool(name) and not path.is_absolute() and ".." not in path.parts


def _write_manifest(folder: Path, kind: str, files: Iterable[str]) -> None:
    record = {"tool": TOOL, "kind": kind, "files": sorted(set(files) | {MANIFEST})}
    with atomic_file(folder / MANIFEST) as tmp:
        tmp.write_text(json.dumps(record, indent=1) + "\n")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def _remove_dead_staging(folder: Path) -> None:
    """Remove staging folders of this tool left by runs that were killed."""
    for entry in folder.glob(f"{STAGING_PREFIX}*"):
        marker = _read_manifest(entry) if entry.is_dir() and not entry.is_symlink() else None
        staging = marker is not None and marker.get("kind") == "staging"
        if staging and _dead_run(entry.name, STAGING_PREFIX):
            shutil.rmtree(entry, ignore_errors=True)


def _dead_run(name: str, prefix: str) -> bool:
    """Whether ``name`` is ``prefix`` followed by the PID of a process that is gone."""
    pid = name[len(prefix) :]
    return pid.isdigit() and not _pid_alive(int(pid))


def check_own_file(path: Path, option: str, is_ours: Callable[[Path], bool]) -> None:
    """Refuse, with one line naming ``option``, to write the file ``path`` over anything
    ``is_ours`` does not recognise as this tool's (or over a link or a folder), or into a
    folder that does not exist."""
    if path.is_symlink() or (path.exists() and not path.is_file()):
        raise UsageError(f"{option} {path}: exists and is not a plain file")
    if path.exists() and not is_ours(path):
        raise UsageError(f"{option} {path}: exists and was not written by this tool")
    if not path.parent.is_dir():
        raise UsageError(f"{option} {path}: {path.parent} is not a folder")


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def check_output_folder(out: Path, inputs: Iterable[Path] = ()) -> Path:
    """Refuse, with one line, an ``out`` the tool may not write: a symbolic link, a file, a
    folder with content the tool did not write, one that holds an input (or lies inside an
    input folder), or one under a file. Returns ``out`` made absolute. Removes leftovers of
    this tool's killed runs inside it."""
    out = Path(os.path.abspath(out))
    if out.is_symlink():
        raise UsageError(f"{out} is a symbolic link; give the folder it points to")
    for source in inputs:
        real = Path(os.path.abspath(source))
        if _inside(real, out) or _inside(out, real):
            raise UsageError(
                f"{out} holds the input {source}; write the report to a folder outside it"
            )
    existing = out
    while not existing.exists() and not existing.is_symlink():
        existing = existing.parent
    if existing != out and not existing.is_dir():
        raise UsageError(f"cannot write {out}: {existing} is a file, not a folder")
    if existing == out:
        if not out.is_dir():
            raise UsageError(f"{out} exists and is not a folder")
        _remove_dead_staging(out)
        if _read_manifest(out) is None and any(out.iterdir()):
            raise UsageError(
                f"{out} is a folder this tool did not write (no {MANIFEST} in it); choose a "
                "new or empty folder"
            )
    if not os.access(existing, os.W_OK):
        raise UsageError(f"cannot write {out}: {existing} is not writable")
    return out


def claim_folder(out: Path, kind: str, inputs: Iterable[Path] = ()) -> Path:
    """Check ``out`` (:func:`check_output_folder`), create it if need be and mark it as the
    tool's with an empty manifest when it has none, so that what is later written inside
    it (reports of several logs) stays ours even if the run is killed midway."""
    out = check_output_folder(out, inputs)
    with output_errors(out):
        out.mkdir(parents=True, exist_ok=True)
        if _read_manifest(out) is None:
            _write_manifest(out, kind, [])
    return out


@contextmanager
def output_errors(out: Path) -> Iterator[None]:
    """Turn a file system error while writing ``out`` into one line naming the path."""
    try:
        yield
    except OSError as err:
        where = err.filename or out
        raise UsageError(f"cannot write {where}: {err.strerror or err}") from None


@contextmanager
def writing_folder(out: Path, kind: str, inputs: Iterable[Path] = ()) -> Iterator[Path]:
    """Build the content of ``out`` in the staging folder this yields; when the block
    completes, publish it: every staged file replaces its namesake in ``out``, files the
    tool wrote there before and did not write now are removed, and the manifest lists the
    new set. Files of anyone else are never touched; a staged name that would land on one
    is refused before anything is moved."""
    created = not os.path.lexists(out)
    out = claim_folder(out, kind, inputs)
    staging = out / f"{STAGING_PREFIX}{os.getpid()}"
    published = False
    try:
        with output_errors(out):
            shutil.rmtree(staging, ignore_errors=True)
            staging.mkdir()
            _write_manifest(staging, "staging", [])
            yield staging
            _publish(staging, out, kind)
            published = True
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if created and not published:  # leave no trace of a folder that never got content
            (out / MANIFEST).unlink(missing_ok=True)
            with suppress(OSError):
                out.rmdir()


def _staged_files(staging: Path) -> list[str]:
    return sorted(
        str(p.relative_to(staging))
        for p in staging.rglob("*")
        if p.is_file() and p.relative_to(staging) != Path(MANIFEST)
    )


def _publish(staging: Path, out: Path, kind: str) -> None:
    old = owned_files(out) - {MANIFEST}
    new = _staged_files(staging)
    for name in new:
        target = out / name
        foreign = name not in old and (target.exists() or target.is_symlink())
        if foreign or any(_blocks(out / parent) for parent in Path(name).parents):
            raise UsageError(
                f"{target} was not written by this tool; move it away or choose another folder"
            )
    _write_manifest(out, kind, old | set(new))  # a run killed below still owns every file
    for name in new:
        target = out / name
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staging / name, target)
    for name in sorted(old - set(new)):
        target = out / name
        if target.is_file() or target.is_symlink():
            target.unlink()
        for parent in Path(name).parents:
            folder = out / parent
            if parent != Path(".") and folder.is_dir() and not any(folder.iterdir()):
                folder.rmdir()
    _write_manifest(out, kind, new)


def _blocks(path: Path) -> bool:
    """Whether ``path`` is something other than a folder staged files may go into."""
    return path.is_symlink() or (path.exists() and not path.is_dir())
