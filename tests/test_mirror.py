from __future__ import annotations

import numpy as np
import torch

from anomon_forensics.train.mirror import mirrored, mirrored_range


def test_mirroring_flips_a_random_half_of_the_frames_and_negates_their_commands() -> None:
    images = torch.rand(400, 3, 8, 8)
    steering = np.linspace(-0.3, 0.5, 400)
    flipped, commands = mirrored(images, steering, torch.Generator().manual_seed(3))
    turned = commands != steering
    assert 150 < turned.sum() < 250
    np.testing.assert_array_equal(commands[turned], -steering[turned])
    assert torch.equal(flipped[turned], images[turned].flip(-1))
    assert torch.equal(flipped[~turned], images[~turned])


def test_a_sequence_is_mirrored_whole() -> None:
    """SFAM's samples: ``(B, 5, 3, H, W)`` frames and ``(B, 5)`` commands, all or none."""
    images = torch.rand(64, 5, 3, 6, 10)
    steering = np.random.default_rng(1).uniform(0.1, 1.0, (64, 5))
    flipped, commands = mirrored(images, steering, torch.Generator().manual_seed(4))
    turned = commands[:, 0] < 0
    assert 0 < turned.sum() < 64
    np.testing.assert_array_equal(commands[turned], -steering[turned])
    np.testing.assert_array_equal(commands[~turned], steering[~turned])
    assert torch.equal(flipped[turned], images[turned].flip(-1))
    assert torch.equal(flipped[~turned], images[~turned])


def test_the_range_holds_both_signs_only_when_mirrored() -> None:
    steering = np.array([-0.1, 0.0, 0.3])
    assert mirrored_range(steering, False) is steering
    np.testing.assert_array_equal(mirrored_range(steering, True), [-0.1, 0.0, 0.3, 0.1, -0.0, -0.3])
