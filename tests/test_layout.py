"""The package's stages import one way: each only from the stages before it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "anomon_forensics"
#: ``analyze``'s stages in the order data flows through them, by top-level module name.
STAGES = [
    ("ingest", {"ingest"}),
    ("align", {"align", "drive"}),
    ("scoring", {"scoring"}),
    ("detection", {"detection"}),
    ("evidence", {"evidence"}),
    ("analysis", {"analysis"}),
    ("report", {"report"}),
    ("pipeline", {"pipeline"}),
    ("fleet", {"fleet"}),
]
#: What the report, a pure sink, must never reach for.
NOT_IN_REPORT = {"ingest", "align", "drive", "scoring", "models", "train", "baselines", "pipeline"}


def _top_level(module: Path) -> str:
    parts = module.relative_to(PACKAGE).with_suffix("").parts
    return parts[0]


def imported_modules(path: Path) -> set[str]:
    """The top-level ``anomon_forensics`` modules that ``path`` imports."""
    tree = ast.parse(path.read_text())
    package = list(path.relative_to(PACKAGE.parent).with_suffix("").parts[:-1])
    found = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
                names = [target] if node.module else [f"{target}.{a.name}" for a in node.names]
            elif node.module:
                names = [node.module]
        for name in names:
            parts = name.split(".")
            if parts[0] == "anomon_forensics" and len(parts) > 1:
                found.add(parts[1])
    return found


def _stage_of(top: str) -> int | None:
    for number, (_, members) in enumerate(STAGES):
        if top in members:
            return number
    return None


def _files() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", _files(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_a_stage_imports_only_earlier_stages(path: Path) -> None:
    own = _stage_of(_top_level(path))
    if own is None:
        return
    later = {
        top
        for top in imported_modules(path)
        if (stage := _stage_of(top)) is not None and stage > own
    }
    assert not later, f"{path.name} ({STAGES[own][0]}) imports later stages: {sorted(later)}"


def test_the_report_is_a_pure_sink() -> None:
    for path in (PACKAGE / "report").rglob("*.py"):
        reached = imported_modules(path) & NOT_IN_REPORT
        assert not reached, f"report/{path.name} imports {sorted(reached)}"


def test_the_import_finder_sees_relative_and_absolute_imports() -> None:
    module = PACKAGE / "report" / "render.py"
    found = imported_modules(module)
    assert {"analysis", "detection", "folders"} <= found
    assert imported_modules(PACKAGE / "pipeline.py") >= {"report", "scoring", "drive", "ingest"}
