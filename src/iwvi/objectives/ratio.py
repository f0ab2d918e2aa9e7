"""The logistic density-ratio loss of ŵ (Algorithm 3, eq. 14)."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from iwvi.models.conditioned import DensityRatioModel

__all__ = ["DensityRatioLoss"]


class DensityRatioLoss(LossModule):
    """``mean_off[log(1 + r)] + mean_sim[log(1 + r) − log r]`` with ``r = ŵ(s, a, z, μ_m)``.

    Minimised by ``r = p_sim / p_off`` when both sets have the same size: it is the logistic
    loss of a classifier with ``P(sim | x) = r / (1 + r)``. The input has batch ``[M]`` (tasks)
    and holds ``offline_key`` and ``simulated_key`` sub-tensordicts ``[M, N]`` with the
    ratio model's input keys.

    Example:
        >>> from tensordict import TensorDict
        >>> w = DensityRatioModel(1, 1, 1)
        >>> part = lambda: TensorDict(observation=torch.randn(2, 8, 1), action=torch.randn(2, 8, 1),
        ...     z=torch.zeros(2, 8, 1), task_loc=torch.zeros(2, 8, 1), batch_size=[2, 8])
        >>> td = TensorDict(offline=part(), simulated=part(), batch_size=[2])
        >>> DensityRatioLoss(w)(td)["loss_ratio"].shape
        torch.Size([])
    """

    def __init__(
        self,
        ratio: DensityRatioModel,
        offline_key: str = "offline",
        simulated_key: str = "simulated",
    ) -> None:
        super().__init__()
        self.ratio = ratio
        self.offline_key, self.simulated_key = offline_key, simulated_key

    def _log_ratio(self, td: TensorDictBase) -> torch.Tensor:
        return self.ratio(td.copy())[self.ratio.out_keys[0]].log()

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        log_r_off = self._log_ratio(tensordict[self.offline_key])
        log_r_sim = self._log_ratio(tensordict[self.simulated_key])
        # log(1 + r) = softplus(log r), stable for the clamped range of r
        softplus = torch.nn.functional.softplus
        loss = softplus(log_r_off).mean() + (softplus(log_r_sim) - log_r_sim).mean()
        return TensorDict(loss_ratio=loss)
