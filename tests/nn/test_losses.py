"""PoseLoss: MAE, Huber and MSE worked out by hand, weights, per-DoF terms, errors."""

import pytest
import torch

from movo.nn import PoseLoss, pose_loss
from movo.nn.losses import pose_loss_terms
from movo.testing import assert_close

PRED = torch.tensor([[1.0, -2.0, 0.0, 0.1, 0.0, -0.2], [3.0, 0.0, 0.5, 0.0, 0.0, 0.2]])
TARGET = torch.zeros(2, 6)


def test_convention_mae_by_hand():
    # per-DoF batch means of |e|: (2, 1, 0.25, 0.05, 0, 0.2); loss = 3.25 + 50 * 0.25 = 15.75
    loss = PoseLoss("mae")
    assert_close(loss.terms(PRED, TARGET), torch.tensor([2.0, 1.0, 0.25, 0.05, 0.0, 0.2]))
    assert_close(loss(PRED, TARGET), torch.tensor(15.75))


def test_convention_mse_by_hand():
    # e^2 means: (5, 2, 0.125, 0.005, 0, 0.04); loss = 7.125 + 50 * 0.045 = 9.375
    loss = PoseLoss("mse")
    assert_close(loss.terms(PRED, TARGET), torch.tensor([5.0, 2.0, 0.125, 0.005, 0.0, 0.04]))
    assert_close(loss(PRED, TARGET), torch.tensor(9.375))


def test_convention_huber_by_hand():
    # delta 1: |e| <= 1 -> e^2 / 2, else |e| - 0.5.  t_x: (0.5 + 2.5) / 2 = 1.5; t_y: (1.5 + 0) / 2 = 0.75;
    # t_z: (0 + 0.125) / 2 = 0.0625; r_x: 0.005 / 2 = 0.0025; r_y: 0; r_z: (0.02 + 0.02) / 2 = 0.02
    loss = PoseLoss("huber", delta=1.0)
    terms = torch.tensor([1.5, 0.75, 0.0625, 0.0025, 0.0, 0.02])
    assert_close(loss.terms(PRED, TARGET), terms)
    assert_close(loss(PRED, TARGET), terms[:3].sum() + 50 * terms[3:].sum())
    # delta 0.1: r_x |e| = 0.1 <= 0.1 -> 0.005, r_z |e| = 0.2 -> 0.1 * (0.2 - 0.05) = 0.015
    small = PoseLoss("huber", delta=0.1).terms(PRED, TARGET)
    assert_close(small[3:], torch.tensor([0.0025, 0.0, 0.015]))


def test_convention_weights():
    loss = PoseLoss("mae", rotation_weight=2.0, translation_weight=0.5)
    assert_close(loss(PRED, TARGET), torch.tensor(0.5 * 3.25 + 2.0 * 0.25))
    assert_close(pose_loss(PRED, TARGET, "mae"), torch.tensor(15.75))
    assert_close(PoseLoss()(PRED, PRED.clone()), torch.tensor(0.0))
    assert_close(pose_loss_terms(PRED, TARGET, "mae"), PoseLoss().terms(PRED, TARGET))


def test_gradient_of_mae_is_weighted_sign():
    pred = PRED.clone().requires_grad_(True)
    PoseLoss("mae")(pred, TARGET).backward()
    weights = torch.tensor([1.0, 1.0, 1.0, 50.0, 50.0, 50.0])
    expected = torch.sign(PRED) * weights / 2  # batch mean over 2 samples
    assert_close(pred.grad, expected)


def test_exception_kind_shapes_and_values():
    with pytest.raises(ValueError, match="kind"):
        PoseLoss("l3")
    with pytest.raises(ValueError, match="delta"):
        PoseLoss("huber", delta=0.0)
    with pytest.raises(ValueError, match="rotation_weight"):
        PoseLoss(rotation_weight=-1.0)
    with pytest.raises(ValueError, match=r"pred must have shape \(B, 6\)"):
        PoseLoss()(torch.zeros(2, 7), torch.zeros(2, 7))
    with pytest.raises(ValueError, match="target"):
        PoseLoss()(torch.zeros(2, 6), torch.zeros(3, 6))
