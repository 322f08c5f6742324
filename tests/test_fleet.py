"""Fleets: the fleet summary of a multi-log run, and the same run on a local Ray."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from conftest import SMALL
from typer.testing import CliRunner

from anomon_forensics.cli import app
from anomon_forensics.fleet.ray_executor import RayOptions, ray_executor
from anomon_forensics.pipeline import analyze_logs
from anomon_forensics.report.fleet import fleet_summary

runner = CliRunner()


def _summary(name: str, verdict: str, seconds: float, incidents: list[list[str]]) -> dict:
    return {
        "input": {"path": f"/logs/{name}", "name": name, "duration_s": seconds},
        "verdict": verdict,
        "incidents": [{"id": i + 1, "monitors": m} for i, m in enumerate(incidents)],
        "examined": {"enough": verdict != "inconclusive", "text": "12 % of frames scored"},
        "data_quality": {
            "undecodable_frames": 3 if name == "c" else 0,
            "undecodable_commands": 0,
            "frames_without_command": 0,
            "backwards_stamps": 0,
            "duplicate_stamps": 0,
            "nonfinite_commands": 0,
            "gaps": [],
        },
    }


def test_fleet_summary_counts_verdicts_rates_and_problems() -> None:
    summaries = [
        _summary("a", "pass", 1800.0, []),
        _summary("b", "incident", 1800.0, [["cfam"], ["cfam", "sensor"], ["sfam"]]),
        _summary("c", "inconclusive", 3600.0, []),
        {
            "input": {"path": "/logs/d", "name": "d", "duration_s": 0.0},
            "incidents": [],
            "verdict": "error",
            "error": "/logs/d: not a log",
        },
    ]
    fleet = fleet_summary(["a", "b", "c", "d"], summaries)
    assert fleet["drives"] == 4
    assert fleet["hours"] == pytest.approx(2.0)
    assert fleet["verdicts"] == {"pass": 1, "incident": 1, "inconclusive": 1, "error": 1}
    # three incidents in two hours; the one CFAM and the sensor channel raised counts for both
    assert fleet["incidents_per_hour"] == {"all": 1.5, "cfam": 1.0, "sfam": 0.5, "sensor": 0.5}
    assert [row["name"] for row in fleet["most_incidents"]] == ["b"]
    assert fleet["most_incidents"][0]["incidents_per_hour"] == pytest.approx(6.0)
    problems = {row["name"]: row["problems"] for row in fleet["data_quality"]}
    assert problems == {
        "c": ["12 % of frames scored", "3 undecodable camera frames"],
        "d": ["not analysed: /logs/d: not a log"],
    }


def test_a_multi_log_run_writes_the_fleet_summary(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "fleet"
    result = runner.invoke(
        app,
        [
            "analyze",
            str(tiny_monitors["faulty"]),
            str(tmp_path / "missing.mcap"),
            "--out",
            str(out),
            "--cfam",
            str(tiny_monitors["cfam"]),
            "--keep-going",
        ],
    )
    assert result.exit_code == 2, result.stderr
    fleet = json.loads((out / "fleet.json").read_text())
    assert fleet["drives"] == 2
    assert fleet["verdicts"]["error"] == 1
    assert sum(fleet["verdicts"].values()) == 2
    summaries = [json.loads((out / n / "summary.json").read_text()) for n in ("late-right.mcap",)]
    assert fleet["incidents"] == sum(len(s["incidents"]) for s in summaries)
    page = (out / "fleet.html").read_text()
    assert "missing.mcap" in page
    assert "not analysed" in page
    assert 'href="fleet.html"' in (out / "index.html").read_text()
    manifest = json.loads((out / "anomon-forensics.json").read_text())
    assert {"fleet.json", "fleet.html"} <= set(json.dumps(manifest).split('"'))


# --- on a local Ray --------------------------------------------------------------------------

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def local_ray() -> Any:
    """A Ray of two CPUs on this machine, for the module's tests."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def four_drives(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Four short small drives: two nominal (6 s), a late turn and a frozen camera (14 s)."""
    from anomon_forensics.simulate import SimConfig, simulate

    root = tmp_path_factory.mktemp("fleet")
    plan = [("nominal", 61), ("late-right", 42), ("frozen-camera", 42), ("nominal", 64)]
    seconds = {"late-right": 14, "frozen-camera": 14}
    paths = []
    for scenario, seed in plan:
        path = root / f"{scenario}-{seed}.mcap"
        length = seconds.get(scenario, 6)
        simulate(path, SimConfig(scenario=scenario, seconds=length, seed=seed, **SMALL))
        paths.append(path)
    return paths


