"""The only place that reads and writes model files.

A model file is a dict of tensors and plain values (DESIGN.md section 4) saved with
``torch.save`` and read back with ``torch.load(weights_only=True)``, so a file a user hands us
is never unpickled into arbitrary objects.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch

from anomon_forensics.errors import ForensicsError
from anomon_forensics.folders import atomic_file

FORMAT_NAME = "anomon-forensics-model"
FORMAT_VERSION = 1
PLAIN = (str, int, float, bool, type(None))
#: Every kind of model file the tool writes.
KINDS = ("cfam", "sfam", "regressor", "motion")


class ModelFileError(ForensicsError):
    """A model file is missing, damaged, of another kind, or holds non-plain objects."""

    def __init__(self, path: Path | str, problem: str) -> None:
        self.path = Path(path)
        super().__init__(f"{self.path}: {problem}")


def _check_plain(value: Any, where: str) -> None:
    if isinstance(value, (torch.Tensor, PLAIN)):
        return
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise TypeError(f"{where}: key {key!r} is not a string")
            _check_plain(item, f"{where}.{key}")
        return
    if isinstance(value, (list, tuple)):
        for index, item in enumerate(value):
            _check_plain(item, f"{where}[{index}]")
        return
    raise TypeError(f"{where} is a {type(value).__name__}, not a tensor or plain value")


#: The keys :func:`save_model` adds to a payload.
HEADER = ("format", "version", "kind")


def save_model(path: Path, kind: str, payload: dict[str, Any]) -> None:
    """Write a model file atomically (a temporary file renamed into place)."""
    record = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "kind": kind, **payload}
    _check_plain(record, "model")
    check_model_output(Path(path))
    with atomic_file(Path(path)) as tmp:
        torch.save(record, tmp)


def check_model_output(path: Path) -> None:
    """Refuse, before any long work, to write a model over anything but a model file of
    ours."""
    if path.is_symlink() or (path.exists() and not path.is_file()):
        raise ModelFileError(path, "exists and is not a plain file; choose another --out")
    if not path.exists():
        return
    try:
        load_model(path, KINDS)
    except ModelFileError:
        raise ModelFileError(
            path, "exists and is not a model file of this tool; it is left as it is"
        ) from None


def load_model(path: Path | str, kind: str | tuple[str, ...]) -> dict[str, Any]:
    """Read a model file of ``kind`` (``cfam``, ``sfam``, ... or one of several), refusing
    anything else."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(path, "no such model file")
    if not zipfile.is_zipfile(path):  # torch.save writes a zip archive
        raise ModelFileError(path, "not an anomon-forensics model file")
    try:
        record = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        raise ModelFileError(
            path, "refused: the file holds objects other than tensors and plain values"
        ) from err
    except Exception as err:
        raise ModelFileError(path, f"not a readable model file ({type(err).__name__})") from err
    if not isinstance(record, dict) or record.get("format") != FORMAT_NAME:
        raise ModelFileError(path, "not an anomon-forensics model file")
    if record.get("version") != FORMAT_VERSION:
        raise ModelFileError(path, f"model format version {record.get('version')} is not supported")
    kinds = (kind,) if isinstance(kind, str) else kind
    if record.get("kind") not in kinds:
        raise ModelFileError(
            path, f"a {record.get('kind')} model, not a {' or '.join(kinds)} model"
        )
    return record


def model_payload(record: dict[str, Any]) -> dict[str, Any]:
    """A loaded model ``record`` without the :data:`HEADER` :func:`save_model` adds: what to
    give it again to write the model with changes."""
    return {key: value for key, value in record.items() if key not in HEADER}
