"""The ``anomon-forensics`` command line.

Thin on purpose: it parses options, calls the library and maps errors to exit codes
(0 done, 1 incident found with ``--fail-on incident``, 2 bad input or usage). Library
modules are imported inside the commands so that ``--help`` starts fast.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from . import __version__

if TYPE_CHECKING:
    from .drive import DriveOptions
    from .pipeline import Executor

app = typer.Typer(
    name="anomon-forensics",
    help="Forensic anomaly analysis of recorded drive logs (MCAP, ROS 1 bags, ROS 2 bags).",
    add_completion=True,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _choices(*values: str) -> dict[str, object]:
    """``typer.Option`` settings that show ``values`` in ``--help`` and complete them in the
    shell; the command itself checks the value, so a wrong one is one line and exit 2."""

    def complete(incomplete: str) -> list[str]:
        return [v for v in values if v.startswith(incomplete)]

    return {"metavar": "[" + "|".join(values) + "]", "autocompletion": complete}


LogPath = Annotated[
    Path, typer.Argument(help="An MCAP file, a ROS 1 .bag file or a ROS 2 bag folder.")
]


CameraTopic = Annotated[
    str | None, typer.Option("--camera-topic", help="Camera topic (default: the only image topic).")
]
SteeringTopic = Annotated[
    str | None,
    typer.Option("--steering-topic", help="Steering topic (default: the only steering topic)."),
]
SteeringField = Annotated[
    str | None,
    typer.Option(
        "--steering-field",
        help="Dotted field path into the steering message, e.g. drive.steering_angle.",
    ),
]
SpeedField = Annotated[
    str | None,
    typer.Option(
        "--speed-field",
        help="Dotted field path of the vehicle's speed in the steering message (default: by "
        "its type, e.g. drive.speed); frames where it stands still are not judged. 'none': "
        "read no speed.",
    ),
]
SpeedTopic = Annotated[
    str | None,
    typer.Option(
        "--speed-topic",
        help="A topic of its own with the vehicle's speed (odometry, a speed report; default: "
        "the steering message's); --speed-field is then the field inside it.",
    ),
]
TimeSourceOption = Annotated[
    str,
    typer.Option(
        "--time-source",
        help="header: message header stamps where non-zero; log: the recorder's log times.",
        **_choices("header", "log"),
    ),
]


#: Set by the global ``-q`` / ``-v`` options.
VERBOSITY = {"quiet": False, "verbose": False}


def _info(text: str, err: bool = False) -> None:
    """A progress or per-log line: left out under ``-q``."""
    if not VERBOSITY["quiet"]:
        _echo(text, err=err)


def _echo(text: str, err: bool = False, nl: bool = True) -> None:
    """Print ``text`` with any control character from a log's names escaped."""
    from .terminal import printable

    typer.echo(printable(text), err=err, nl=nl)


def _fail(message: str, code: int = 2) -> typer.Exit:
    _echo(f"error: {message}", err=True)
    return typer.Exit(code)


@contextmanager
def _user_errors() -> Iterator[None]:
    """Turn the library's input errors into one line on stderr and exit code 2."""
    from .errors import ForensicsError

    try:
        yield
    except ForensicsError as err:
        raise _fail(str(err), err.exit_code) from None
    except KeyboardInterrupt:
        raise _fail("interrupted", 130) from None


def _warn(lines: list[str]) -> None:
    for line in lines:
        _echo(f"warning: {line}", err=True)


def _version(value: bool) -> None:
    if value:
        _echo(f"anomon-forensics {__version__}")
        raise typer.Exit()


@app.callback()
def root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version."),
    ] = False,
    quiet: Annotated[
        bool,
        typer.Option(
            "--quiet", "-q", help="No progress and no per-log lines: only warnings and errors."
        ),
    ] = False,
    verbose: Annotated[
        bool, typer.Option("--verbose", "-v", help="Also print where the time went.")
    ] = False,
) -> None:
    """Forensic anomaly analysis of recorded drive logs."""
    VERBOSITY["quiet"], VERBOSITY["verbose"] = quiet, verbose


