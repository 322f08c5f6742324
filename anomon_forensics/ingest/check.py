"""``inspect --check``: what the container lets us validate, like ``mcap doctor``.

Every reader already checks what it reads (MCAP chunk CRCs, record layout) and warns where
it skips or stops. For an MCAP the check also streams the whole file front to back through
the library's validating reader, which checks every chunk CRC and the data section's CRC
and that the file ends with its footer: damage an indexed read never visits shows there.
"""

from __future__ import annotations

from pathlib import Path

from mcap.stream_reader import StreamReader

from anomon_forensics.errors import describe_exception

from .open import sniff_format


def container_damage(path: Path) -> list[str]:
    """Damage a validating front-to-back read of the container finds (MCAP only; other
    containers are validated by their readers as they are scanned)."""
    if sniff_format(path) != "mcap":
        return []
    size = path.stat().st_size
    records = 0
    with path.open("rb") as stream:
        reader = StreamReader(stream, validate_crcs=True, record_size_limit=size)
        try:
            for _ in reader.records:
                records += 1
        except Exception as err:  # whatever the damage, say where reading it failed
            offset = stream.tell()
            return [
                f"{path}: front-to-back read failed after {records} records (near byte "
                f"{offset} of {size}): {describe_exception(err)}"
            ]
    return []