@pytest.fixture(scope="module")
def local_run(
    tiny_monitors: dict[str, Path],
    four_drives: list[Path],
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[list, dict[str, Any]]:
    """The four drives analysed one after the other in this process: the records and the
    reports every Ray run must equal."""
    out = tmp_path_factory.mktemp("local") / "reports"
    return _run(tiny_monitors, four_drives, out), _reports(out)


def _run(
    setup: dict[str, Path],
    logs: list[Path],
    out: Path,
    executor: Any = None,
    slice_s: float | None = None,
) -> list:
    results = analyze_logs(
        logs,
        out,
        setup["cfam"],
        setup["sfam"],
        echo=lambda line: None,
        warn=lambda line: None,
        live=False,
        executor=executor,
        slice_s=slice_s,
    )
    return [r.as_record() for r in results]


def _reports(out: Path) -> dict[str, Any]:
    """Every report's summary, and the fleet summary, as written."""
    found = {p.parent.name: json.loads(p.read_text()) for p in out.glob("*/summary.json")}
    found["fleet"] = json.loads((out / "fleet.json").read_text())
    return found


def _whole(report: Path) -> None:
    """Every file the report's manifest lists is there, and nothing half-written is left."""
    manifest = json.loads((report / "anomon-forensics.json").read_text())
    listed = manifest["files"]
    assert listed
    assert all((report / name).is_file() for name in listed)
    assert not [p for p in report.iterdir() if p.name.startswith(".")], list(report.iterdir())
    json.loads((report / "summary.json").read_text())


def test_ray_run_equals_the_local_run(
    local_ray: Any,
    tiny_monitors: dict[str, Path],
    four_drives: list[Path],
    local_run: tuple[list, dict[str, Any]],
    tmp_path: Path,
) -> None:
    there = _run(tiny_monitors, four_drives, tmp_path / "ray", ray_executor(RayOptions()))
    assert there == local_run[0]
    assert _reports(tmp_path / "ray") == local_run[1]
    for report in (tmp_path / "ray").glob("*/summary.json"):
        _whole(report.parent)


@contextmanager
def killing_one_worker(task: str) -> Iterator[list[int]]:
    """Inside, the first worker seen running a Ray task named ``task`` is killed mid-task;
    yields the killed process ids (one, once it happened)."""
    import psutil

    killed: list[int] = []
    done = threading.Event()

    def kill_one_worker() -> None:
        while not done.is_set() and not killed:
            for process in psutil.process_iter(["pid", "cmdline"]):
                if f"ray::{task}" in " ".join(process.info["cmdline"] or []):
                    time.sleep(0.2)  # well inside the task: it has loaded and is scoring
                    process.kill()
                    killed.append(process.info["pid"])
                    break
            time.sleep(0.01)

    killer = threading.Thread(target=kill_one_worker)
    killer.start()
    try:
        yield killed
    finally:
        done.set()
        killer.join()


def test_long_logs_in_time_slices_on_ray_equal_the_local_run(
    local_ray: Any,
    tiny_monitors: dict[str, Path],
    four_drives: list[Path],
    local_run: tuple[list, dict[str, Any]],
    tmp_path: Path,
) -> None:
    """The 14 s drives go in slices of about 2 s (64 frames), one nested task each (one of
    them killed mid-slice and retried); the 6 s ones in one piece. Every report equals the
    local run's."""
    out = tmp_path / "ray"
    with killing_one_worker("score_part_task") as killed:
        got = _run(tiny_monitors, four_drives, out, ray_executor(RayOptions()), slice_s=2.0)
    assert killed, "no slice ran as a task of its own"
    assert got == local_run[0]
    assert _reports(out) == local_run[1]
    for log in four_drives:
        _whole(out / log.name)


def test_a_worker_killed_mid_run_is_retried_and_every_report_is_whole(
    local_ray: Any,
    tiny_monitors: dict[str, Path],
    four_drives: list[Path],
    local_run: tuple[list, dict[str, Any]],
    tmp_path: Path,
) -> None:
    out = tmp_path / "ray"
    with killing_one_worker("analyze_task") as killed:
        got = _run(tiny_monitors, four_drives, out, ray_executor(RayOptions(retries=2)))
    assert killed, "no worker was running a task to kill"
    assert got == local_run[0]
    for log in four_drives:
        _whole(out / log.name)
    assert _reports(out) == local_run[1]


def test_ray_options_are_checked(tmp_path: Path, tiny_monitors: dict[str, Path]) -> None:
    base = ["analyze", str(tiny_monitors["nominal"]), "--out", str(tmp_path / "o")]
    base += ["--cfam", str(tiny_monitors["cfam"])]
    result = runner.invoke(app, [*base, "--ray-address", "localhost:1"])
    assert result.exit_code == 2
    assert result.stderr.strip() == "error: --ray-address needs --executor ray"
    result = runner.invoke(app, [*base, "--executor", "ray", "--ray-cpus", "0"])
    assert result.exit_code == 2
    assert "positive --ray-cpus" in result.stderr
    result = runner.invoke(app, [*base, "--slice-seconds", "60"])
    assert result.exit_code == 2
    assert result.stderr.strip() == "error: --slice-seconds needs --executor ray"
    assert not (tmp_path / "o").exists()