@app.command("inspect")
def inspect_command(
    log: LogPath,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
    align: Annotated[
        bool,
        typer.Option("--align", help="Also align camera and steering and report data quality."),
    ] = False,
    camera_topic: CameraTopic = None,
    steering_topic: SteeringTopic = None,
    steering_field: SteeringField = None,
    speed_field: SpeedField = None,
    speed_topic: SpeedTopic = None,
    time_source: TimeSourceOption = "header",
    scan: Annotated[
        bool,
        typer.Option(
            "--scan",
            help="Count by reading every message, not from the container's index.",
        ),
    ] = False,
    check: Annotated[
        bool,
        typer.Option(
            "--check",
            help="Also validate the container (MCAP: every chunk's and the data section's "
            "CRC); exit 1 when it is damaged, saying where.",
        ),
    ] = False,
) -> None:
    """List every topic with type, count, rate and time span, and the camera/steering picks.

    With --align, also pick the camera and steering streams (or take the ones given), pair
    every frame with the command in force and report the data quality.
    """
    from .inspection import alignment_summary, format_alignment, format_report, inspect_log

    with _user_errors():
        report = inspect_log(log, check=check, scan=scan)
        aligned = (
            alignment_summary(
                log,
                _drive_options(
                    camera_topic,
                    steering_topic,
                    steering_field,
                    time_source,
                    speed_field=speed_field,
                    speed_topic=speed_topic,
                ),
            )
            if align
            else None
        )
    if not check:
        _warn(report.warnings)
    if aligned is not None:
        _warn(aligned["warnings"])
    if as_json:
        info = report.as_dict()
        if aligned is not None:
            info["alignment"] = aligned
        _echo(json.dumps(info, indent=2))
    else:
        _echo(format_report(report))
        if aligned is not None:
            _echo(format_alignment(aligned))
    if report.damage is not None:
        for line in report.damage:
            _echo(f"damage: {line}", err=True)
        found = len(report.damage)
        _echo(f"check: {f'damaged: {found} problem(s)' if found else 'no damage found'}", err=True)
        if report.damage:
            raise typer.Exit(1)


@app.command("simulate")
def simulate_command(
    out: Annotated[Path, typer.Argument(help="Log to write (a folder for --format ros2).")],
    scenario: Annotated[
        str,
        typer.Option(
            "--scenario",
            help="The fault to inject (several joined by +).",
            **_choices(
                "nominal",
                "late-right",
                "early-left",
                "stale-command",
                "actuator-stuck",
                "actuator-bias",
                "low-friction",
                "frozen-camera",
                "blackout",
                "noise",
            ),
        ),
    ] = "nominal",
    seconds: Annotated[float, typer.Option("--seconds", help="Drive length.")] = 60.0,
    seed: Annotated[int, typer.Option("--seed", help="Seed of road, lighting and fault.")] = 0,
    log_format: Annotated[
        str,
        typer.Option(
            "--format",
            help="mcap (ROS 2 CDR), ros1 (.bag) or ros2 (bag folder).",
            **_choices("mcap", "ros1", "ros2"),
        ),
    ] = "mcap",
    rate: Annotated[
        float | None,
        typer.Option("--rate", help="Camera frames per second (default: the vehicle's, 20)."),
    ] = None,
    steering_rate: Annotated[
        float, typer.Option("--steering-rate", help="Steering messages per second.")
    ] = 50.0,
    raw: Annotated[
        bool, typer.Option("--raw", help="Raw sensor_msgs/Image instead of JPEG.")
    ] = False,
    environment: Annotated[
        str,
        typer.Option(
            "--environment",
            help="road (a car) or corridor (an indoor robot).",
            **_choices("road", "corridor"),
        ),
    ] = "road",
    size: Annotated[
        str | None,
        typer.Option("--size", help="Image size WIDTHxHEIGHT (default: the vehicle's, 320x240)."),
    ] = None,
    vehicle: Annotated[
        str,
        typer.Option(
            "--vehicle",
            help="Vehicle and camera variant.",
            **_choices("sedan", "van", "compact", "shuttle", "truck"),
        ),
    ] = "sedan",
    fault_seconds: Annotated[
        float, typer.Option("--fault-seconds", help="How long the fault lasts.")
    ] = 2.0,
    dither: Annotated[
        float,
        typer.Option(
            "--dither",
            help="Exploration in the controller's commands (largest offset, 0 for none); "
            "for SFAM training drives.",
        ),
    ] = 0.0,
    stop_seconds: Annotated[
        float,
        typer.Option(
            "--stop-s",
            help="Seconds the vehicle stands still in the drive's middle, as at a junction "
            "(0: it never stops).",
        ),
    ] = 0.0,
) -> None:
    """Write a synthetic drive with an injected fault, and OUT.truth.json beside it."""
    from .errors import UsageError
    from .simulate import SimConfig, simulate

    with _user_errors():
        width: int | None = None
        height: int | None = None
        if size is not None:
            try:
                width, height = (int(v) for v in size.lower().split("x"))
            except ValueError:
                raise UsageError(f"--size must look like 320x240, not {size!r}") from None
        config = SimConfig(
            scenario=scenario,
            seconds=seconds,
            seed=seed,
            environment=environment,
            camera_hz=rate,
            steering_hz=steering_rate,
            width=width,
            height=height,
            fault_duration_s=fault_seconds,
            raw=raw,
            dither=dither,
            vehicle=vehicle,
            stop_s=stop_seconds,
        )
        truth = simulate(out, config, log_format)
    frames = len(truth["frames"]["stamp_ns"])
    faults = ", ".join(
        f"{f['kind']} fault {f['start_s']:.2f}-{f['end_s']:.2f} s (should fire: "
        f"{' and '.join(f['monitors'])})"
        for f in truth["fault_intervals"]
    )
    log_name = truth["log"]
    _echo(
        f"wrote {out.parent / log_name} ({log_format}, {frames} frames, {seconds:g} s"
        f"{', ' + faults if faults else ', no fault'}) and {log_name}.truth.json"
    )


