from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):
    # Each of the test processes runs its torch work on one thread: two workers on two cores,
    # not four threads fighting over them.
    import torch

    torch.set_num_threads(1)

FIXTURES = Path(__file__).resolve().parent / "fixtures"
sys.path.insert(0, str(FIXTURES))

import make_fixtures  # noqa: E402

#: Simulator settings for the short training drives of the tests: a strong crosswind and gusts,
#: so that a few seconds of nominal driving already show a spread of steering commands.
WINDY = {"disturbance": 2.0, "gust": 5.0}
#: The image size of the tests' simulated drives.
SMALL = {"width": 64, "height": 48}

CORPUS = Path(__file__).resolve().parents[2] / "shared" / "corpus"


@pytest.fixture(scope="session")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every fixture log, written once per test session with the real writers."""
    return make_fixtures.write_all(tmp_path_factory.mktemp("logs"))


@pytest.fixture(scope="session")
def tiny_monitors(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Tiny CFAM and SFAM trained once per session on one short nominal drive, and drives to
    analyse with them: ``nominal``, ``faulty`` (late-right) and ``weird`` (a topic name that
    needs escaping)."""
    from anomon_forensics.simulate import SimConfig, simulate
    from anomon_forensics.train.cfam import CfamTrainOptions, train_cfam
    from anomon_forensics.train.sfam import SfamTrainOptions, train_sfam

    root = tmp_path_factory.mktemp("tiny")
    nominal = root / "nominal.mcap"
    simulate(nominal, SimConfig(seconds=14, seed=41, **SMALL, **WINDY))
    cfam = CfamTrainOptions(preset="small", epochs=1, batch_size=32, quiet=True)
    train_cfam([nominal], root / "cfam.pt", cfam)
    sfam = SfamTrainOptions(
        preset="small", epochs=1, adversarial_epochs=0, batch_size=16, quiet=True
    )
    train_sfam([nominal], root / "sfam.pt", sfam)
    faulty = root / "late-right.mcap"
    simulate(faulty, SimConfig(scenario="late-right", seconds=14, seed=42, **SMALL))
    weird = root / "weird.mcap"
    simulate(
        weird, SimConfig(seconds=6, seed=43, camera_topic="<script>alert(1)</script>", **SMALL)
    )
    return {
        "root": root,
        "nominal": nominal,
        "faulty": faulty,
        "weird": weird,
        "cfam": root / "cfam.pt",
        "sfam": root / "sfam.pt",
    }


@pytest.fixture(scope="session")
def corpus() -> Path:
    if not CORPUS.is_dir():
        pytest.skip("../shared/corpus is not present")
    return CORPUS


def assert_nested_close(
    actual: Any, expected: Any, rel: float = 1e-6, abs_: float | None = None
) -> None:
    """``actual == expected`` for nested dicts and lists, floats to ``rel`` (or ``abs_``)."""
    if isinstance(expected, dict):
        assert isinstance(actual, dict)
        assert actual.keys() == expected.keys()
        for key in expected:
            assert_nested_close(actual[key], expected[key], rel, abs_)
    elif isinstance(expected, (list, tuple)):
        assert len(actual) == len(expected)
        for a, e in zip(actual, expected, strict=True):
            assert_nested_close(a, e, rel, abs_)
    elif isinstance(expected, float):
        assert actual == pytest.approx(expected, rel=rel, abs=abs_, nan_ok=True)
    else:
        assert actual == expected


def assert_valid_summary(summary: object) -> None:
    """``summary`` (a parsed ``summary.json``) follows the published JSON Schema."""
    import jsonschema

    from anomon_forensics.schemas import SUMMARY_SCHEMA

    schema = json.loads(SUMMARY_SCHEMA.read_text())
    jsonschema.validate(summary, schema, format_checker=jsonschema.FormatChecker())
