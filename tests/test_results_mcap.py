"""results.mcap: the scores and incidents as an MCAP that lines up with its source log."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from mcap.reader import make_reader
from typer.testing import CliRunner

from anomon_forensics.cli import app
from anomon_forensics.ingest import open_log

runner = CliRunner()


def test_results_open_with_the_mcap_reader_on_the_logs_own_times(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    log = tiny_monitors["faulty"]
    out = tmp_path / "r"
    elsewhere = tmp_path / "scores.mcap"
    result = runner.invoke(
        app,
        [
            "analyze",
            str(log),
            "--out",
            str(out),
            "--cfam",
            str(tiny_monitors["cfam"]),
            "--sfam",
            str(tiny_monitors["sfam"]),
            "--cfam-threshold",
            "0.05",
            "--mcap",
            str(elsewhere),
        ],
    )
    assert result.exit_code == 0, result.stderr
    assert elsewhere.read_bytes() == (out / "results.mcap").read_bytes()
    with open_log(log) as reader:
        times = [m.log_time_ns for m in reader.messages()]
    first, last = min(times), max(times)
    summary = json.loads((out / "summary.json").read_text())
    frames = pd.read_csv(out / "frames.csv")
    by_topic: dict[str, list[dict[str, object]]] = {}
    with (out / "results.mcap").open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().library == "anomon-forensics results"
        for schema, channel, message in reader.iter_messages():
            assert first <= message.log_time <= last
            assert schema is not None
            assert schema.encoding == "jsonschema"
            by_topic.setdefault(channel.topic, []).append(json.loads(message.data))
    assert set(by_topic) == {"/anomon/cfam", "/anomon/sfam", "/anomon/sensor", "/anomon/incidents"}
    cfam = by_topic["/anomon/cfam"]
    assert len(cfam) == len(frames)
    deviation = np.array([np.nan if m["deviation"] is None else m["deviation"] for m in cfam])
    np.testing.assert_allclose(deviation, frames["cfam_deviation"], rtol=1e-5, atol=1e-6)
    assert [m["trigger"] for m in cfam] == list(frames["cfam_trigger"].astype(bool))
    assert all(isinstance(m["recorded_command"], float) for m in cfam)
    logs = by_topic["/anomon/incidents"]
    assert len(logs) == 2 * len(summary["incidents"]) > 0
    assert {m["level"] for m in logs} == {2, 4}
    assert "incident #1 starts" in str(logs[0]["message"])


def test_an_mcap_path_holding_another_file_is_refused(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    precious = tmp_path / "drive.mcap"
    precious.write_bytes(tiny_monitors["nominal"].read_bytes())
    result = runner.invoke(
        app,
        [
            "analyze",
            str(tiny_monitors["nominal"]),
            "--out",
            str(tmp_path / "r"),
            "--cfam",
            str(tiny_monitors["cfam"]),
            "--mcap",
            str(precious),
        ],
    )
    assert result.exit_code == 2
    assert "was not written by this tool" in result.stderr
    assert precious.read_bytes() == tiny_monitors["nominal"].read_bytes()