train_app = typer.Typer(
    help="Train a monitor on nominal drives.",
    no_args_is_help=True,
    context_settings={"help_option_names": ["-h", "--help"]},
)
app.add_typer(train_app, name="train")

DeviceOption = Annotated[
    str, typer.Option("--device", help="Where the networks run.", **_choices("cpu", "cuda"))
]
FalseAlarmsPerHour = Annotated[
    float,
    typer.Option(
        "--false-alarms-per-hour",
        help="Target false alarms per hour of nominal driving, for CFAM and SFAM together "
        "(each monitor takes half).",
    ),
]
LrSchedule = Annotated[
    str,
    typer.Option(
        "--lr-schedule",
        help="The learning rate over the run: constant, or cosine (falling to 0 by the last "
        "planned step of each stage).",
        **_choices("constant", "cosine"),
    ),
]
MirrorOption = Annotated[
    bool,
    typer.Option(
        "--mirror/--no-mirror",
        help="Train on half the frames mirrored left to right, their commands negated (for a "
        "camera on the vehicle's centre line whose recorded zero steers straight).",
    ),
]
Patience = Annotated[
    int,
    typer.Option(
        "--patience",
        help="Stop after this many epochs without a better held-back score (0: never).",
    ),
]
MinEpochs = Annotated[
    int,
    typer.Option("--min-epochs", help="Epochs a stage runs before it may stop early."),
]
WindowSize = Annotated[
    int,
    typer.Option(
        "--window",
        help="The k-of-n rule's window, N frames (calibration picks K; analyze --window K/N "
        "uses a rule of your own).",
    ),
]


def _check_device(device: str) -> None:
    from .errors import UsageError

    if device not in ("cpu", "cuda") and not device.startswith("cuda:"):
        raise UsageError(f"--device must be cpu or cuda, not {device!r}")
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise UsageError("--device cuda was asked for, but no CUDA device is available")


@train_app.command("cfam")
def train_cfam_command(
    logs: Annotated[list[Path], typer.Argument(help="Nominal drives to train on.")],
    out: Annotated[Path, typer.Option("--out", help="Model file to write.")],
    preset: Annotated[
        str, typer.Option("--preset", help="Network size.", **_choices("paper", "small"))
    ] = "paper",
    epochs: Annotated[int, typer.Option("--epochs", help="The best held-back epoch is kept.")] = 5,
    batch_size: Annotated[int, typer.Option("--batch-size")] = 64,
    lr: Annotated[float, typer.Option("--lr", help="Adam learning rate.")] = 1e-3,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    device: DeviceOption = "cpu",
    false_alarms_per_hour: FalseAlarmsPerHour = 1.0,
    window: WindowSize = 10,
    patience: Patience = 2,
    min_epochs: MinEpochs = 3,
    grid_size: Annotated[
        int,
        typer.Option(
            "--grid-size",
            help="Candidate commands N of the energy curve (the paper's 15; see "
            "bench/cfam_grid.py for 31 and 61).",
        ),
    ] = 15,
    steering_balance: Annotated[
        float,
        typer.Option(
            "--steering-balance",
            help="Draw frames with weight count(command's bin)^-B, so sharp bends are seen "
            "more often; 0 (the default) draws every frame once per epoch.",
        ),
    ] = 0.0,
    frames_per_epoch: Annotated[
        int,
        typer.Option("--frames-per-epoch", help="Random training frames per epoch (0: every one)."),
    ] = 0,
    mirror: MirrorOption = False,
    lr_schedule: LrSchedule = "cosine",
    camera_topic: CameraTopic = None,
    steering_topic: SteeringTopic = None,
    steering_field: SteeringField = None,
    speed_field: SpeedField = None,
    speed_topic: SpeedTopic = None,
    time_source: TimeSourceOption = "header",
) -> None:
    """Train CFAM (the controller-focused monitor) and calibrate its threshold."""
    from .train.cfam import CfamTrainOptions, train_cfam

    with _user_errors():
        _check_device(device)
        options = CfamTrainOptions(
            preset=preset,
            epochs=epochs,
            batch_size=batch_size,
            lr=lr,
            seed=seed,
            device=device,
            false_alarms_per_hour=false_alarms_per_hour,
            window=window,
            patience=patience,
            min_epochs=min_epochs,
            grid_size=grid_size,
            balance=steering_balance,
            frames_per_epoch=frames_per_epoch,
            mirror=mirror,
            lr_schedule=lr_schedule,
        )
        try:
            payload = train_cfam(
                logs,
                out,
                options,
                _drive_options(
                    camera_topic,
                    steering_topic,
                    steering_field,
                    time_source,
                    speed_field=speed_field,
                    speed_topic=speed_topic,
                ),
            )
        except ValueError as err:  # option values the model code refuses
            from .errors import UsageError

            raise UsageError(str(err)) from None
    if not _first_rank():  # under torchrun the first process reports for all
        return
    losses = payload["provenance"]["final_losses"]
    _echo(
        f"wrote {out}: CFAM trained on {payload['provenance']['training_frames']} frames, "
        f"held-back median deviation {losses.get('val_median_deviation', float('nan')):.3f} "
        "of the steering range; calibrated on the held-back frames:"
    )
    _echo_detection(payload)


