"""Damaged logs by the hundred: what ``inspect`` and ``analyze`` make of them.

    python bench/fuzz.py [--cases 300] [--seed 0] [--timeout 60]

Writes a small drive in each container (MCAP with ROS 2 messages, MCAP with ROS 1
messages, a ROS 1 bag) and a tiny CFAM trained on a simulated drive, then mutates the logs
(a cut at a random byte, 1, 8 or 64 flipped bits, 64 zeroed bytes) and runs
``inspect --check`` and ``analyze`` on each. Every run must end in exit 0 (a result,
warnings allowed), exit 1 (``--check`` found damage) or exit 2 with one ``error:`` line,
never a traceback or a hang, and must leave its input byte-identical. Prints the count of
each outcome and every case that broke a rule.
"""

from __future__ import annotations

import argparse
import hashlib
import random
import signal
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from types import FrameType

from typer.testing import CliRunner

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "fixtures"))

from make_fixtures import write_drive  # noqa: E402

from anomon_forensics.cli import app  # noqa: E402
from anomon_forensics.simulate import SimConfig, simulate  # noqa: E402
from anomon_forensics.train.cfam import CfamTrainOptions, train_cfam  # noqa: E402

FORMATS = {"mcap": ".mcap", "mcap-ros1": ".mcap", "ros1": ".bag"}
MUTATIONS = ("cut", "flip1", "flip8", "flip64", "zero64")


class HangError(Exception):
    pass


def _alarm(signum: int, frame: FrameType | None) -> None:
    raise HangError


def mutate(data: bytes, kind: str, rng: random.Random) -> bytes:
    if kind == "cut":
        return data[: rng.randrange(1, len(data))]
    out = bytearray(data)
    if kind.startswith("flip"):
        for _ in range(int(kind[4:])):
            out[rng.randrange(len(out))] ^= 1 << rng.randrange(8)
    else:
        start = rng.randrange(len(out))
        out[start : start + 64] = bytes(len(out[start : start + 64]))
    return bytes(out)


def outcome(args: list[str], timeout: int) -> tuple[str, str]:
    """``(class, detail)`` of one command: ok, damage-found, one-line-error or a failure."""
    runner = CliRunner()
    signal.alarm(timeout)
    try:
        result = runner.invoke(app, args)
    except HangError:
        return "HANG", " ".join(args[:2])
    finally:
        signal.alarm(0)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        return "TRACEBACK", f"{type(result.exception).__name__}: {result.exception}"[:200]
    lines = result.stderr.strip().splitlines()
    errors = [line for line in lines if line.startswith("error: ")]
    stray = [line for line in lines if not line.startswith(("error: ", "warning: "))]
    stray = [line for line in stray if not line.startswith(("damage: ", "check: "))]
    if result.exit_code == 2:
        if len(errors) == 1 and not stray:
            return "one-line error", _reason(errors[0])
        return "BAD ERROR OUTPUT", result.stderr[:200]
    if result.exit_code in (0, 1) and not errors and not stray:
        return ("ok" if result.exit_code == 0 else "damage found"), ""
    return "BAD EXIT", f"exit {result.exit_code}: {result.stderr[:200]}"


def _reason(error: str) -> str:
    """The error line without its path, and without numbers, to group alike errors."""
    text = error.split(": ", 2)[-1]
    return "".join("#" if ch.isdigit() else ch for ch in text)[:90]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=300, help="mutated logs to try")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=int, default=60, help="seconds before a run hangs")
    args = parser.parse_args()
    signal.signal(signal.SIGALRM, _alarm)
    work = Path(tempfile.mkdtemp(prefix="anomon-fuzz-"))
    nominal = work / "nominal.mcap"
    simulate(
        nominal, SimConfig(seconds=14, seed=41, width=64, height=48, disturbance=2.0, gust=5.0)
    )
    cfam = work / "cfam.pt"
    train_cfam([nominal], cfam, CfamTrainOptions(preset="small", epochs=1, quiet=True))
    originals = {
        fmt: write_drive(work / f"d-{fmt}{ext}", fmt, frames=60, steering_gain=0.3, chunk_size=4096)
        for fmt, ext in FORMATS.items()
    }
    rng = random.Random(args.seed)
    counts: Counter[str] = Counter()
    reasons: Counter[str] = Counter()
    broken: list[str] = []
    started = time.perf_counter()
    for case in range(args.cases):
        fmt = rng.choice(sorted(originals))
        kind = rng.choice(MUTATIONS)
        data = mutate(originals[fmt].read_bytes(), kind, rng)
        log = work / f"case{originals[fmt].suffix}"
        log.write_bytes(data)
        digest = hashlib.sha256(data).hexdigest()
        out = work / f"report-{case}"
        for command in (
            ["inspect", str(log), "--check"],
            ["analyze", str(log), "--out", str(out), "--cfam", str(cfam)],
        ):
            name, detail = outcome(command, args.timeout)
            counts[f"{command[0]}: {name}"] += 1
            if name == "one-line error":
                reasons[f"{command[0]}: {detail}"] += 1
            if name.isupper():
                broken.append(f"case {case} ({fmt}, {kind}): {command[0]}: {name} {detail}")
        if hashlib.sha256(log.read_bytes()).hexdigest() != digest:
            counts["INPUT CHANGED"] += 1
            broken.append(f"case {case} ({fmt}, {kind}): the input changed")
    seconds = time.perf_counter() - started
    print(f"{args.cases} mutated logs (seed {args.seed}), 2 commands each, in {seconds:.0f} s")
    for name, count in sorted(counts.items()):
        print(f"  {name}: {count}")
    print("most common one-line errors:")
    for reason, count in reasons.most_common(8):
        print(f"  {count} x {reason}")
    print(f"rule broken: {len(broken)}")
    for line in broken:
        print(f"  {line}")


if __name__ == "__main__":
    main()
