from __future__ import annotations

import numpy as np

from anomon_forensics.train.sampling import balanced_order, steering_weights


def straight_with_a_bend() -> np.ndarray:
    """900 commands near straight ahead and 100 in one sharp bend."""
    rng = np.random.default_rng(0)
    return np.concatenate([rng.normal(0.0, 0.02, 900), rng.normal(0.3, 0.01, 100)])


def test_rare_commands_weigh_more_by_the_square_root_of_their_rarity() -> None:
    steering = np.array([0.0] * 16 + [1.0] * 4)  # two bins: 16 and 4 frames
    weights = steering_weights(steering, bins=2)
    np.testing.assert_allclose(weights.sum(), 1.0)
    ratio = weights[-1] / weights[0]
    np.testing.assert_allclose(ratio, 2.0)  # (16 / 4) ** 0.5
    even = steering_weights(steering, bins=2, power=1.0)
    np.testing.assert_allclose(even[-1] / even[0], 4.0)  # every bin drawn alike
    capped = steering_weights(np.array([0.0] * 400 + [1.0]), bins=2, cap=10.0)
    np.testing.assert_allclose(capped[-1] / capped[0], 10.0)  # not (400 / 1) ** 0.5 = 20


def test_equal_commands_and_power_zero_weigh_every_frame_alike() -> None:
    np.testing.assert_allclose(steering_weights(np.zeros(5)), 0.2)
    np.testing.assert_allclose(steering_weights(straight_with_a_bend(), power=0), 1e-3)


def test_a_balanced_epoch_draws_the_bend_more_often_from_the_same_frames() -> None:
    steering = straight_with_a_bend()
    index = np.arange(1000, 2000)
    order = balanced_order(index, steering, np.random.default_rng(1))
    assert order.shape == (1000,)
    assert set(order.tolist()) <= set(index.tolist())
    bend = (order >= 1900).mean()
    assert 0.2 < bend < 0.4  # 10 % as the frames come; (900/100) ** 0.5 = 3x per frame: 25 %
    again = balanced_order(index, steering, np.random.default_rng(1))
    np.testing.assert_array_equal(order, again)


def test_power_zero_is_a_permutation() -> None:
    index = np.arange(50, 80)
    order = balanced_order(index, np.linspace(-1, 1, 30), np.random.default_rng(2), power=0)
    np.testing.assert_array_equal(np.sort(order), index)