def _first_rank() -> bool:
    import os

    return os.environ.get("RANK", "0") == "0"


@train_app.command("sfam")
def train_sfam_command(
    logs: Annotated[list[Path], typer.Argument(help="Nominal drives to train on.")],
    out: Annotated[Path, typer.Option("--out", help="Model file to write.")],
    preset: Annotated[
        str,
        typer.Option("--preset", help="Network size.", **_choices("paper", "fast", "small")),
    ] = "fast",
    epochs: Annotated[
        int, typer.Option("--epochs", help="Stage-1 epochs; the best held-back one is kept.")
    ] = 5,
    adversarial_epochs: Annotated[
        int, typer.Option("--adversarial-epochs", help="Stage-2 (paper) epochs.")
    ] = 0,
    batch_size: Annotated[int, typer.Option("--batch-size")] = 16,
    lr: Annotated[float, typer.Option("--lr", help="Adam learning rate.")] = 1e-3,
    stride: Annotated[
        int,
        typer.Option(
            "--stride",
            help="Train at every stride-th frame of the logs (0: a step of about --step-s).",
        ),
    ] = 0,
    step_s: Annotated[
        float,
        typer.Option(
            "--step-s",
            help="Seconds one prediction step spans with --stride 0, whatever the camera's "
            "rate (longer: steering shows more in the image).",
        ),
    ] = 0.2,
    copy_penalty: Annotated[
        float,
        typer.Option("--copy-penalty", help="Weight of the SSIM(pred, x_t) term (paper: 0.5)."),
    ] = 0.1,
    sequences_per_epoch: Annotated[
        int, typer.Option("--sequences-per-epoch", help="Random sequences per epoch (0: all).")
    ] = 3000,
    ranking: Annotated[
        float,
        typer.Option(
            "--ranking", help="Weight of the hinge ranking the recorded command first (0: off)."
        ),
    ] = 1.0,
    history_noise: Annotated[
        float,
        typer.Option(
            "--history-noise", help="Share of sequences trained with random past commands."
        ),
    ] = 1.0,
    init: Annotated[
        Path | None,
        typer.Option(
            "--init",
            help="Start from this SFAM model's weights (`shipped`: the demo's) instead of "
            "random ones.",
        ),
    ] = None,
    mirror: MirrorOption = False,
    lr_schedule: LrSchedule = "constant",
    command_gain: Annotated[
        float,
        typer.Option(
            "--command-gain",
            help="Start the top layer's weights on the command this many times PyTorch's "
            "default (1: PyTorch's; ignored with --init).",
        ),
    ] = 10.0,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    device: DeviceOption = "cpu",
    false_alarms_per_hour: FalseAlarmsPerHour = 1.0,
    window: WindowSize = 10,
    patience: Patience = 2,
    min_epochs: MinEpochs = 3,
    grid_size: Annotated[int, typer.Option("--grid-size", help="Candidate commands M.")] = 15,
    camera_topic: CameraTopic = None,
    steering_topic: SteeringTopic = None,
    steering_field: SteeringField = None,
    speed_field: SpeedField = None,
    speed_topic: SpeedTopic = None,
    time_source: TimeSourceOption = "header",
) -> None:
    """Train SFAM (the system-focused monitor) in two stages and calibrate its threshold."""
    from .errors import UsageError
    from .train.sfam import SfamTrainOptions, train_sfam

    with _user_errors():
        _check_device(device)
        options = SfamTrainOptions(
            preset=preset,
            epochs=epochs,
            adversarial_epochs=adversarial_epochs,
            batch_size=batch_size,
            lr=lr,
            stride=stride,
            step_s=step_s,
            copy_penalty=copy_penalty,
            sequences_per_epoch=sequences_per_epoch,
            ranking=ranking,
            history_noise=history_noise,
            init=str(_model_path(init, "sfam") or ""),
            mirror=mirror,
            lr_schedule=lr_schedule,
            command_gain=command_gain,
            seed=seed,
            device=device,
            false_alarms_per_hour=false_alarms_per_hour,
            window=window,
            patience=patience,
            min_epochs=min_epochs,
            grid_size=grid_size,
        )
        try:
            payload = train_sfam(
                logs,
                out,
                options,
                _drive_options(
                    camera_topic,
                    steering_topic,
                    steering_field,
                    time_source,
                    speed_field=speed_field,
                    speed_topic=speed_topic,
                ),
            )
        except ValueError as err:
            raise UsageError(str(err)) from None
    if not _first_rank():  # under torchrun the first process reports for all
        return
    quality = payload["quality"]
    _echo(
        f"wrote {out}: SFAM trained on {payload['provenance']['training_sequences']} sequences, "
        f"held-back DSSIM {quality['held_back_dssim']:.4f} vs copy-last-frame "
        f"{quality['held_back_copy_last_dssim']:.4f}, spread across candidates "
        f"{quality['held_back_dssim_spread']:.4f}; calibrated on the held-back sequences:"
    )
    _echo_detection(payload)


