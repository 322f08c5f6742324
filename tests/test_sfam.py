from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from conftest import WINDY
from pytorch_msssim import ssim as reference_ssim

from anomon_forensics.drive import open_drive
from anomon_forensics.errors import UsageError
from anomon_forensics.models.checkpoint import ModelFileError, load_model, save_model
from anomon_forensics.models.sfam import PredNet, SfamConfig, hard_sigmoid
from anomon_forensics.models.sfam_critic import FrameCritic
from anomon_forensics.scoring.dssim import (
    DssimScorer,
    SfamMonitor,
    naive_dssim_curves,
    naive_predictions,
)
from anomon_forensics.scoring.ssim import dssim, ssim
from anomon_forensics.shipped import CFAM as SHIPPED_CFAM
from anomon_forensics.shipped import SFAM as SHIPPED_SFAM
from anomon_forensics.simulate import SimConfig, simulate
from anomon_forensics.train.data import load_frames
from anomon_forensics.train.sfam import (
    SfamTrainer,
    SfamTrainOptions,
    sequence_ends,
    step_frames,
    train_sfam,
)

#: The keys save_model adds to every model file.
HEADER = ("format", "version", "kind")


def test_paper_prednet_layout() -> None:
    config = SfamConfig()
    model = PredNet(config)
    assert config.channels == (3, 32, 48, 64)
    assert [conv.out_channels for conv in model.lstm] == [12, 128, 192, 256]
    # inputs: [E_l (2 A_l), up(R_{l+1}) or the command (1), R_l]
    assert [conv.in_channels for conv in model.lstm] == [
        6 + 32 + 3,
        64 + 48 + 32,
        96 + 64 + 48,
        128 + 1 + 64,
    ]
    assert all(conv.kernel_size == (3, 3) for conv in model.lstm)
    prediction, errors = model(torch.rand(1, 4, 3, 120, 160), torch.zeros(1, 5))
    assert prediction.shape == (1, 3, 120, 160)
    assert prediction.min() >= 0
    assert prediction.max() <= 1
    assert [e.shape[1:] for e in errors[0]] == [
        (6, 120, 160),
        (64, 60, 80),
        (96, 30, 40),
        (128, 15, 20),
    ]


def test_hard_sigmoid() -> None:
    x = torch.tensor([-10.0, -2.5, 0.0, 2.5, 10.0])
    assert hard_sigmoid(x).tolist() == [0.0, 0.0, 0.5, 1.0, 1.0]


@pytest.mark.parametrize("shape", [(2, 3, 16, 24), (3, 3, 48, 64)])
def test_ssim_matches_pytorch_msssim(shape: tuple[int, ...]) -> None:
    generator = torch.Generator().manual_seed(0)
    x = torch.rand(shape, generator=generator)
    y = (x + 0.2 * torch.randn(shape, generator=generator)).clamp(0, 1)
    want = reference_ssim(x, y, data_range=1.0, win_size=5, win_sigma=1.5, size_average=False)
    torch.testing.assert_close(ssim(x, y), want, atol=1e-6, rtol=0)
    torch.testing.assert_close(dssim(x, x), torch.zeros(shape[0]), atol=1e-6, rtol=0)
    x.requires_grad_(True)
    ssim(x, y).sum().backward()
    assert x.grad is not None
    assert torch.isfinite(x.grad).all()


def randomised(model: torch.nn.Module, seed: int, scale: float) -> torch.nn.Module:
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.copy_(torch.randn(parameter.shape, generator=generator) * scale)
    return model


