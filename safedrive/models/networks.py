"""Policy and value networks over the flat Kinematics observation, and a categorical policy over the meta-actions.

``model.name`` picks the encoder (``conf/model/``):

- ``mlp``: an MLP on the flat observation (paper Table 1: 128 then 64 units, ReLU);
- ``attention``: :class:`EgoAttention`, a per-vehicle embedding and multi-head attention with the ego as the query
  (Leurent and Mercat 2019), then an MLP head.

The actor and the critic are separate networks of the same shape.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator

from safedrive.config.saved import OLD_MODEL
from safedrive.envs.highway import FEATURES, MAX_SPEED, VEHICLE_LENGTH

ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}


class RunningNorm(nn.Module):
    """Standardises its input by a running mean and variance over everything it was shown (``update``).

    The statistics are buffers, so they travel in the network's ``state_dict`` (the checkpoint) and the
    evaluation sees what training saw. ``update`` merges a batch's moments into the running ones (Chan et
    al.'s parallel formula); the forward pass uses the statistics as they are. A batch whose last dimension is a
    multiple of ``dim`` is read as rows of ``dim`` (the per-vehicle rows of :class:`EgoAttention`).

    Examples:
        >>> norm = RunningNorm(2)
        >>> norm.update(torch.tensor([[0.0, 10.0], [2.0, 30.0]]))
        >>> norm(torch.tensor([[1.0, 20.0]])).tolist()
        [[0.0, 0.0]]
        >>> [round(v, 3) for v in norm(torch.tensor([[2.0, 30.0]]))[0].tolist()]  # std 1 and 10
        [1.0, 1.0]
    """

    def __init__(self, dim: int, clip: float = 10.0, eps: float = 1e-8) -> None:
        super().__init__()
        self.clip, self.eps = clip, eps
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.zeros(()))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.reshape(-1, self.mean.shape[0]).to(self.mean.dtype)
        n, mean, var = x.shape[0], x.mean(0), x.var(0, unbiased=False)
        total = self.count + n
        delta = mean - self.mean
        m2 = self.var * self.count + var * n + delta.pow(2) * self.count * n / total
        self.mean += delta * n / total
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / (self.var + self.eps).sqrt()).clamp(-self.clip, self.clip)


def closing_rate(rows: torch.Tensor) -> torch.Tensor:
    """``[..., V, 1]``: each other vehicle's inverse time to collision with the ego, in 1/s (0 for the ego's row).

    That is the speed at which the two close, over the bumper gap between them along the road (at least 1 m),
    for a vehicle ahead (closing when it is slower) or behind (when it is faster); negative when they part, and
    clipped to ``[-1, 1]``. A time to collision is a ratio, which a ReLU network can only approximate piecewise;
    its inverse is bounded and is 0 for a vehicle that keeps its distance. The rows are normalised Kinematics
    rows (``x`` over ``+-5 MAX_SPEED``, ``vx`` over ``+-2 MAX_SPEED``, the others relative to the ego).

    Examples:
        >>> rows = torch.zeros(3, 7)
        >>> rows[1, 1], rows[1, 3] = 25 / 200, -10 / 80  # 25 m ahead (a 20 m gap), 10 m/s slower
        >>> rows[2, 1], rows[2, 3] = -10 / 200, 5 / 80  # 10 m behind (a 5 m gap), 5 m/s faster
        >>> [round(v, 3) for v in closing_rate(rows)[:, 0].tolist()]
        [0.0, 0.5, 1.0]
    """
    dx, dvx = rows[..., 1] * 5 * MAX_SPEED, rows[..., 3] * 2 * MAX_SPEED
    gap = (dx.abs() - VEHICLE_LENGTH).clamp_min(1.0)
    rate = (torch.where(dx > 0, -dvx, dvx) / gap).clamp(-1.0, 1.0)
    rate[..., 0] = 0.0
    return rate.unsqueeze(-1)


class EgoAttention(nn.Module):
    """Ego-attention over the vehicle rows of a flat Kinematics observation (Leurent and Mercat 2019).

    Each row (``presence, x, y, vx, vy, cos_h, sin_h``; the ego first) is embedded by one shared MLP. Then
    ``depth`` layers of :class:`torch.nn.MultiheadAttention` let the ego's embedding, as the query, attend over
    every present vehicle's (a key padding mask from the presence feature hides the absent rows), each added
    to the query as a residual. An MLP head maps the result to ``out`` values. The output does not depend on
    the absent rows, nor on the order of the other vehicles.

    Args:
        n_features: features per vehicle (the flat observation is ``vehicles * n_features`` long).
        out: the output width (the number of actions; 1 for a critic).
        embed_sizes: the embedding MLP's widths; the last is the attention's width.
        heads: attention heads (a divisor of the last embedding width).
        depth: attention layers.
        hidden_sizes: the head MLP's hidden widths.
        activation: ``relu``, ``tanh`` or ``elu``.
        obs_norm: standardise each feature by running statistics over all present and absent rows.
        closing: append each row's :func:`closing_rate` (an inverse time to collision) to its features.

    Examples:
        >>> net = EgoAttention(7, 5, embed_sizes=[16], heads=2, depth=1, hidden_sizes=[16], activation="relu")
        >>> obs = torch.zeros(3, 7)
        >>> obs[0, 0] = obs[1, 0] = 1.0  # the ego and one other vehicle; the third row is absent
        >>> filled = obs.clone()
        >>> filled[2, 1:] = 0.7  # absent rows may hold anything
        >>> torch.allclose(net(obs.flatten()), net(filled.flatten()))
        True
    """

    def __init__(
        self,
        n_features: int,
        out: int,
        embed_sizes: Sequence[int],
        heads: int,
        depth: int,
        hidden_sizes: Sequence[int],
        activation: str,
        obs_norm: bool = False,
        closing: bool = False,
    ) -> None:
        super().__init__()
        self.n_features, self.closing = n_features, closing
        width, act = embed_sizes[-1], ACTIVATIONS[activation]
        row_width = n_features + int(closing)
        self.norm = RunningNorm(row_width) if obs_norm else None
        self.embed = MLP(
            in_features=row_width,
            out_features=width,
            num_cells=list(embed_sizes[:-1]),
            activation_class=act,
            activate_last_layer=True,
        )
        self.attention = nn.ModuleList(nn.MultiheadAttention(width, heads, batch_first=True) for _ in range(depth))
        self.head = MLP(in_features=width, out_features=out, num_cells=list(hidden_sizes), activation_class=act)

    def rows(self, observation: torch.Tensor) -> torch.Tensor:
        """``[N, V, F]``: the vehicle rows of flat observations ``[..., V n_features]``, with the closing rate
        appended if ``closing``; what the normalisation's statistics and the embedding see."""
        rows = observation.reshape(-1, observation.shape[-1] // self.n_features, self.n_features)
        return torch.cat([rows, closing_rate(rows)], dim=-1) if self.closing else rows

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        batch = observation.shape[:-1]
        rows = self.rows(observation)
        absent = rows[..., 0] < 0.5
        absent[:, 0] = False  # the ego is always a key, so no row of the softmax is empty
        if self.norm is not None:
            rows = self.norm(rows)
        keys = self.embed(rows)
        query = keys[:, :1]
        for layer in self.attention:
            attended, _ = layer(query, keys, keys, key_padding_mask=absent, need_weights=False)
            query = query + attended
        return self.head(query.squeeze(1)).reshape(*batch, -1)


def model_keys(model: Any) -> dict[str, Any]:
    """A model config (the schema's dataclass or a saved mapping) as a plain dict, the MLP's keys filled in."""
    keys = dict(model) if isinstance(model, Mapping) else dict(vars(model))
    return {**OLD_MODEL, "obs_norm": False, "closing": False, **keys}


def network(obs_dim: int, out: int, model: Any) -> nn.Module:
    """The ``model`` config's encoder from a flat observation of ``obs_dim`` values to ``out`` values."""
    keys = model_keys(model)
    act = ACTIVATIONS[keys["activation"]]
    if keys["name"] == "attention":
        return EgoAttention(
            len(FEATURES), out, keys["embed_sizes"], keys["heads"], keys["depth"], keys["hidden_sizes"],
            keys["activation"], keys["obs_norm"], keys["closing"],
        )  # fmt: skip
    net = MLP(in_features=obs_dim, out_features=out, num_cells=list(keys["hidden_sizes"]), activation_class=act)
    return nn.Sequential(RunningNorm(obs_dim), net) if keys["obs_norm"] else net


def norms(*modules: nn.Module) -> list[RunningNorm]:
    """The :class:`RunningNorm` layers inside ``modules``."""
    return [layer for module in modules for layer in module.modules() if isinstance(layer, RunningNorm)]


def update_norms(modules: Sequence[nn.Module], observation: torch.Tensor) -> None:
    """Shows flat observations to every :class:`RunningNorm` inside ``modules``, as each sees its input: an
    MLP's the flat observation, an :class:`EgoAttention`'s its vehicle rows (closing rates included)."""
    attention = [layer for module in modules for layer in module.modules() if isinstance(layer, EgoAttention)]
    inside = {id(layer.norm) for layer in attention}
    for layer in attention:
        if layer.norm is not None:
            layer.norm.update(layer.rows(observation))
    for norm in norms(*modules):
        if id(norm) not in inside:
            norm.update(observation)


def make_actor(obs_dim: int, n_actions: int, model: Any) -> ProbabilisticActor:
    """A categorical policy: observation -> the ``model`` config's network -> logits -> an action index."""
    return ProbabilisticActor(
        TensorDictModule(network(obs_dim, n_actions, model), in_keys=["observation"], out_keys=["logits"]),
        in_keys=["logits"],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
    )


def make_critic(obs_dim: int, model: Any, out_key: str = "state_value") -> ValueOperator:
    """A state-value network: observation -> ``out_key`` (``state_value``; the cost critic: ``cost_value``)."""
    return ValueOperator(network(obs_dim, 1, model), in_keys=["observation"], out_keys=[out_key])


def policy_logits(actor: ProbabilisticActor, data: Any) -> torch.Tensor:
    """The actor's logits on the observations of ``data`` (a tensordict), without sampling an action."""
    return actor.module[0](data.select("observation").clone())["logits"]