def _drive_options(
    camera_topic: str | None,
    steering_topic: str | None,
    steering_field: str | None,
    time_source: str,
    start: str | None = None,
    end: str | None = None,
    speed_field: str | None = None,
    speed_topic: str | None = None,
) -> DriveOptions:
    """The drive options of every command that reads logs, built once and passed whole."""
    from .drive import DriveOptions

    return DriveOptions(
        camera_topic,
        steering_topic,
        steering_field,
        time_source,
        start,
        end,
        speed_field,
        speed_topic,
    )


@train_app.command("regressor")
def train_regressor_command(
    logs: Annotated[list[Path], typer.Argument(help="Nominal drives to train on.")],
    out: Annotated[Path, typer.Option("--out", help="Model file to write.")],
    epochs: Annotated[int, typer.Option("--epochs")] = 5,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    false_alarms_per_hour: FalseAlarmsPerHour = 1.0,
    window: WindowSize = 10,
    patience: Patience = 2,
    min_epochs: MinEpochs = 3,
    camera_topic: CameraTopic = None,
    steering_topic: SteeringTopic = None,
    steering_field: SteeringField = None,
    speed_field: SpeedField = None,
    speed_topic: SpeedTopic = None,
    time_source: TimeSourceOption = "header",
) -> None:
    """Train the steering-regressor baseline (CFAM's rival) for ``evaluate``."""
    from .baselines.regressor import RegressorOptions, train_regressor

    with _user_errors():
        options = RegressorOptions(
            epochs=epochs,
            seed=seed,
            false_alarms_per_hour=false_alarms_per_hour,
            window=window,
            patience=patience,
            min_epochs=min_epochs,
        )
        payload = train_regressor(
            logs,
            out,
            options,
            _drive_options(
                camera_topic,
                steering_topic,
                steering_field,
                time_source,
                speed_field=speed_field,
                speed_topic=speed_topic,
            ),
        )
    history = payload["provenance"]["history"]
    _echo(
        f"wrote {out}: steering regressor, held-back median residual "
        f"{history[-1]['val_median_deviation']:.3f} of the steering range"
    )
    _echo_detection(payload)


@train_app.command("motion")
def train_motion_command(
    logs: Annotated[list[Path], typer.Argument(help="Nominal drives to fit on.")],
    out: Annotated[Path, typer.Option("--out", help="Model file to write.")],
    stride: Annotated[
        int, typer.Option("--stride", help="Frames between the two images compared.")
    ] = 4,
    false_alarms_per_hour: FalseAlarmsPerHour = 1.0,
    window: WindowSize = 10,
    camera_topic: CameraTopic = None,
    steering_topic: SteeringTopic = None,
    steering_field: SteeringField = None,
    speed_field: SpeedField = None,
    speed_topic: SpeedTopic = None,
    time_source: TimeSourceOption = "header",
) -> None:
    """Fit the image-motion baseline (SFAM's rival) for ``evaluate``."""
    from .baselines.motion import MotionOptions, train_motion

    with _user_errors():
        options = MotionOptions(
            stride=stride, false_alarms_per_hour=false_alarms_per_hour, window=window
        )
        payload = train_motion(
            logs,
            out,
            options,
            _drive_options(
                camera_topic,
                steering_topic,
                steering_field,
                time_source,
                speed_field=speed_field,
                speed_topic=speed_topic,
            ),
        )
    _echo(
        f"wrote {out}: image-motion baseline u = {payload['slope']:.4f} * shift + "
        f"{payload['intercept']:.4f}"
    )
    _echo_detection(payload)


