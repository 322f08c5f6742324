"""The report in a real browser: headless Chromium (Debian's package), when installed."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from test_analyze import analyze

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--virtual-time-budget=10000",
]


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed")
def test_report_renders_with_every_image(tiny_monitors: dict[str, Path], tmp_path: Path) -> None:
    setup = tiny_monitors
    out = tmp_path / "report"
    code, _, stderr = analyze(setup, setup["faulty"], out, "--cfam-threshold", "0")
    assert code == 0, stderr
    page = (out / "index.html").resolve().as_uri()
    profile = ["--user-data-dir=" + str(tmp_path / "profile")]
    dom = subprocess.run(
        [CHROMIUM, *FLAGS, *profile, "--dump-dom", page],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout
    assert 'data-images="all-loaded"' in dom
    assert dom.count("<img") >= 3
    shot = tmp_path / "shot.png"
    subprocess.run(
        [CHROMIUM, *FLAGS, *profile, f"--screenshot={shot}", "--window-size=1280,2400", page],
        capture_output=True,
        timeout=120,
        check=True,
    )
    assert shot.stat().st_size > 20_000