@pytest.mark.parametrize(("preset", "scale"), [("small", 0.4), ("fast", 0.15)])
def test_fast_dssim_curves_equal_the_naive_path(preset: str, scale: float) -> None:
    config = SfamConfig.preset(preset)
    model = randomised(PredNet(config), seed=1, scale=scale).eval()
    generator = torch.Generator().manual_seed(2)
    frames = torch.rand(3, 4, 3, config.height, config.width, generator=generator)
    actions = torch.rand(3, 4, generator=generator) * 2 - 1
    target = torch.rand(3, 3, config.height, config.width, generator=generator)
    grid = torch.linspace(-1, 1, 15)
    scorer = DssimScorer(model, grid)
    fast = scorer.predictions(frames, actions)
    naive = naive_predictions(model, frames, actions, grid)
    assert fast.shape == (3, 15, 3, config.height, config.width)
    assert (naive[:, 0] - naive[:, -1]).abs().max() > 1e-3  # the command matters
    torch.testing.assert_close(fast, naive, atol=1e-4, rtol=0)
    torch.testing.assert_close(
        scorer.curves(frames, actions, target),
        naive_dssim_curves(model, frames, actions, grid, target),
        atol=1e-4,
        rtol=0,
    )
    # The split observed steps reach the model's own recurrent state.
    with torch.no_grad():
        reference, _ = model.observe(frames, actions)
    split = scorer.observe(frames, actions).in_model_layout()
    for mine, theirs in zip(
        split.r + split.c + split.e, reference.r + reference.c + reference.e, strict=False
    ):
        torch.testing.assert_close(mine, theirs, atol=1e-4, rtol=0)


@pytest.fixture(scope="module")
def nominal_drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sfam") / "nominal.mcap"
    simulate(path, SimConfig(seconds=12, width=48, height=36, seed=31, **WINDY))
    return path


def test_sequences_stay_inside_one_drive_without_gaps(nominal_drive: Path) -> None:
    frames = load_frames([nominal_drive, nominal_drive], (24, 16))
    ends = sequence_ends(frames)
    assert ends.size == len(frames) - 2 * 4  # 3 before and 1 after each end, per drive
    assert (frames.log_index[ends - 3] == frames.log_index[ends + 1]).all()
    frames.after_gap[50] = True  # a gap between frames 49 and 50
    ends = sequence_ends(frames)
    assert not np.isin(np.arange(49, 53), ends).any()  # windows t-3..t+1 across it
    assert np.isin([48, 53], ends).all()


def test_only_held_back_frames_have_their_camera_detail_measured(nominal_drive: Path) -> None:
    """Calibration reads the detail of held-back frames only, so only they pay for the second
    decode; there it is the detail a full pass measures."""
    frames = load_frames([nominal_drive], (24, 16))
    assert np.isfinite(frames.camera_detail[frames.held_back]).all()
    assert np.isnan(frames.camera_detail[~frames.held_back]).all()
    with open_drive(nominal_drive) as drive:
        full = np.concatenate([b.detail for b in drive.batches((24, 16), 64, detail=True)])
    np.testing.assert_array_equal(frames.camera_detail[frames.held_back], full[frames.held_back])
    plain = load_frames([nominal_drive], (24, 16), camera_detail=False)
    assert np.isnan(plain.camera_detail).all()
    np.testing.assert_array_equal(plain.images, frames.images)


def test_a_short_stage_one_lowers_the_loss(nominal_drive: Path) -> None:
    frames = load_frames([nominal_drive], (24, 16))
    trainer = SfamTrainer(frames, SfamTrainOptions(preset="small", batch_size=8, quiet=True))
    probe = trainer.train_ends[:16]
    with torch.no_grad():
        before = float(trainer.prediction_loss(*trainer.batch(probe))[0])
    rng = np.random.default_rng(0)
    for _ in range(40):
        trainer.stage1_step(rng.choice(trainer.train_ends, 8))
    with torch.no_grad():
        after = float(trainer.prediction_loss(*trainer.batch(probe))[0])
    assert after < before - 0.05


def test_mirrored_training_sequences_are_flipped_whole_and_held_back_ones_never(
    nominal_drive: Path,
) -> None:
    frames = load_frames([nominal_drive], (24, 16))
    options = SfamTrainOptions(preset="small", mirror=True, quiet=True)
    trainer = SfamTrainer(frames, options)
    largest = np.abs(frames.steering[~frames.held_back]).max()
    assert (trainer.scale.low, trainer.scale.high) == (-largest, largest)
    ends = trainer.train_ends[:32]
    frames_m, actions_m, target_m, last_m = trainer.batch(ends, train=True)
    frames_p, actions_p, target_p, last_p = trainer.batch(ends)
    turned = np.array([not torch.equal(a, b) for a, b in zip(target_m, target_p, strict=True)])
    assert 0 < turned.sum() < 32
    assert torch.equal(frames_m[turned], frames_p[turned].flip(-1))
    assert torch.equal(last_m[turned], last_p[turned].flip(-1))
    assert torch.equal(frames_m[~turned], frames_p[~turned])
    # The scale is symmetric about 0, so a negated command is the negated normalised one.
    torch.testing.assert_close(actions_m[turned], -actions_p[turned])
    torch.testing.assert_close(actions_m[~turned], actions_p[~turned])
    unmirrored = SfamTrainer(frames, replace(options, mirror=False))
    held = trainer.val_ends[:16]
    frames_h, _, target_h, _ = trainer.batch(held)
    frames_u, _, target_u, _ = unmirrored.batch(held, train=True)
    assert torch.equal(frames_h, frames_u)
    assert torch.equal(target_h, target_u)