@app.command("calibrate")
def calibrate_command(
    model: Annotated[Path, typer.Argument(help="A CFAM, SFAM, regressor or motion model file.")],
    logs: Annotated[
        list[Path], typer.Argument(help="Nominal drives the model was not trained on.")
    ],
    out: Annotated[Path, typer.Option("--out", help="Model file to write (may be MODEL itself).")],
    false_alarms_per_hour: FalseAlarmsPerHour = 1.0,
    window: WindowSize = 10,
    device: DeviceOption = "cpu",
    camera_topic: CameraTopic = None,
    steering_topic: SteeringTopic = None,
    steering_field: SteeringField = None,
    speed_field: SpeedField = None,
    speed_topic: SpeedTopic = None,
    time_source: TimeSourceOption = "header",
) -> None:
    """Set a monitor's threshold and k-of-n window again on separate nominal drives."""
    from .calibration import recalibrate

    with _user_errors():
        _check_device(device)
        record = recalibrate(
            model,
            logs,
            out,
            false_alarms_per_hour=false_alarms_per_hour,
            window=window,
            device=device,
            drive=_drive_options(
                camera_topic,
                steering_topic,
                steering_field,
                time_source,
                speed_field=speed_field,
                speed_topic=speed_topic,
            ),
            echo=lambda line: _echo(line, err=True),
        )
    minutes = record["calibration"]["minutes"]
    _echo(
        f"wrote {out}: {record['kind'].upper()} calibrated for {false_alarms_per_hour:g} false "
        f"alarm(s) per hour on {minutes:.1f} min of nominal driving"
    )
    _echo_detection(record)


def _echo_detection(record: dict[str, object]) -> None:
    """Each channel's trigger and false-alarm estimate, and plainly where the data cannot
    support the target."""
    from .calibration import describe
    from .detection.calibrate import stored_estimate

    for line in describe(record):  # type: ignore[arg-type]
        _echo(f"  {line}")
    for channel in ("deviation", "sensor"):
        estimate = stored_estimate(record, channel)  # type: ignore[arg-type]
        if estimate is not None and not estimate.supported:
            _echo(f"warning: {channel}: {estimate.note}", err=True)


def _parse_window(window: str | None) -> tuple[int, int] | None:
    from .errors import UsageError

    if window is None:
        return None
    try:
        k, n = (int(v) for v in window.split("/"))
    except ValueError:
        raise UsageError(f"--window must look like K/N (e.g. 3/10), not {window!r}") from None
    if not 1 <= k <= n:
        raise UsageError(f"--window {window}: need 1 <= K <= N")
    return k, n


def _model_path(value: Path | None, kind: str) -> Path | None:
    """A model file named on the command line; ``shipped`` names the monitor the package
    ships for the demo (trained on the simulator's default vehicle)."""
    if value is None or str(value) != "shipped" or value.exists():
        return value
    from .shipped import CFAM, SFAM

    return {"cfam": CFAM, "sfam": SFAM}[kind]


def _fail_on_verdicts(values: list[str]) -> set[str]:
    from .errors import UsageError

    verdicts = {v.strip() for value in values for v in value.split(",") if v.strip()}
    unknown = verdicts - {"incident", "inconclusive"}
    if unknown:
        raise UsageError(
            f"--fail-on takes incident and/or inconclusive, not {', '.join(sorted(unknown))}"
        )
    return verdicts


