"""EarlyStoppedFitter: which epoch's parameters a fit keeps (FitConfig.keep)."""

import pytest
import torch
from tensordict import TensorDict

from iwvi.trainers import EarlyStoppedFitter, FitConfig


def _problem():
    """A warm start that is optimal on the validation set (y = 3x) while training pulls it
    towards y = −3x: every epoch makes the validation loss worse."""
    lin = torch.nn.Linear(1, 1, bias=False)
    with torch.no_grad():
        lin.weight.fill_(3.0)
    x = torch.randn(40, 1, generator=torch.Generator().manual_seed(0))
    train = TensorDict(x=x[:30], y=-3 * x[:30], batch_size=[30])
    valid = TensorDict(x=x[30:], y=3 * x[30:], batch_size=[10])

    def loss(td):
        return TensorDict(loss_mse=(lin(td["x"]) - td["y"]).pow(2).mean())

    return lin, loss, train, valid


@pytest.mark.parametrize("keep", ["best", "last"])
def test_keep_best_restores_the_best_epoch_keep_last_the_final_one(keep):
    lin, loss, train, valid = _problem()
    config = FitConfig(lr=0.1, patience=5, tasks_per_step=None, keep=keep)
    fitter = EarlyStoppedFitter(lin, loss, config, progress=False)
    result = fitter.fit(train, valid)
    # early stopping decides when to stop in both cases: patience epochs after the best
    assert result.best_epoch == 0 and result.epochs == 5
    held = float(fitter.evaluate(valid)["loss_mse"])
    assert held == pytest.approx(result.kept_valid_loss, abs=1e-7)
    if keep == "best":
        assert result.kept_epoch == 0 and lin.weight.item() == 3.0
        assert result.kept_valid_loss == result.best_valid_loss
    else:
        assert result.kept_epoch == 5 and lin.weight.item() < 3.0
        assert result.kept_valid_loss == result.history["valid_loss"][-1]
        assert result.kept_valid_loss > result.best_valid_loss + 1e-3


def test_keep_last_at_max_epochs_keeps_the_final_epoch():
    lin, loss, train, valid = _problem()
    config = FitConfig(lr=0.1, patience=50, max_epochs=3, tasks_per_step=None, keep="last")
    result = EarlyStoppedFitter(lin, loss, config, progress=False).fit(train, valid)
    assert result.epochs == result.kept_epoch == 3


def test_keep_is_validated():
    with pytest.raises(ValueError, match="keep"):
        FitConfig(keep="first")
