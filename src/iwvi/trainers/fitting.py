"""The one early-stopped fitter: every model fit in iwvi (VAE, IW-VAE, ratio, penalty) uses it."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from tensordict import TensorDictBase
from torch import nn
from tqdm.auto import tqdm

from iwvi.config import FitConfig

__all__ = ["EarlyStoppedFitter", "FitConfig", "FitResult"]

LossFn = Callable[[TensorDictBase], TensorDictBase]


@dataclass
class FitResult:
    """What a fit did: the best epoch (0: the model it started from, with
    ``FitConfig.score_initial``), its validation loss, the epochs run, the validation loss
    before the first epoch, the curves, the time, and the epoch whose parameters the module
    holds after the fit (``kept_epoch``: ``best_epoch`` with ``keep="best"``, ``epochs`` with
    ``keep="last"``) with its validation loss."""

    best_epoch: int
    best_valid_loss: float
    epochs: int
    seconds: float
    initial_valid_loss: float
    history: dict[str, list[float]] = field(default_factory=dict)
    kept_epoch: int | None = None
    kept_valid_loss: float | None = None

    def __post_init__(self) -> None:
        if self.kept_epoch is None:  # a best-keeping fit
            self.kept_epoch, self.kept_valid_loss = self.best_epoch, self.best_valid_loss


class EarlyStoppedFitter:
    """Adam on a TorchRL-style loss with early stopping on validation tasks.

    ``loss_fn(batch)`` returns a TensorDict whose ``loss_*`` entries are summed and minimised;
    its other scalar entries are logged as diagnostics. Batches are tensordicts whose first
    dim indexes tasks; an epoch is one pass over the training tasks in a random order. With
    ``config.score_initial`` (the default) the model as it comes in is scored as epoch 0, so a warm start
    that no epoch improves on within ``patience`` epochs is what the fit returns. The
    validation loss is computed under ``no_grad`` with the same random numbers at every epoch
    (a fixed seed; ``config.valid_noise="fresh"``: new ones each epoch), so epochs are compared
    on common noise. A non-finite training or
    validation loss stops the fit with a ``FloatingPointError`` naming the fit and the epoch
    (``it1/vae: training loss is nan at epoch 12 ...``), after restoring the best state.

    The fit stops after ``patience`` epochs in a row that do not lower the best validation
    loss by more than ``min_delta`` (or at ``max_epochs``). With ``config.keep="best"`` (the
    default) the module then gets the parameters of the best epoch back (with
    ``score_initial``, epoch 0: the parameters it came in with). With ``keep="last"`` it keeps
    the parameters after the final epoch, i.e. ``patience`` epochs after the best one unless
    ``max_epochs`` ended the fit (as the authors' code); a fit that never improves on a scored
    warm start then still moves for ``patience`` epochs. ``FitResult.kept_epoch`` says which
    epoch the module holds.

    Args:
        module: holds the parameters being fitted (those with ``requires_grad``).
        loss_fn: the loss, e.g. an :class:`~iwvi.objectives.ELBOLoss`.
        config: a :class:`FitConfig`.
        name: prefix of the logged scalars (``"vae"``, ``"ratio"``, ...).
        logger: a ``torchrl.record.loggers.Logger`` or ``None``.
        progress: show a tqdm bar.

    Example:
        >>> from tensordict import TensorDict
        >>> lin = nn.Linear(1, 1)
        >>> data = TensorDict(x=torch.randn(40, 1), batch_size=[40])
        >>> data["y"] = 3 * data["x"]
        >>> loss = lambda td: TensorDict(loss_mse=(lin(td["x"]) - td["y"]).pow(2).mean())
        >>> fit = EarlyStoppedFitter(lin, loss, FitConfig(lr=0.1, patience=20), progress=False)
        >>> result = fit.fit(data[:30], data[30:])
        >>> result.best_valid_loss < 1e-3
        True
    """

    def __init__(
        self,
        module: nn.Module,
        loss_fn: LossFn,
        config: FitConfig | None = None,
        name: str = "fit",
        logger=None,
        progress: bool = True,
    ) -> None:
        self.module, self.loss_fn = module, loss_fn
        self.config = config or FitConfig()
        self.name, self.logger, self.progress = name, logger, progress
        self.params = [p for p in module.parameters() if p.requires_grad]
        if not self.params:
            raise ValueError(f"{name}: the module has no trainable parameters")
        self.optimizer = torch.optim.Adam(self.params, lr=self.config.lr)
        self.logged_epochs = 0

    @staticmethod
    def _total(losses: TensorDictBase) -> torch.Tensor:
        terms = [v for k, v in losses.items() if k.startswith("loss")]
        if not terms:
            raise KeyError(f"loss_fn returned no 'loss*' entry: {list(losses.keys())}")
        return torch.stack(terms).sum()

    @torch.no_grad()
    def evaluate(self, data: TensorDictBase, seed: int = 0) -> TensorDictBase:
        """The loss terms on ``data`` with a fixed seed (no gradient)."""
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            return self.loss_fn(data)

    def fit(self, train: TensorDictBase, valid: TensorDictBase, valid_seed: int = 0) -> FitResult:
        """Runs epochs until the validation loss stops improving, then keeps the best or the
        last epoch's parameters (``config.keep``)."""
        cfg = self.config
        num_tasks = train.batch_size[0]
        step = cfg.tasks_per_step or num_tasks
        start = time.perf_counter()
        initial = float(self._total(self.evaluate(valid, valid_seed)))
        scored = cfg.score_initial and math.isfinite(initial)
        best = initial if scored else float("inf")
        best_epoch, best_state = 0, _snapshot(self.module)
        history: dict[str, list[float]] = {"train_loss": [], "valid_loss": []}
        bar = tqdm(
            range(1, cfg.max_epochs + 1),
            desc=self.name,
            disable=not self.progress,
            leave=False,
            mininterval=2.0,
        )
        epoch = 0
        for epoch in bar:
            order = torch.randperm(num_tasks, device=train.device)
            running = torch.zeros((), device=train.device)
            for begin in range(0, num_tasks, step):
                batch = train[order[begin : begin + step]]
                loss = self._total(self.loss_fn(batch))
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
                running += loss.detach() * batch.batch_size[0]
            noise_seed = valid_seed + epoch if cfg.valid_noise == "fresh" else valid_seed
            valid_terms = self.evaluate(valid, noise_seed)
            valid_loss = float(self._total(valid_terms))
            train_loss = float(running) / num_tasks
            self._check_finite(train_loss, valid_loss, epoch, best_epoch, best_state, bar)
            history["train_loss"].append(train_loss)
            history["valid_loss"].append(valid_loss)
            self._log(train_loss, valid_terms)
            if valid_loss < best - cfg.min_delta:
                best, best_epoch, best_state = valid_loss, epoch, _snapshot(self.module)
            elif epoch - best_epoch >= cfg.patience:
                break
            if epoch % 10 == 0:
                bar.set_postfix(
                    train=f"{train_loss:.4g}", valid=f"{valid_loss:.4g}", best=best_epoch
                )
        bar.close()
        seconds = time.perf_counter() - start
        if cfg.keep == "last":
            last = history["valid_loss"][-1]
            return FitResult(best_epoch, best, epoch, seconds, initial, history, epoch, last)
        self.module.load_state_dict(best_state)
        return FitResult(best_epoch, best, epoch, seconds, initial, history)

    def _check_finite(
        self,
        train_loss: float,
        valid_loss: float,
        epoch: int,
        best_epoch: int,
        best_state: dict[str, torch.Tensor],
        bar,
    ) -> None:
        """Stops the fit at the first non-finite loss (a NaN would otherwise poison Adam's
        state and leave early stopping to restore silently); the best state is restored."""
        for which, value in (("training", train_loss), ("validation", valid_loss)):
            if not math.isfinite(value):
                bar.close()
                self.module.load_state_dict(best_state)
                raise FloatingPointError(
                    f"{self.name}: {which} loss is {value} at epoch {epoch} "
                    f"(the parameters of epoch {best_epoch} were restored); check the data "
                    "for extreme values or lower the learning rate"
                )

    def _log(self, train_loss: float, valid_terms: TensorDictBase) -> None:
        self.logged_epochs += 1
        if self.logger is None:
            return
        step = self.logged_epochs
        self.logger.log_scalar(f"{self.name}/train_loss", train_loss, step=step)
        for key, value in valid_terms.items():
            if value.numel() == 1:
                self.logger.log_scalar(f"{self.name}/valid_{key}", float(value), step=step)


def _snapshot(module: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}