@app.command("analyze")
def analyze_command(
    logs: Annotated[list[Path], typer.Argument(help="Drives to analyse (one report each).")],
    out: Annotated[Path, typer.Option("--out", help="Report folder to write.")],
    cfam_model: Annotated[
        Path | None,
        typer.Option("--cfam", help="CFAM model file (controller monitor); 'shipped': the demo's."),
    ] = None,
    sfam_model: Annotated[
        Path | None,
        typer.Option("--sfam", help="SFAM model file (system monitor); 'shipped': the demo's."),
    ] = None,
    fail_on: Annotated[
        list[str] | None,
        typer.Option(
            "--fail-on",
            **_choices("incident", "inconclusive", "incident,inconclusive"),
            help="Exit 1 on this verdict: incident, inconclusive (too little examined), or "
            "both (repeat the option or give incident,inconclusive).",
        ),
    ] = None,
    device: DeviceOption = "cpu",
    as_json: Annotated[
        bool, typer.Option("--json", help="Print a list of the summaries as JSON.")
    ] = False,
    cfam_threshold: Annotated[
        float | None,
        typer.Option(
            "--cfam-threshold",
            help=(
                "Override the CFAM threshold (for a model calibrated on a command scale, a "
                "share of nominal commands, 0-1)."
            ),
        ),
    ] = None,
    sfam_threshold: Annotated[
        float | None, typer.Option("--sfam-threshold", help="Override the SFAM threshold.")
    ] = None,
    sensor_threshold: Annotated[
        float | None,
        typer.Option("--sensor-threshold", help="Override the sensor channel's threshold (z)."),
    ] = None,
    window: Annotated[
        str | None,
        typer.Option(
            "--window",
            help="The k-of-n rule's window: alarm on K of N frames over the threshold (K/N).",
        ),
    ] = None,
    trigger: Annotated[
        str | None,
        typer.Option(
            "--trigger",
            help="The trigger rule (default: each model's own, cusum).",
            **_choices("cusum", "k-of-n"),
        ),
    ] = None,
    camera_topic: CameraTopic = None,
    steering_topic: SteeringTopic = None,
    steering_field: SteeringField = None,
    speed_field: SpeedField = None,
    speed_topic: SpeedTopic = None,
    time_source: TimeSourceOption = "header",
    start: Annotated[
        str | None,
        typer.Option(
            "--start",
            help="Analyse from here: seconds from the first frame, log-time nanoseconds, or "
            "UTC ISO 8601 (2023-11-14T22:13:20Z).",
        ),
    ] = None,
    end: Annotated[
        str | None, typer.Option("--end", help="Analyse up to here (as --start).")
    ] = None,
    junit: Annotated[
        Path | None,
        typer.Option("--junit", help="Write a JUnit XML file: a test case per log."),
    ] = None,
    results_mcap: Annotated[
        Path | None,
        typer.Option(
            "--mcap",
            help="Also write the results MCAP (scores and incidents on the log's own times, "
            "for Foxglove) here; every report holds one as results.mcap.",
        ),
    ] = None,
    keep_going: Annotated[
        bool,
        typer.Option(
            "--keep-going",
            help="Record a log that cannot be analysed and go on with the others (exit 2 at "
            "the end).",
        ),
    ] = False,
    executor: Annotated[
        str,
        typer.Option(
            "--executor",
            help="Where the logs are analysed: local (one after the other here) or ray (one "
            "Ray task per log, on --ray-address or a Ray started on this machine).",
            **_choices("local", "ray"),
        ),
    ] = "local",
    ray_address: Annotated[
        str | None,
        typer.Option(
            "--ray-address", help="A running Ray cluster (host:6379, ray://host:10001, auto)."
        ),
    ] = None,
    ray_cpus: Annotated[
        float, typer.Option("--ray-cpus", help="CPUs each Ray task reserves.")
    ] = 1.0,
    ray_gpus: Annotated[
        float, typer.Option("--ray-gpus", help="GPUs each Ray task reserves (with --device cuda).")
    ] = 0.0,
    ray_retries: Annotated[
        int,
        typer.Option("--ray-retries", help="Times a task lost with its worker is tried again."),
    ] = 3,
    slice_seconds: Annotated[
        float | None,
        typer.Option(
            "--slice-seconds",
            help="With --executor ray: score a log longer than this in time slices of about "
            "this many seconds, one Ray task each, joined into the same result as one pass.",
        ),
    ] = None,
) -> None:
    """Score every frame with the monitors, find incidents and write the report."""
    import os

    from .ci_outputs import check_junit_target, github_annotations, write_junit
    from .errors import UsageError
    from .folders import output_errors
    from .pipeline import analyze_logs

    with _user_errors():
        failing = _fail_on_verdicts(fail_on or [])
        _check_device(device)
        if junit is not None:
            check_junit_target(junit)
        runner = _executor(executor, ray_address, ray_cpus, ray_gpus, ray_retries)
        if slice_seconds is not None and runner is None:
            raise UsageError("--slice-seconds needs --executor ray")
        results = analyze_logs(
            logs,
            out,
            _model_path(cfam_model, "cfam"),
            _model_path(sfam_model, "sfam"),
            device=device,
            window=_parse_window(window),
            cfam_threshold=cfam_threshold,
            sfam_threshold=sfam_threshold,
            sensor_threshold=sensor_threshold,
            trigger=trigger,
            drive=_drive_options(
                camera_topic,
                steering_topic,
                steering_field,
                time_source,
                start,
                end,
                speed_field,
                speed_topic,
            ),
            command=" ".join(["anomon-forensics", *sys.argv[1:]]),
            echo=lambda line: _info(line, err=as_json),
            warn=lambda line: _echo(line, err=True),
            keep_going=keep_going,
            results_mcap=results_mcap,
            verbose=VERBOSITY["verbose"],
            live=False if VERBOSITY["quiet"] else None,
            executor=runner,
            slice_s=slice_seconds,
        )
        if junit is not None:
            with output_errors(junit):
                write_junit(junit, results, failing)
    if os.environ.get("GITHUB_ACTIONS") == "true":
        for line in github_annotations(results):
            _echo(line, err=True)
    if as_json:  # one shape however many logs: a list of summaries
        _echo(json.dumps([result.as_record() for result in results], indent=2))
    if any(result.verdict == "error" for result in results):
        raise typer.Exit(2)
    if any(result.verdict in failing for result in results):
        raise typer.Exit(1)


