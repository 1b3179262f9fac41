"""Numerical guards: a NaN or inf in the PPO loss, the parameters or the policy's outputs is a
:class:`~safedrive.common.errors.NonFiniteError`, which stops the run before its next checkpoint."""

from __future__ import annotations

import re
from collections.abc import Iterator

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.objectives import ClipPPOLoss

from safedrive.common.errors import NonFiniteError
from safedrive.common.metric_names import LOSS_METRICS


def loss_parts(losses: TensorDictBase) -> str:
    return ", ".join(f"{LOSS_METRICS[k]}={float(losses[k].detach()):.4g}" for k in LOSS_METRICS if k in losses)


# torch's refusals to sample from a distribution whose parameters overflowed.
NON_FINITE = re.compile(r"contains either `inf`, `nan`|found invalid values|\b(nan|inf)\b")


def non_finite(error: Exception) -> NonFiniteError | None:
    """``error`` as a non-finite error, if torch raised it because the policy's outputs are NaN or inf."""
    first = str(error).strip().splitlines()[0] if str(error).strip() else ""
    if isinstance(error, (RuntimeError, ValueError)) and NON_FINITE.search(first):
        return NonFiniteError(f"the policy's outputs are not finite ({first})")
    return None


def compute_losses(loss_module: ClipPPOLoss, batch: TensorDictBase) -> TensorDictBase:
    """The PPO losses; a policy whose outputs overflowed (torch refuses to sample it) is a non-finite error."""
    try:
        return loss_module(batch)
    except (RuntimeError, ValueError) as error:
        raise (non_finite(error) or error) from None


def collected(collector: Collector | MultiSyncCollector) -> Iterator[TensorDictBase]:
    """The collector's batches; a policy that samples from NaN or inf outputs is a non-finite error."""
    batches = iter(collector)
    while True:
        try:
            data = next(batches)
        except StopIteration:
            return
        except (RuntimeError, ValueError) as error:
            raise (non_finite(error) or error) from None
        yield data


def check_loss(loss: torch.Tensor, losses: TensorDictBase) -> None:
    """A minibatch's total loss must be finite before it is backpropagated."""
    if not torch.isfinite(loss):
        raise NonFiniteError(f"the PPO loss is not finite: {float(loss.detach())} ({loss_parts(losses)})")


def check_finite(loss_module: ClipPPOLoss, sample: TensorDictBase) -> None:
    """After an update: finite parameters, and a finite loss on a sample (weights can be finite, outputs not).

    The sample's loss runs eagerly: under ``no_grad`` a compiled loss (``ppo.compile``) would compile a second
    graph, once per run, for one call per batch.
    """
    broken = [name for name, p in loss_module.named_parameters() if not torch.isfinite(p).all()]
    if broken:
        raise NonFiniteError(f"the parameters {', '.join(broken[:3])} became non-finite")
    with torch.no_grad(), torch.compiler.set_stance("force_eager"):
        losses = compute_losses(loss_module, sample)
    if not all(torch.isfinite(losses[key]).all() for key in ("loss_objective", "loss_critic")):
        raise NonFiniteError(f"after the update the PPO loss is not finite ({loss_parts(losses)})")
