"""The published JSON Schemas of the tool's outputs (``summary.schema.json``)."""

from __future__ import annotations

from pathlib import Path

SUMMARY_SCHEMA = Path(__file__).resolve().parent / "summary.schema.json"