def _executor(
    name: str, address: str | None, cpus: float, gpus: float, retries: int
) -> Executor | None:
    """The executor ``--executor`` names (None: this process, one log after the other)."""
    from .errors import UsageError

    if name not in ("local", "ray"):
        raise UsageError(f"--executor must be local or ray, not {name!r}")
    if name == "local":
        if address is not None:
            raise UsageError("--ray-address needs --executor ray")
        return None
    from .fleet.ray_executor import RayOptions, ray_executor

    return ray_executor(RayOptions(address, cpus, gpus, retries))


@app.command("evaluate")
def evaluate_command(
    drives: Annotated[
        list[Path], typer.Argument(help="Simulated drives, each with its .truth.json beside it.")
    ],
    out: Annotated[Path, typer.Option("--out", help="Folder for the tables and ROC plots.")],
    cfam_model: Annotated[
        Path | None, typer.Option("--cfam", help="CFAM model file; 'shipped': the demo's.")
    ] = None,
    sfam_model: Annotated[
        Path | None, typer.Option("--sfam", help="SFAM model file; 'shipped': the demo's.")
    ] = None,
    regressor_model: Annotated[
        Path | None,
        typer.Option("--regressor", help="Steering-regressor baseline (train regressor)."),
    ] = None,
    motion_model: Annotated[
        Path | None, typer.Option("--motion", help="Image-motion baseline (train motion).")
    ] = None,
    device: DeviceOption = "cpu",
    camera_topic: CameraTopic = None,
    steering_topic: SteeringTopic = None,
    steering_field: SteeringField = None,
    speed_field: SpeedField = None,
    speed_topic: SpeedTopic = None,
    time_source: TimeSourceOption = "header",
) -> None:
    """Measure detection against the simulator's truth: frame AUROC, event recall, latency
    and false alarms per hour, per monitor and scenario, next to the baselines."""
    from .analysis import AnalyzeOptions
    from .evaluation import evaluate_drives, write_evaluation
    from .folders import check_output_folder
    from .monitors import Baseline, load_monitor, require_a_monitor

    with _user_errors():
        _check_device(device)
        require_a_monitor(cfam_model, sfam_model)
        check_output_folder(out, drives)
        cfam_model, sfam_model = _model_path(cfam_model, "cfam"), _model_path(sfam_model, "sfam")
        cfam = load_monitor(cfam_model, "cfam", device) if cfam_model else None
        sfam = load_monitor(sfam_model, "sfam", device) if sfam_model else None
        baselines: list[Baseline] = [
            load_monitor(path, kind)
            for kind, path in (("regressor", regressor_model), ("motion", motion_model))
            if path is not None
        ]
        options = AnalyzeOptions(
            _drive_options(
                camera_topic,
                steering_topic,
                steering_field,
                time_source,
                speed_field=speed_field,
                speed_topic=speed_topic,
            ),
        )
        evaluation = evaluate_drives(
            drives, cfam, sfam, baselines, options, echo=lambda line: _echo(line, err=True)
        )
        _warn(
            [
                f"{path}: no .truth.json or labels file beside it; skipped"
                for path in evaluation.skipped
            ]
        )
        table = write_evaluation(evaluation, out, " ".join(["anomon-forensics", *sys.argv[1:]]))
    _echo(table, nl=False)
    _echo(f"tables and ROC plots in {out}", err=True)


@app.command("demo")
def demo_command(
    out: Annotated[Path, typer.Option("--out", help="Folder for drives and report.")] = Path(
        "demo"
    ),
    train: Annotated[
        bool, typer.Option("--train", help="Train small monitors instead of the shipped ones.")
    ] = False,
    device: DeviceOption = "cpu",
) -> None:
    """Simulate a drive with a controller fault and a system fault (plus a nominal one),
    analyse them with the monitors and write the report."""
    from .demo import run_demo

    with _user_errors():
        _check_device(device)
        run_demo(out, train=train, device=device, echo=_echo)


def stop_cleanly_on_sigterm() -> None:
    """Handle SIGTERM (a CI job cancelled, a container stopped) like Ctrl-C: the same
    clean-up runs, staging folders and partial files are removed, and the exit is 130."""
    import signal

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)


def main() -> None:
    """Console entry point: usage errors also become one line on stderr and exit code 2."""
    from .allocator import keep_freed_memory

    keep_freed_memory()
    stop_cleanly_on_sigterm()
    try:
        code = app(standalone_mode=False)
    except typer.Abort:
        _echo("error: aborted", err=True)
        sys.exit(130)
    except Exception as err:
        # Usage errors of the (possibly vendored) click layer carry these two attributes.
        if hasattr(err, "format_message") and hasattr(err, "exit_code"):
            _echo(f"error: {err.format_message()}", err=True)
            sys.exit(2)
        raise
    sys.exit(code if isinstance(code, int) else 0)