def test_a_cosine_schedule_falls_over_stage_one_and_starts_again_for_stage_two(
    nominal_drive: Path, tmp_path: Path
) -> None:
    from anomon_forensics.train.progress import TrainingProgress

    frames = load_frames([nominal_drive], (24, 16))
    options = SfamTrainOptions(
        preset="small",
        batch_size=8,
        epochs=1,
        adversarial_epochs=1,
        sequences_per_epoch=24,
        lr_schedule="cosine",
        quiet=True,
    )
    trainer = SfamTrainer(frames, options)
    seen: list[float] = []
    for name in ("stage1_step", "stage2_step"):
        step = getattr(trainer, name)

        def recording(ends: np.ndarray, step: Any = step) -> dict[str, float]:
            seen.append(trainer.opt.param_groups[0]["lr"])
            return step(ends)

        setattr(trainer, name, recording)
    with TrainingProgress("sfam", 2, 3, quiet=True) as bar:
        trainer.run_epoch(bar)
        trainer.run_epoch(bar)
    each_stage = [1e-3 * 0.5 * (1 + np.cos(np.pi * s / 3)) for s in range(3)]
    np.testing.assert_allclose(seen, each_stage + each_stage)
    with pytest.raises(UsageError, match="--lr-schedule"):
        train_sfam([nominal_drive], tmp_path / "s.pt", replace(options, lr_schedule="linear"))


def test_calibration_scores_only_the_sequences_at_the_models_interval(nominal_drive: Path) -> None:
    """The held-back pass that calibration reads gives, sequence for sequence, the curves a pass
    over every held-back sequence gives there, and nothing in between."""
    frames = load_frames([nominal_drive, nominal_drive], (24, 16))
    trainer = SfamTrainer(frames, SfamTrainOptions(preset="small", stride=3, quiet=True))
    chosen = trainer.calibration_ends()
    assert np.isin(chosen, trainer.val_ends).all()
    for log in (0, 1):  # every third held-back sequence of each drive
        inside = chosen[frames.log_index[chosen] == log]
        assert inside.size > 4
        assert set(np.diff(inside)) == {3}
    every = trainer.held_back_curves()
    kept = np.isin(every["ends"], chosen)
    subset = trainer.held_back_curves(ends=chosen)
    np.testing.assert_array_equal(subset["ends"], chosen)
    for key in ("curves", "copy_last", "predicted", "recorded", "log_index"):
        np.testing.assert_allclose(subset[key], every[key][kept], rtol=0, atol=1e-5)


def test_stage_two_runs_and_the_critic_has_k_plus_one_outputs(nominal_drive: Path) -> None:
    frames = load_frames([nominal_drive], (24, 16))
    trainer = SfamTrainer(frames, SfamTrainOptions(preset="small", batch_size=4, quiet=True))
    losses = trainer.stage2_step(trainer.train_ends[:4])
    assert np.isfinite(list(losses.values())).all()
    assert trainer.critic(torch.rand(5, 3, 16, 24)).shape == (5, 16)
    assert FrameCritic()(torch.rand(2, 3, 120, 160)).shape == (2, 16)


