"""Offline meta-RL datasets: collect, validate, split, save and load.

Example:
    >>> from iwvi.tasks import ViscousPendulum
    >>> from iwvi.data import collect_offline_dataset, split_tasks
    >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=5, num_transitions=8)
    >>> train, valid = split_tasks(data, num_validation=1)
    >>> train.batch_size
    torch.Size([4, 8])
"""

from iwvi.data.offline import (
    collect_offline_dataset,
    describe_dataset,
    load_dataset,
    save_dataset,
    split_tasks,
)
from iwvi.data.validate import DatasetError, OfflineKeys, validate_dataset

__all__ = [
    "DatasetError",
    "OfflineKeys",
    "collect_offline_dataset",
    "describe_dataset",
    "load_dataset",
    "save_dataset",
    "split_tasks",
    "validate_dataset",
]
