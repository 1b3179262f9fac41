"""The PPO agent's update: ``ppo.compile`` trains as the eager loss does."""

from __future__ import annotations

from functools import partial
from typing import Any

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDictBase

from safedrive.config.cli import composed
from safedrive.config.schema import check_config
from safedrive.config.variants import build_agent, build_transforms
from safedrive.envs.factory import make_env
from safedrive.training.trainer import env_shapes, make_collector

SMALL = ["backend.num_envs=8", "ppo.frames_per_batch=128", "ppo.minibatch_size=32", "ppo.num_epochs=2"]


def agent_and_batch(
    variant: str, compile_loss: bool, batch: bool = False, more: tuple[str, ...] = ()
) -> tuple[Any, TensorDictBase | None]:
    """A built agent of ``variant`` (8 envs, 128 frames per batch, ``more`` overrides) and, with ``batch``, the first
    batch of its run's collector."""
    run = check_config(composed([f"variant={variant}", f"ppo.compile={compile_loss}", *SMALL, *more]))
    config = OmegaConf.to_container(OmegaConf.structured(run), resolve=True)
    env_fn = partial(make_env, config["env"], run.backend, build_transforms(config["variant"]))
    torch.manual_seed(0)
    agent = build_agent(config["variant"])
    agent.build(*env_shapes(env_fn), run.ppo, run.model, torch.device("cpu"))
    if not batch:
        return agent, None
    collector = make_collector(env_fn, agent.actor, run, torch.device("cpu"), 0)
    data = next(iter(collector))
    collector.shutdown()
    return agent, data


@pytest.mark.slow
def test_the_compiled_loss_updates_the_weights_as_the_eager_one():
    """One compile (about 20 s cold on 2 cores), so the baseline agent only: the lagrangian one shares its loss.

    The update compiles one graph: a second one (the check after the update runs without gradients) is an error.
    """
    eager, data = agent_and_batch("baseline", False, batch=True)
    compiled, _ = agent_and_batch("baseline", True)
    assert compiled.loss_module._compiled_call_impl is not None
    assert eager.loss_module._compiled_call_impl is None
    before = [p.detach().clone() for p in eager.loss_module.parameters()]
    metrics = {}
    for name, agent in (("eager", eager), ("compiled", compiled)):
        torch.manual_seed(1)  # the same minibatch order
        with torch._dynamo.config.patch(error_on_recompile=True):
            metrics[name] = agent.update(data.clone())
    pairs = list(zip(eager.loss_module.parameters(), compiled.loss_module.parameters(), strict=True))
    assert max((a - b).abs().max().item() for a, b in pairs) < 1e-5
    assert max((a - b).abs().max().item() for a, (b, _) in zip(before, pairs, strict=True)) > 1e-4  # it trained
    assert metrics["compiled"].keys() == metrics["eager"].keys()
    for key, value in metrics["eager"].items():
        assert metrics["compiled"][key] == pytest.approx(value, rel=1e-4, abs=1e-6), key