def test_train_writes_a_loadable_model(nominal_drive: Path, tmp_path: Path) -> None:
    out = tmp_path / "sfam.pt"
    options = SfamTrainOptions(
        preset="small",
        epochs=1,
        adversarial_epochs=1,
        batch_size=8,
        sequences_per_epoch=64,
        quiet=True,
    )
    payload = train_sfam([nominal_drive], out, options)
    record = load_model(out, "sfam")
    assert record["threshold"] == payload["threshold"]
    assert [h["stage"] for h in record["provenance"]["history"]] == [1.0, 2.0]
    assert record["quality"]["held_back_copy_last_dssim"] > 0
    monitor = SfamMonitor.load(out)
    history = np.zeros((2, 4, 16, 24, 3), np.uint8)
    curves, scores = monitor.score(
        history, np.zeros((2, 4)), np.zeros((2, 16, 24, 3), np.uint8), np.zeros(2)
    )
    assert curves.shape == (2, 15)
    assert scores.deviation.shape == (2,)  # type: ignore[attr-defined]
    assert monitor.predict(history, np.zeros((2, 5))).shape == (2, 16, 24, 3)


def test_a_step_in_seconds_sets_the_stride_at_the_cameras_rate(
    nominal_drive: Path, tmp_path: Path
) -> None:
    # 0.4 s: 4 frames at 10 Hz, 6 at 15 Hz, 12 at 30 Hz; never under one frame.
    assert [step_frames(0.4, int(1e9 / hz)) for hz in (10, 15, 30)] == [4, 6, 12]
    assert step_frames(0.01, int(1e9 / 20)) == 1
    interval = load_frames([nominal_drive], (24, 16)).frame_interval_ns
    options = SfamTrainOptions(
        preset="small", epochs=1, adversarial_epochs=0, sequences_per_epoch=32, quiet=True
    )
    out = tmp_path / "sfam.pt"
    train_sfam([nominal_drive], out, replace(options, stride=0, step_s=0.3))
    stride = round(0.3e9 / interval)
    assert stride > 1
    assert load_model(out, "sfam")["frame_interval_ns"] == stride * interval
    for wrong in (0.0, -0.2, 5.0):
        with pytest.raises(UsageError, match="--step-s"):
            train_sfam([nominal_drive], tmp_path / "w.pt", replace(options, stride=0, step_s=wrong))


def test_the_ranking_hinge_is_part_of_the_loss_and_the_best_epoch_is_kept(
    nominal_drive: Path,
) -> None:
    frames = load_frames([nominal_drive], (24, 16))
    options = SfamTrainOptions(
        preset="small", batch_size=8, quiet=True, ranking=1.0, history_noise=0.0
    )
    trainer = SfamTrainer(frames, options)
    losses = trainer.stage1_step(trainer.train_ends[:8])
    assert set(losses) == {"loss", "rank"}
    assert losses["rank"] >= 0.0
    plain = SfamTrainer(frames, SfamTrainOptions(preset="small", quiet=True, ranking=0.0))
    assert set(plain.stage1_step(plain.train_ends[:8])) == {"loss"}
    # Past commands replaced at random: only the past ones, and in the asked share of rows.
    noisy = SfamTrainer(frames, SfamTrainOptions(preset="small", quiet=True, history_noise=0.5))
    actions = torch.linspace(-0.5, 0.5, 5).repeat(400, 1)
    changed = (noisy.noisy_history(actions) != actions).any(dim=1)
    assert (noisy.noisy_history(actions)[:, -1] == actions[:, -1]).all()
    assert 0.4 < float(changed.float().mean()) < 0.6
    assert torch.equal(trainer.noisy_history(actions), actions)  # history_noise 0: untouched
    # use_best restores the weights of the epoch with the lowest held-back deviation.
    trainer.best = {
        "score": 0.0,
        "epoch": 1,
        "weights": {k: torch.zeros_like(v) for k, v in trainer.model.state_dict().items()},
    }
    trainer.use_best()
    assert all(float(v.abs().sum()) == 0.0 for v in trainer.model.state_dict().values())


def test_a_stalled_stage_one_moves_on_to_the_adversarial_stage(nominal_drive: Path) -> None:
    frames = load_frames([nominal_drive], (24, 16))
    options = SfamTrainOptions(preset="small", epochs=6, adversarial_epochs=2, quiet=True)
    trainer = SfamTrainer(frames, options)
    trainer.epoch = 3
    assert trainer.stage_start() == 0
    assert trainer.next_stage()
    assert (trainer.epoch, trainer.stage_start()) == (6, 6)  # stage 2's patience starts anew
    assert not trainer.next_stage()  # stage 2 is the last
    without_stage_two = SfamTrainer(frames, SfamTrainOptions(preset="small", adversarial_epochs=0))
    without_stage_two.epoch = 3
    assert not without_stage_two.next_stage()
    assert without_stage_two.epoch == 3


