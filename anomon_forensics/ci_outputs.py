"""What a CI job reads of an analysis besides the exit code: a JUnit XML file (one test case
per log, a failure per incident) and GitHub Actions annotations."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .folders import atomic_file, check_own_file

SUITE_NAME = "anomon-forensics"


@dataclass(frozen=True)
class DriveResult:
    """One log of an ``analyze`` run: its summary, or the one-line error that stopped it."""

    log: Path
    report: Path | None
    summary: dict[str, Any] | None = None
    error: str | None = None

    @property
    def verdict(self) -> str:
        return "error" if self.summary is None else str(self.summary["verdict"])

    def as_record(self) -> dict[str, Any]:
        """The summary, or for a failed log a record of the same outline saying why."""
        if self.summary is not None:
            return self.summary
        return {
            "input": {"path": str(self.log), "name": self.log.name, "duration_s": 0.0},
            "incidents": [],
            "verdict": "error",
            "error": self.error,
        }


def incident_line(incident: dict[str, Any]) -> str:
    monitors = "+".join(incident["monitors"]).upper()
    return (
        f"incident #{incident['id']} at {incident['start_s']:.2f}-{incident['end_s']:.2f} s "
        f"({incident['start_utc']}) by {monitors}, peak {incident['peak_deviation']}"
    )


def check_junit_target(path: Path) -> None:
    """Refuse a ``--junit`` path holding anything but a JUnit file this tool wrote."""
    check_own_file(path, "--junit", _is_our_junit)


def _is_our_junit(path: Path) -> bool:
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return False
    return root.tag == "testsuites" and root.get("name") == SUITE_NAME


def write_junit(path: Path, results: Sequence[DriveResult], failing: set[str]) -> None:
    """One ``testcase`` per log: a ``failure`` per incident (when ``incident`` fails the run),
    an ``error`` for an inconclusive drive (when it fails the run) or a log that could not be
    analysed; the report's path in each case's output."""
    suites = ET.Element("testsuites", name=SUITE_NAME)
    suite = ET.SubElement(suites, "testsuite", name=f"{SUITE_NAME} analyze")
    failures = errors = 0
    for result in results:
        seconds = 0.0 if result.summary is None else result.summary["input"]["duration_s"]
        case = ET.SubElement(
            suite, "testcase", classname=SUITE_NAME, name=str(result.log), time=f"{seconds:.3f}"
        )
        report = f"report: {result.report / 'index.html'}" if result.report else ""
        if result.summary is None:
            ET.SubElement(case, "error", type="error", message=str(result.error))
            errors += 1
        elif result.verdict == "incident" and "incident" in failing:
            for incident in result.summary["incidents"]:
                failure = ET.SubElement(case, "failure", type="incident")
                failure.set("message", incident_line(incident))
                failure.text = report
                failures += 1
        elif result.verdict == "inconclusive" and "inconclusive" in failing:
            text = result.summary["examined"]["text"]
            ET.SubElement(case, "error", type="inconclusive", message=text).text = report
            errors += 1
        ET.SubElement(case, "system-out").text = f"verdict: {result.verdict}\n{report}"
    for element in (suites, suite):
        element.set("tests", str(len(results)))
        element.set("failures", str(failures))
        element.set("errors", str(errors))
    ET.indent(suites)
    with atomic_file(path) as tmp:
        ET.ElementTree(suites).write(tmp, encoding="utf-8", xml_declaration=True)


def github_annotations(results: Sequence[DriveResult]) -> list[str]:
    """GitHub Actions workflow commands: an error per incident and per failed log, a
    warning per inconclusive drive."""
    lines = []
    for result in results:
        where = _escape_property(str(result.log))
        if result.summary is None:
            lines.append(f"::error file={where},title=analysis failed::{_escape(result.error)}")
            continue
        for incident in result.summary["incidents"]:
            title = f"incident #{incident['id']}"
            lines.append(f"::error file={where},title={title}::{_escape(incident_line(incident))}")
        if result.verdict == "inconclusive":
            text = _escape(result.summary["examined"]["text"])
            lines.append(f"::warning file={where},title=inconclusive::{text}")
    return lines


def _escape(text: str | None) -> str:
    return (text or "").replace("%", "%25").replace("\r", "%0D").replace("\n", "%0A")


def _escape_property(text: str) -> str:
    return _escape(text).replace(":", "%3A").replace(",", "%2C")
