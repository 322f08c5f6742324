from __future__ import annotations

import pickle
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import WINDY

from anomon_forensics.errors import UsageError
from anomon_forensics.models.cfam import CfamConfig, Discriminator, Generator, ImageTower
from anomon_forensics.models.checkpoint import ModelFileError, load_model, save_model
from anomon_forensics.scoring.energy import (
    CfamMonitor,
    EnergyScorer,
    naive_energy_curves,
    score_curves,
)
from anomon_forensics.simulate import SimConfig, simulate
from anomon_forensics.train.cfam import (
    CfamTrainer,
    CfamTrainOptions,
    naive_train_step,
    train_cfam,
)
from anomon_forensics.train.data import load_frames


def randomised(model: torch.nn.Module, seed: int, scale: float = 0.1) -> torch.nn.Module:
    """Random weights and batch-norm statistics, so eval mode is not an identity."""
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for tensor in [*model.parameters(), *model.buffers()]:
            if tensor.dtype.is_floating_point:
                tensor.copy_(torch.randn(tensor.shape, generator=generator) * scale)
        for module in model.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.running_var.abs_().add_(0.5)
    return model


def test_paper_architecture_shapes() -> None:
    config = CfamConfig()
    tower = ImageTower(config)
    convs = [m for m in tower.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [8, 16, 32, 64, 128, 256]
    assert all(c.kernel_size == (4, 4) and c.stride == (2, 2) for c in convs)
    assert isinstance(tower.layers[0], torch.nn.BatchNorm2d)
    assert isinstance(tower.layers[-1], torch.nn.Tanh)
    assert tower(torch.rand(2, 3, 128, 128)).shape == (2, 1024)
    disc, gen = Discriminator(config).eval(), Generator(config).eval()
    x = torch.rand(3, 3, 128, 128)
    assert disc(torch.zeros(3), x).shape == (3,)
    assert (disc(torch.zeros(3), x) >= 0).all()
    sample = gen(gen.sample_noise(3), x)
    assert sample.shape == (3,)
    assert sample.abs().max() <= 1


@pytest.mark.parametrize("n", [2, 15, 101, 1001])
def test_fast_energy_curves_equal_the_naive_path(n: int) -> None:
    config = CfamConfig.small()
    model = randomised(Discriminator(config), seed=n).eval()
    images = torch.rand(5, 3, config.image_size, config.image_size)
    grid = torch.linspace(-1, 1, n)
    fast = EnergyScorer(model, grid, chunk=64).curves(images)
    naive = naive_energy_curves(model, images, grid)
    assert fast.shape == (5, n)
    assert naive.std() > 1e-3  # the curves are not flat
    torch.testing.assert_close(fast, naive, atol=1e-5, rtol=0)


def test_fast_path_is_algebraically_exact_in_float64() -> None:
    config = CfamConfig.small()
    model = randomised(Discriminator(config), seed=9, scale=0.5).double().eval()
    images = torch.rand(4, 3, config.image_size, config.image_size, dtype=torch.float64)
    grid = torch.linspace(-1, 1, 33, dtype=torch.float64)
    fast = EnergyScorer(model, grid).curves(images)
    torch.testing.assert_close(fast, naive_energy_curves(model, images, grid), atol=1e-10, rtol=0)


def test_fast_path_on_the_paper_network() -> None:
    model = randomised(Discriminator(CfamConfig()), seed=3).eval()
    images = torch.rand(2, 3, 128, 128)
    grid = torch.linspace(-1, 1, 15)
    torch.testing.assert_close(
        EnergyScorer(model, grid).curves(images),
        naive_energy_curves(model, images, grid),
        atol=1e-5,
        rtol=0,
    )


def test_score_curves_takes_the_refined_minimum() -> None:
    grid = np.linspace(-1.0, 1.0, 15)
    parabola = (grid - 0.33) ** 2  # minimum between grid points
    curves = np.stack([parabola, (grid + 1.5) ** 2, np.abs(grid)])
    scores = score_curves(curves, grid, np.array([0.0, 0.5, 0.2]))
    assert scores.best[0] == pytest.approx(0.33, abs=1e-9)  # exact for a parabola
    assert scores.best[1] == -1.0  # at the end of the grid: the end point
    assert scores.best[2] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(scores.deviation, [0.33, 1.5, 0.2], atol=1e-9)


@pytest.fixture(scope="module")
def nominal_drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cfam") / "nominal.mcap"
    simulate(path, SimConfig(seconds=16, width=64, height=48, seed=21, **WINDY))
    return path


@pytest.mark.slow
def test_a_short_training_learns_the_steering(nominal_drive: Path) -> None:
    frames = load_frames([nominal_drive], (32, 32))
    trainer = CfamTrainer(frames, CfamTrainOptions(preset="small", batch_size=32, quiet=True))
    before = trainer.validate()["val_median_deviation"]
    rng = np.random.default_rng(0)
    for _ in range(200):
        trainer.train_step(*trainer._batch(rng.choice(trainer.train_index, 32), train=True))
    after = trainer.validate()["val_median_deviation"]
    assert after < 0.7 * before  # the energy minimum moved toward the recorded commands


@pytest.mark.slow
def test_train_writes_a_loadable_calibrated_model(nominal_drive: Path, tmp_path: Path) -> None:
    out = tmp_path / "cfam.pt"
    options = CfamTrainOptions(preset="small", epochs=2, batch_size=32, quiet=True)
    payload = train_cfam([nominal_drive], out, options)
    assert not (tmp_path / "cfam.pt.resume.pt").exists()
    record = load_model(out, "cfam")
    assert record["threshold"] == payload["threshold"] > 0
    assert 2 <= record["window"]["k"] <= record["window"]["n"] == 10
    assert record["provenance"]["logs"][0]["sha256"]
    assert record["steering"]["grid_size"] == options.grid_size == 15
    monitor = CfamMonitor.load(out)
    energy, scores = monitor.score(np.zeros((3, 32, 32, 3), np.uint8), np.zeros(3))
    assert energy.shape == (3, 15)
    assert scores.deviation.shape == (3,)
    monitor.set_grid(101)
    assert monitor.score(np.zeros((1, 32, 32, 3), np.uint8), np.zeros(1))[0].shape == (1, 101)


def test_training_resumes_from_its_checkpoint(nominal_drive: Path, tmp_path: Path) -> None:
    out = tmp_path / "cfam.pt"
    one = CfamTrainOptions(preset="small", epochs=1, batch_size=32, quiet=True)
    frames = load_frames([nominal_drive], (32, 32))
    trainer = CfamTrainer(frames, one)
    from anomon_forensics.train.progress import TrainingProgress

    with TrainingProgress("cfam", 1, 1, quiet=True) as bar:
        trainer.run_epoch(bar)
    from dataclasses import asdict, replace

    two = replace(one, epochs=2)
    fingerprint = {"logs": [log["sha256"] for log in frames.logs], "options": asdict(two)}
    torch.save({**trainer.state(), "fingerprint": fingerprint}, tmp_path / "cfam.pt.resume.pt")
    payload = train_cfam([nominal_drive], out, two)
    assert payload["provenance"]["epochs"] == 2
    assert len(payload["provenance"]["history"]) == 2
    assert payload["provenance"]["history"][0] == trainer.history[0]


def test_an_epoch_of_fewer_frames_draws_that_many_distinct_ones(
    nominal_drive: Path, tmp_path: Path
) -> None:
    frames = load_frames([nominal_drive], (32, 32))
    options = CfamTrainOptions(preset="small", batch_size=32, frames_per_epoch=96, quiet=True)
    trainer = CfamTrainer(frames, options)
    assert trainer.train_index.size > 2 * 96
    assert trainer.batches_per_epoch() == 3
    drawn: list[np.ndarray] = []
    batch = trainer._batch

    def recording(index: np.ndarray, train: bool = False) -> tuple[torch.Tensor, ...]:
        if train:
            drawn.append(index)
        return batch(index, train=train)

    trainer._batch = recording  # type: ignore[method-assign]
    from anomon_forensics.train.progress import TrainingProgress

    with TrainingProgress("cfam", 1, 1, quiet=True) as bar:
        trainer.run_epoch(bar)
    assert [len(index) for index in drawn] == [32, 32, 32]
    assert np.unique(np.concatenate(drawn)).size == 96
    assert np.isin(np.concatenate(drawn), trainer.train_index).all()
    whole = CfamTrainer(frames, replace(options, frames_per_epoch=0))
    assert whole.batches_per_epoch() == int(np.ceil(trainer.train_index.size / 32))
    with pytest.raises(UsageError, match="--frames-per-epoch"):
        train_cfam([nominal_drive], tmp_path / "c.pt", replace(options, frames_per_epoch=-1))


def test_a_mirrored_training_spans_both_signs_and_mirrors_only_training_batches(
    nominal_drive: Path,
) -> None:
    frames = load_frames([nominal_drive], (32, 32))
    options = CfamTrainOptions(preset="small", batch_size=32, mirror=True, quiet=True)
    trainer = CfamTrainer(frames, options)
    largest = np.abs(frames.steering[~frames.held_back]).max()
    assert (trainer.scale.low, trainer.scale.high) == (-largest, largest)
    plain = CfamTrainer(frames, replace(options, mirror=False, augment=False))
    trainer.options = replace(options, augment=False)
    index = trainer.train_index[:64]
    _, x_plain = plain._batch(index, train=True)
    u, x = trainer._batch(index, train=True)
    recorded = frames.steering[index]
    back = (trainer.scale.low + (u.double() + 1) / 2 * trainer.scale.span).numpy()
    turned = np.array([not torch.equal(a, b) for a, b in zip(x, x_plain, strict=True)])
    assert 0 < turned.sum() < 64
    assert torch.equal(x[turned], x_plain[turned].flip(-1))
    np.testing.assert_allclose(back[turned], -recorded[turned], atol=1e-6)
    np.testing.assert_allclose(back[~turned], recorded[~turned], atol=1e-6)
    _, x_held = trainer._batch(trainer.val_index[:64], train=False)
    assert torch.equal(x_held, plain._batch(trainer.val_index[:64], train=False)[1])


def rates_of_every_step(trainer: CfamTrainer, epochs: int) -> list[float]:
    """The learning rate each training step of ``epochs`` epochs ran at (D's and G's)."""
    from anomon_forensics.train.progress import TrainingProgress

    seen: list[float] = []
    step = trainer.train_step

    def recording(u: torch.Tensor, x: torch.Tensor) -> dict[str, float]:
        seen.append(trainer.opt_d.param_groups[0]["lr"])
        assert trainer.opt_g.param_groups[0]["lr"] == seen[-1]
        return step(u, x)

    trainer.train_step = recording  # type: ignore[method-assign]
    with TrainingProgress("cfam", epochs, trainer.batches_per_epoch(), quiet=True) as bar:
        for _ in range(epochs):
            trainer.run_epoch(bar)
    return seen


def test_a_cosine_schedule_sets_each_steps_rate_and_a_constant_one_keeps_it(
    nominal_drive: Path, tmp_path: Path
) -> None:
    frames = load_frames([nominal_drive], (32, 32))
    options = CfamTrainOptions(
        preset="small", batch_size=32, epochs=2, frames_per_epoch=96, quiet=True
    )
    assert options.lr_schedule == "cosine"  # the default
    constant = rates_of_every_step(CfamTrainer(frames, replace(options, lr_schedule="constant")), 2)
    assert constant == [1e-3] * 6
    cosine = rates_of_every_step(CfamTrainer(frames, options), 2)
    want = [1e-3 * 0.5 * (1 + np.cos(np.pi * s / 6)) for s in range(6)]
    np.testing.assert_allclose(cosine, want)
    with pytest.raises(UsageError, match="--lr-schedule"):
        train_cfam([nominal_drive], tmp_path / "c.pt", replace(options, lr_schedule="linear"))


class Sneaky:
    def __reduce__(self) -> tuple[object, ...]:
        return (print, ("unpickled!",))


def test_a_model_file_with_objects_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "evil.pt"
    torch.save({"format": "anomon-forensics-model", "payload": Sneaky()}, path)
    with pytest.raises(ModelFileError, match="other than tensors and plain values"):
        load_model(path, "cfam")


def test_model_files_of_another_kind_or_format_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "m.pt"
    save_model(path, "sfam", {"x": torch.zeros(1)})
    with pytest.raises(ModelFileError, match="a sfam model, not a cfam model"):
        load_model(path, "cfam")
    (tmp_path / "junk.pt").write_bytes(pickle.dumps([1, 2]))
    with pytest.raises(ModelFileError):
        load_model(tmp_path / "junk.pt", "cfam")
    with pytest.raises(TypeError, match="not a tensor or plain value"):
        save_model(path, "cfam", {"bad": object()})


def test_the_shared_tower_step_equals_the_naive_step(nominal_drive: Path) -> None:
    frames = load_frames([nominal_drive], (32, 32))
    options = CfamTrainOptions(preset="small", batch_size=16, quiet=True)
    fast, naive = CfamTrainer(frames, options), CfamTrainer(frames, options)
    rng = np.random.default_rng(0)
    for _ in range(4):
        index = rng.choice(fast.train_index, 16)
        u, x = fast._batch(index, train=False)
        assert fast.train_step(u, x) == pytest.approx(naive_train_step(naive, u, x), rel=1e-5)
    for model in ("discriminator", "generator"):
        mine = getattr(fast, model).state_dict()
        for name, expected in getattr(naive, model).state_dict().items():
            assert torch.allclose(mine[name], expected, rtol=1e-4, atol=1e-6), f"{model} {name}"
    assert all(p.requires_grad for p in fast.discriminator.parameters())


def test_training_batches_are_plain_and_train_as_the_channels_last_view(
    nominal_drive: Path,
) -> None:
    frames = load_frames([nominal_drive], (32, 32))
    options = CfamTrainOptions(preset="small", batch_size=16, augment=False, quiet=True)
    plain, viewed = CfamTrainer(frames, options), CfamTrainer(frames, options)
    index = plain.train_index[:16]
    u, x = plain._batch(index, train=True)
    _, held_back = plain._batch(index, train=False)
    assert x.is_contiguous()
    # Held-back curves are scored on the decoded view, as analyze scores a log.
    assert held_back.is_contiguous(memory_format=torch.channels_last)
    assert not held_back.is_contiguous()
    assert torch.equal(x, held_back)
    rng = np.random.default_rng(1)
    for _ in range(3):
        u, x = plain._batch(rng.choice(plain.train_index, 16), train=True)
        as_view = x.contiguous(memory_format=torch.channels_last)
        assert plain.train_step(u, x) == pytest.approx(viewed.train_step(u, as_view), rel=1e-4)
    for model in ("discriminator", "generator"):
        mine = getattr(plain, model).state_dict()
        for name, expected in getattr(viewed, model).state_dict().items():
            assert torch.allclose(mine[name], expected, rtol=1e-3, atol=1e-5), f"{model} {name}"


def test_the_discriminator_scores_several_commands_per_image() -> None:
    config = CfamConfig.small()
    model = randomised(Discriminator(config), seed=5).eval()
    x = torch.rand(3, 3, 32, 32)
    commands = torch.linspace(-1, 1, 12).reshape(4, 3)
    together = model(commands, x)
    assert together.shape == (4, 3)
    one_by_one = torch.stack([model(row, x) for row in commands])
    assert torch.allclose(together, one_by_one, atol=1e-6)