def test_the_command_gain_scales_only_the_top_layers_weights_on_the_command(
    nominal_drive: Path, tmp_path: Path
) -> None:
    """Same seed, gain 10 against 1: the top ConvLSTM's column on the tiled command is ten
    times larger, every other weight is equal; the predictions then follow the command more."""
    frames = load_frames([nominal_drive], (24, 16))
    options = SfamTrainOptions(preset="small", quiet=True)
    plain = SfamTrainer(frames, options)
    scaled = SfamTrainer(frames, replace(options, command_gain=10.0))
    config = plain.config
    top, command = config.layers - 1, 2 * config.channels[-1]
    for name, value in plain.model.state_dict().items():
        other = scaled.model.state_dict()[name]
        if name == f"lstm.{top}.weight":
            torch.testing.assert_close(other[:, command], 10 * value[:, command])
            rest = [c for c in range(value.shape[1]) if c != command]
            torch.testing.assert_close(other[:, rest], value[:, rest], rtol=0, atol=0)
        else:
            torch.testing.assert_close(other, value, rtol=0, atol=0)
    frames_in, actions, _, _ = plain.batch(plain.val_ends[:4])

    def effect(trainer: SfamTrainer) -> float:
        """Mean change of the prediction from command -1 to +1."""
        with torch.no_grad():
            low, _ = trainer.model(frames_in, torch.cat([actions[:, :4], -torch.ones(4, 1)], 1))
            high, _ = trainer.model(frames_in, torch.cat([actions[:, :4], torch.ones(4, 1)], 1))
        return float((high - low).abs().mean())

    assert effect(scaled) > effect(plain)
    with pytest.raises(UsageError, match="--command-gain"):
        train_sfam([nominal_drive], tmp_path / "s.pt", replace(options, command_gain=0.0))


def test_a_run_can_start_from_another_models_weights(nominal_drive: Path, tmp_path: Path) -> None:
    """``init`` loads a model file's predictor before the first step: with a learning rate
    of 0 nothing moves them, so the written model holds them unchanged, and the first epoch's
    held-back figures are those of the model it started from."""
    first = tmp_path / "first.pt"
    quick = {"preset": "small", "batch_size": 8, "sequences_per_epoch": 32, "quiet": True}
    train_sfam([nominal_drive], first, SfamTrainOptions(epochs=1, adversarial_epochs=0, **quick))
    started = load_model(first, "sfam")
    out = tmp_path / "tuned.pt"
    options = SfamTrainOptions(epochs=1, adversarial_epochs=0, lr=0.0, init=str(first), **quick)
    train_sfam([nominal_drive], out, options)
    tuned = load_model(out, "sfam")
    for name, value in started["state_dict"].items():
        torch.testing.assert_close(tuned["state_dict"][name], value, rtol=0, atol=0)
    assert tuned["provenance"]["options"]["init"] == str(first)
    cold = SfamTrainer(load_frames([nominal_drive], (24, 16)), SfamTrainOptions(**quick))
    assert any(
        not torch.equal(cold.model.state_dict()[name], value)
        for name, value in started["state_dict"].items()
    )


def test_init_refuses_a_network_of_other_sizes(nominal_drive: Path, tmp_path: Path) -> None:
    frames = load_frames([nominal_drive], (24, 16))
    with pytest.raises(UsageError, match="not the one trained here"):
        SfamTrainer(frames, SfamTrainOptions(preset="small", init=str(SHIPPED_SFAM), quiet=True))
    with pytest.raises(ModelFileError, match="not a sfam model"):
        SfamTrainer(frames, SfamTrainOptions(preset="small", init=str(SHIPPED_CFAM), quiet=True))
    record = load_model(SHIPPED_SFAM, "sfam")
    record["state_dict"].pop(next(iter(record["state_dict"])))
    damaged = tmp_path / "damaged.pt"
    save_model(damaged, "sfam", {k: v for k, v in record.items() if k not in HEADER})
    with pytest.raises(ModelFileError, match="damaged or incomplete model file"):
        SfamTrainer(frames, SfamTrainOptions(preset="fast", init=str(damaged), quiet=True))
