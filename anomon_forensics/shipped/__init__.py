"""Monitors shipped with the package for the demo, trained on simulated nominal drives by
``scripts/train_shipped_models.py`` (see its docstring for the exact recipe)."""

from pathlib import Path

FOLDER = Path(__file__).resolve().parent
CFAM = FOLDER / "cfam.pt"
SFAM = FOLDER / "sfam.pt"

#: The simulated nominal drives both shipped monitors were trained on: seeds, length (s),
#: and gusts stronger than the simulator's default (2.5 m/s), so that nominal driving shows
#: recoveries from up to ~2.3 m off the lane centre (CFAM must judge a vehicle off its lane).
TRAINING_SEEDS = (100, 101, 102, 103)
TRAINING_SECONDS = 120.0
TRAINING_GUST_M_S = 4.5

#: Extra drives for the shipped SFAM only: the simulator's default weather with dithered
#: commands (``simulate/dither.py``), so that steering varies independently of the road.
SFAM_DITHER_SEEDS = (110, 111, 112, 113)
SFAM_DITHER = 0.15

#: Separate nominal drives (``SimConfig`` defaults) the shipped monitors' thresholds and
#: trigger windows are calibrated on (``anomon-forensics calibrate``).
CALIBRATION_SEEDS = tuple(range(200, 208))
CALIBRATION_SECONDS = 120.0


def _simulated(folder: Path, name: str, seeds: tuple[int, ...], **config: float) -> list[Path]:
    """Nominal drives ``<name with the seed>.mcap``, simulated into ``folder`` where they are
    not there yet."""
    from anomon_forensics.simulate import SimConfig, simulate

    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for seed in seeds:
        path = folder / f"{name.format(seed=seed)}.mcap"
        if not path.exists():
            simulate(path, SimConfig(seed=seed, **config))  # type: ignore[arg-type]
        paths.append(path)
    return paths


def training_drives(folder: Path) -> list[Path]:
    """The drives both shipped monitors are trained on."""
    name = f"train{{seed}}_gust{TRAINING_GUST_M_S:g}"
    return _simulated(
        folder, name, TRAINING_SEEDS, seconds=TRAINING_SECONDS, gust=TRAINING_GUST_M_S
    )


def sfam_training_drives(folder: Path) -> list[Path]:
    """The drives the shipped SFAM is trained on: CFAM's, and as many dithered ones."""
    dithered = _simulated(
        folder,
        f"train{{seed}}_dither{SFAM_DITHER:g}",
        SFAM_DITHER_SEEDS,
        seconds=TRAINING_SECONDS,
        dither=SFAM_DITHER,
    )
    return training_drives(folder) + dithered


def calibration_drives(folder: Path) -> list[Path]:
    """The drives the shipped monitors' thresholds and windows are calibrated on."""
    return _simulated(folder, "calibrate{seed}", CALIBRATION_SEEDS, seconds=CALIBRATION_SECONDS)
