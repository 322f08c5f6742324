"""What CI jobs read: JUnit XML, GitHub annotations, one JSON shape, --keep-going, real times."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pandas as pd
import pytest
from conftest import assert_valid_summary
from typer.testing import CliRunner

from anomon_forensics.cli import app
from anomon_forensics.times import parse_time, utc_iso

runner = CliRunner()


def analyze(
    tiny: dict[str, Path],
    logs: list[Path],
    out: Path,
    *extra: str,
    env: dict[str, str] | None = None,
) -> tuple[int, str, str]:
    result = runner.invoke(
        app,
        ["analyze", *map(str, logs), "--out", str(out), "--cfam", str(tiny["cfam"]), *extra],
        env=env,
    )
    return result.exit_code, result.stdout, result.stderr


@pytest.fixture(scope="module")
def two_drives(
    tiny_monitors: dict[str, Path], tmp_path_factory: pytest.TempPathFactory
) -> dict[str, object]:
    """Both tiny drives analysed at a CFAM threshold that makes incidents, with JUnit."""
    root = tmp_path_factory.mktemp("ci")
    junit = root / "junit.xml"
    logs = [tiny_monitors["faulty"], tiny_monitors["nominal"]]
    code, stdout, stderr = analyze(
        tiny_monitors,
        logs,
        root / "reports",
        "--junit",
        str(junit),
        "--fail-on",
        "incident",
        "--cfam-threshold",
        "0.05",
        "--json",
        env={"GITHUB_ACTIONS": "true"},
    )
    return {"code": code, "stdout": stdout, "stderr": stderr, "junit": junit, "root": root}


def test_junit_has_a_case_per_log_and_a_failure_per_incident(two_drives: dict[str, object]) -> None:
    assert two_drives["code"] == 1, two_drives["stderr"]
    summaries = json.loads(str(two_drives["stdout"]))
    root = ET.parse(str(two_drives["junit"])).getroot()
    cases = root.findall("./testsuite/testcase")
    assert [c.get("name") for c in cases] == [s["input"]["path"] for s in summaries]
    for case, summary in zip(cases, summaries, strict=True):
        failures = case.findall("failure")
        assert len(failures) == len(summary["incidents"])
        for failure, incident in zip(failures, summary["incidents"], strict=True):
            assert f"incident #{incident['id']}" in str(failure.get("message"))
            assert incident["start_utc"] in str(failure.get("message"))
            assert "index.html" in str(failure.text)
    total = sum(len(s["incidents"]) for s in summaries)
    assert total > 0
    assert root.get("failures") == str(total)
    assert root.get("tests") == "2"


def test_github_annotations_name_each_incident(two_drives: dict[str, object]) -> None:
    summaries = json.loads(str(two_drives["stdout"]))
    lines = [line for line in str(two_drives["stderr"]).splitlines() if line.startswith("::")]
    expected = sum(len(s["incidents"]) for s in summaries)
    assert len([line for line in lines if line.startswith("::error file=")]) == expected
    assert all("title=incident #" in line for line in lines)


def test_json_is_a_list_of_valid_summaries_with_real_times(
    two_drives: dict[str, object], tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    summaries = json.loads(str(two_drives["stdout"]))
    assert isinstance(summaries, list)
    assert len(summaries) == 2
    for summary in summaries:
        assert_valid_summary(summary)
        assert summary["input"]["start_utc"].startswith("20")
        assert set(summary["versions"]) >= {"torch", "numpy", "opencv"}
    code, stdout, _ = analyze(tiny_monitors, [tiny_monitors["nominal"]], tmp_path / "r", "--json")
    assert code == 0
    (one,) = json.loads(stdout)
    assert_valid_summary(one)
    frames = pd.read_csv(tmp_path / "r" / "frames.csv")
    assert "log_time_ns" in frames.columns
    assert (frames["log_time_ns"] >= frames["stamp_ns"].min() - 10**9).all()


def test_keep_going_records_a_failed_log_and_analyses_the_rest(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    missing = tmp_path / "missing.mcap"
    junit = tmp_path / "junit.xml"
    logs = [tiny_monitors["nominal"], missing]
    code, stdout, stderr = analyze(
        tiny_monitors, logs, tmp_path / "r", "--keep-going", "--json", "--junit", str(junit)
    )
    assert code == 2
    records = json.loads(stdout)
    assert [r["verdict"] for r in records][1] == "error"
    assert "no such file" in records[1]["error"]
    assert records[0]["verdict"] in ("pass", "incident")
    assert (tmp_path / "r" / tiny_monitors["nominal"].name / "summary.json").is_file()
    assert "missing.mcap" in (tmp_path / "r" / "index.html").read_text()
    errors = ET.parse(junit).getroot().findall("./testsuite/testcase/error")
    assert len(errors) == 1
    assert "no such file" in str(errors[0].get("message"))
    assert "(skipped; --keep-going)" in stderr


def test_a_junit_path_holding_another_file_is_refused_before_scoring(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    theirs = tmp_path / "results.xml"
    theirs.write_text("<testsuites name='pytest'/>")
    code, _, stderr = analyze(
        tiny_monitors, [tiny_monitors["nominal"]], tmp_path / "r", "--junit", str(theirs)
    )
    assert code == 2
    assert "was not written by this tool" in stderr
    assert theirs.read_text() == "<testsuites name='pytest'/>"
    assert not (tmp_path / "r").exists()


def test_dash_h_is_help() -> None:
    result = runner.invoke(app, ["analyze", "-h"])
    assert result.exit_code == 0
    assert "--junit" in result.stdout
    assert "--keep-going" in result.stdout


@pytest.fixture(scope="module")
def whole_span(
    tiny_monitors: dict[str, Path], tmp_path_factory: pytest.TempPathFactory
) -> tuple[int, int]:
    """The first and last frame times of the whole nominal drive, as ``analyze`` reports them."""
    out = tmp_path_factory.mktemp("whole") / "all"
    code, stdout, stderr = analyze(tiny_monitors, [tiny_monitors["nominal"]], out, "--json")
    assert code == 0, stderr
    (whole,) = json.loads(stdout)
    return whole["input"]["start_ns"], whole["input"]["end_ns"]


@pytest.mark.parametrize(
    ("start", "end"),
    [("2", "6"), ("2", None), (None, "6"), ("UTC", "NS")],
)
def test_start_and_end_analyse_a_part_of_the_log(
    tiny_monitors: dict[str, Path],
    whole_span: tuple[int, int],
    tmp_path: Path,
    start: str | None,
    end: str | None,
) -> None:
    first, last = whole_span
    if start == "UTC":  # the same span, given absolutely
        start = utc_iso(first + 2 * 10**9)
        end = str(first + 6 * 10**9)
    extra = [*(["--start", start] if start else []), *(["--end", end] if end else [])]
    code, stdout, stderr = analyze(
        tiny_monitors, [tiny_monitors["nominal"]], tmp_path / "part", "--json", *extra
    )
    assert code == 0, stderr
    (part,) = json.loads(stdout)
    low = first + 2 * 10**9 - 10**6 if start else first
    high = first + 6 * 10**9 if end else last
    assert low <= part["input"]["start_ns"] <= low + 10**8
    assert high - 10**8 <= part["input"]["end_ns"] <= high
    assert part["examined"]["enough"]


def test_a_bad_time_or_an_empty_span_is_one_line(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    for extra, needle in (
        (["--start", "noon"], "give seconds from the start"),
        (["--start", "5", "--end", "3"], "--end must come after --start"),
        (["--start", "500"], "no camera frame lies between"),
    ):
        code, _, stderr = analyze(tiny_monitors, [tiny_monitors["nominal"]], tmp_path / "r", *extra)
        assert code == 2
        assert needle in stderr
        assert len(stderr.strip().splitlines()) == 1


def test_times_round_trip_to_the_nanosecond() -> None:
    for ns in (1_700_000_000_012_426_817, 0, 1_234_567_890_000_000_001):
        assert parse_time(utc_iso(ns), 0, "--start") == ns
    assert parse_time("2023-11-14 22:13:20.5+01:00", 0, "--start") == 1_699_996_400_500_000_000
    assert parse_time("1.25", 10**18, "--start") == 10**18 + 1_250_000_000
    assert parse_time("1700000000012426817", 0, "--start") == 1_700_000_000_012_426_817


def test_quiet_and_verbose(tiny_monitors: dict[str, Path], tmp_path: Path) -> None:
    args = ["analyze", str(tiny_monitors["nominal"]), "--cfam", str(tiny_monitors["cfam"])]
    quiet = runner.invoke(app, ["-q", *args, "--out", str(tmp_path / "q")])
    assert quiet.exit_code == 0, quiet.stderr
    assert quiet.stdout == ""
    assert (tmp_path / "q" / "summary.json").is_file()
    loud = runner.invoke(app, ["-v", *args, "--out", str(tmp_path / "v")])
    assert loud.exit_code == 0, loud.stderr
    assert "report in" in loud.stdout
    assert "decode " in loud.stdout
    assert "cfam " in loud.stdout


def test_help_lists_the_choices() -> None:
    analyze_help = runner.invoke(app, ["analyze", "--help"]).stdout
    assert "[cpu|cuda]" in analyze_help
    assert "[header|log]" in analyze_help
    assert "[cusum|k-of-n]" in analyze_help
    simulate_help = runner.invoke(app, ["simulate", "--help"]).stdout
    assert "[sedan|van|compact|shuttle|truck]" in simulate_help
    assert "[mcap|ros1|ros2]" in simulate_help


def test_the_shipped_monitors_can_be_named(tiny_monitors: dict[str, Path], tmp_path: Path) -> None:
    from anomon_forensics.hashing import path_sha256
    from anomon_forensics.shipped import CFAM

    result = runner.invoke(
        app,
        [
            "analyze",
            str(tiny_monitors["nominal"]),
            "--out",
            str(tmp_path / "r"),
            "--cfam",
            "shipped",
        ],
    )
    assert result.exit_code == 0, result.stderr
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["models"]["cfam"]["sha256"] == path_sha256(CFAM)


def test_known_faults_beside_the_log_are_shown_not_judged(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    import shutil

    log = tmp_path / "drive.mcap"
    shutil.copy(tiny_monitors["nominal"], log)
    (tmp_path / "drive.mcap.labels.csv").write_text(
        "start,end,fault_class,note\n3.0,5.0,controller,driver took over\n"
    )
    out = tmp_path / "r"
    code, _, stderr = analyze(tiny_monitors, [log], out)
    assert code == 0, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert_valid_summary(summary)
    assert summary["known_faults"]["source"] == "drive.mcap.labels.csv"
    (fault,) = summary["known_faults"]["faults"]
    assert (fault["start_s"], fault["end_s"], fault["fault_class"]) == (3.0, 5.0, "controller")
    assert "Known faults" in (out / "index.html").read_text()
    code, _, _ = analyze(tiny_monitors, [tiny_monitors["faulty"]], tmp_path / "f")
    truth = json.loads((tmp_path / "f" / "summary.json").read_text())["known_faults"]
    assert truth["source"] == "late-right.mcap.truth.json"
    assert [f["kind"] for f in truth["faults"]] == ["late-right"]
