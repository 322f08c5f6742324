"""Training progress: a live bar with the losses on a terminal, one line per epoch elsewhere."""

from __future__ import annotations

import os
import sys
from types import TracebackType

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeRemainingColumn,
)


class TrainingProgress:
    """``with TrainingProgress("cfam", epochs, batches) as bar: bar.step(losses)``."""

    def __init__(self, name: str, epochs: int, batches: int, quiet: bool = False) -> None:
        self.name = name
        self.epochs = epochs
        self.batches = batches
        # A live bar only on a terminal, and never in CI (whose logs keep every redraw).
        self.live = sys.stderr.isatty() and not quiet and not os.environ.get("CI")
        self.quiet = quiet
        self.console = Console(stderr=True)
        self._progress: Progress | None = None
        self._task = TaskID(0)

    def __enter__(self) -> TrainingProgress:
        if self.live:
            self._progress = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[losses]}"),
                TimeRemainingColumn(),
                console=self.console,
            )
            self._progress.start()
            self._task = self._progress.add_task(
                f"train {self.name}", total=self.epochs * self.batches, losses=""
            )
        return self

    def step(self, losses: dict[str, float]) -> None:
        if self._progress is not None:
            text = " ".join(f"{k} {v:.4f}" for k, v in losses.items())
            self._progress.update(self._task, advance=1, losses=text)

    def epoch(self, epoch: int, summary: dict[str, float]) -> None:
        if self.live or self.quiet:
            return
        text = ", ".join(f"{k} {v:.4f}" for k, v in summary.items())
        print(f"train {self.name}: epoch {epoch}/{self.epochs}: {text}", file=sys.stderr)

    def stopped(self, epoch: int, patience: int) -> None:
        """Say that a stage ends early after ``epoch`` finished epochs."""
        if self.quiet:
            return
        text = (
            f"train {self.name}: no better held-back score in {patience} epochs; "
            f"the stage ends early after epoch {epoch}"
        )
        if self._progress is not None:
            self._progress.console.print(text, markup=False, highlight=False)
        else:
            print(text, file=sys.stderr)

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._progress is not None:
            self._progress.stop()
