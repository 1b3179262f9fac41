"""DAgger's dataset (Ross et al. 2011): the states the collector visited, each labelled with the teacher's action.

The kickstart agent's ``aggregate`` key keeps one of these: a torchrl ``ReplayBuffer`` over a
``LazyTensorStorage`` of ``aggregate`` states, written round-robin (the oldest state is dropped first) and drawn
uniformly with replacement. Its teacher term is then computed on minibatches drawn from every state visited so far,
not on the current batch alone, so that the policy keeps imitating the teacher on the states of its earlier selves.
The buffer's ``state_dict`` goes into the checkpoint (:func:`dataset_state`), so that a resume restores it and
``safedrive.refit`` reads it back (:func:`stored`).

Examples:
    >>> data = dagger_dataset(capacity=3, obs_dim=2, device=torch.device("cpu"))
    >>> states = torch.arange(8.0).reshape(4, 2)  # state k is (2k, 2k + 1), and the teacher's action is k
    >>> add(data, states[:2], torch.tensor([0, 1]))
    >>> add(data, states[2:], torch.tensor([2, 3]))
    >>> observation, teacher_action = contents(data)
    >>> len(data), teacher_action.tolist()  # the oldest of the four is gone
    (3, [3, 1, 2])
    >>> sample = data.sample(5)
    >>> sample.batch_size, bool((sample["observation"][:, 0] == 2 * sample["teacher_action"]).all())
    (torch.Size([5]), True)
    >>> again = from_state(dataset_state(data), torch.device("cpu"))  # as a checkpoint restores it
    >>> contents(again)[1].tolist(), int(dataset_state(again)["capacity"])
    ([3, 1, 2], 3)
"""

from __future__ import annotations

import logging
from typing import Any

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler

logging.getLogger("torchrl").setLevel(logging.WARNING)  # not a line per run for the storage's allocation


def dagger_dataset(capacity: int, obs_dim: int, device: torch.device) -> ReplayBuffer:
    """An empty dataset of at most ``capacity`` states ``obs_dim`` wide, kept on ``device``. Its storage is
    allocated at once and zeroed, so that a checkpoint of a part-filled dataset holds no stray memory."""
    data = ReplayBuffer(storage=LazyTensorStorage(capacity, device=device), sampler=RandomSampler())
    add(data, torch.zeros(capacity, obs_dim, device=device), torch.zeros(capacity, dtype=torch.long, device=device))
    data.empty()
    return data


def add(data: ReplayBuffer, observation: torch.Tensor, teacher_action: torch.Tensor) -> None:
    """Adds a batch of states (any leading shape, flattened) with their teacher actions, over the oldest."""
    teacher_action = teacher_action.reshape(-1).to(torch.long)
    observation = observation.reshape(teacher_action.shape[0], -1).to(torch.float32)
    data.extend(TensorDict({"observation": observation, "teacher_action": teacher_action}, [len(teacher_action)]))


def contents(data: ReplayBuffer) -> tuple[torch.Tensor, torch.Tensor]:
    """The states held and their teacher actions, in storage order."""
    held = data.storage[: len(data)]
    return held["observation"], held["teacher_action"]


def dataset_state(data: ReplayBuffer) -> dict[str, Any]:
    """What a checkpoint keeps: the capacity, the states' width and the buffer's ``state_dict``."""
    width = data.storage[:1]["observation"].shape[-1]
    return {"capacity": data.storage.max_size, "width": width, "buffer": data.state_dict()}


def from_state(state: dict[str, Any], device: torch.device) -> ReplayBuffer:
    """The dataset a checkpoint kept (:func:`dataset_state`); a ring of a version before the ``ReplayBuffer`` (its
    ``observation``, ``teacher_action`` and ``added`` buffers) is read oldest state first."""
    if "buffer" in state:
        data = dagger_dataset(int(state["capacity"]), int(state["width"]), device)
        data.load_state_dict(state["buffer"])
        return data
    (capacity, width), added = state["observation"].shape, int(state["added"])
    data = dagger_dataset(capacity, width, device)
    if added:
        oldest = added % capacity if added > capacity else 0
        order = (oldest + torch.arange(min(added, capacity))) % capacity
        add(data, state["observation"][order].to(device), state["teacher_action"][order].to(device))
    return data
