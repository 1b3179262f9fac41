"""The shared parts of the layout: the backend registry and its protocol, the one validation system, the variant
builder, and the light modules that checking a command line and reading results import."""

from __future__ import annotations

import ast
import functools
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

import safedrive.policies.rule
from safedrive.agents.lagrangian import LagrangianAgent
from safedrive.agents.multiplier import Lagrange
from safedrive.common.errors import ConfigError
from safedrive.common.rules import check_table
from safedrive.config.variants import check_variant
from safedrive.envs import backends
from safedrive.envs.backend import Backend, backend_class, registry, resource_keys
from safedrive.envs.highway import ACTION_NAMES, META_ACTIONS
from tests.conftest import compose_cfg, variant_road
from transforms import RewardBlend, SafetyTerminate
from transforms.args import ArgumentError, Number


def test_the_registry_holds_each_public_module_of_the_backends_package():
    modules = sorted(
        p.stem for p in backends.__path__ and __import__("pathlib").Path(backends.__path__[0]).glob("*.py")
    )
    assert sorted(registry()) == [m for m in modules if not m.startswith("_")] == ["envpool", "gym"]
    assert resource_keys() == ("backend.num_threads",)


@pytest.mark.parametrize("name", list(registry()))
def test_every_backend_has_the_protocols_members(name):
    cls = backend_class(name)
    members = [m for m in vars(Backend) if not m.startswith("_")] + list(Backend.__annotations__)
    assert all(hasattr(cls, member) for member in members), [m for m in members if not hasattr(cls, m)]
    backend = cls.evaluation(8)
    assert backend.name == name and backend.batch[1] in (1, 8) and backend.capped(1).batch == backend.batch


def test_an_unknown_backend_is_one_line():
    with pytest.raises(ConfigError, match=r"^backend.name='carla' is not allowed; backend.name must be one of "):
        backend_class("carla")


def test_the_schema_the_transforms_and_the_multiplier_word_a_refusal_alike():
    """One system: the same rule gives the same sentence, named by each layer's key."""
    rule = Number(0, 1, low_open=True)
    with pytest.raises(ConfigError) as schema_error:
        check_table({"gamma": 1.5}, "ppo", {"gamma": rule})
    assert str(schema_error.value) == "ppo.gamma=1.5 is not allowed; ppo.gamma must be in (0, 1]"
    with pytest.raises(ArgumentError) as agent_error:
        LagrangianAgent(0.1, cost_gamma=1.5, cost_lambda=0.95, multiplier={})
    assert str(agent_error.value) == "cost_gamma=1.5 is not allowed; cost_gamma must be in (0, 1]"
    with pytest.raises(ArgumentError) as blend_error:
        RewardBlend(alpha=1.0, collision_penalty=3.0, deviation_penalty=1.0)
    assert str(blend_error.value) == "alpha=1.0 is not allowed; alpha must be in [0, 1)"
    with pytest.raises(ArgumentError, match=r"^ema_alpha=0 is not allowed; ema_alpha must be in \(0, 1\]$"):
        Lagrange(0.1, "pid", ema_alpha=0)
    with pytest.raises(ArgumentError, match=r"^max_deviations=0 is not allowed; .* or null to disable$"):
        SafetyTerminate(max_collisions=1, max_deviations=0)


def test_a_discount_of_exactly_one_is_allowed():
    agent = LagrangianAgent(0.1, cost_gamma=1.0, cost_lambda=1.0, multiplier={"max": 2})
    assert (agent.cost_gamma, agent.cost_lambda, agent.lagrange.max) == (1.0, 1.0, 2.0)


def test_a_nested_node_is_built_once_per_check(monkeypatch):
    built = []
    original = safedrive.policies.rule.TTCShield.__init__

    @functools.wraps(original)
    def counting(self, *args, **kwargs):
        built.append(kwargs)
        original(self, *args, **kwargs)

    monkeypatch.setattr(safedrive.policies.rule.TTCShield, "__init__", counting)
    variant = compose_cfg("variant=shield").variant
    check_variant(variant.transforms, variant.agent)
    assert len(built) == 1


def test_the_meta_action_names_follow_highway_envs_order():
    from highway_env.envs.common.action import DiscreteMetaAction

    assert tuple(DiscreteMetaAction.ACTIONS_ALL.values()) == ACTION_NAMES
    assert META_ACTIONS == {"left": 0, "idle": 1, "right": 2, "faster": 3, "slower": 4}


@pytest.mark.slow
def test_the_package_inits_the_registry_and_the_rules_load_no_torch():
    code = (
        "import sys, safedrive.config.cli, safedrive.envs.backend as b, safedrive.agents, safedrive.training, "
        "safedrive.policies, safedrive.analysis, safedrive.envs.highway, transforms.args\n"
        "b.registry()\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'torchrl', 'envpool')))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    assert result.stdout.strip() == "[]"


VARIANTS = sorted(path.stem for path in (Path(__file__).parents[1] / "conf" / "variant").glob("*.yaml"))


@pytest.mark.parametrize("backend", ["envpool", "gym"])
@pytest.mark.parametrize("variant", VARIANTS)
def test_each_variant_builds_and_steps_with_every_backend(variant, backend):
    """Each variant's env (its transforms on the backend's env) and agent are built from the checked config; the
    agent's collector policy acts on the env for 3 steps, and the actions it gives are the env's."""
    import torch

    from safedrive.config.schema import check_config
    from safedrive.config.variants import build_agent, build_transforms
    from safedrive.envs.factory import make_env

    road = variant_road(variant, backend)
    if road is None:
        pytest.skip(f"variant={variant} drives a road that backend={backend} lacks (tests/test_config.py refuses it)")
    highway = [] if road else ["env.id=highway-fast-v0"]
    extra = [*road, *highway, "backend.num_workers=1"] if backend == "gym" else ["backend.num_envs=2"]
    cfg = compose_cfg(f"variant={variant}", f"backend={backend}", "env.config.duration=5", *extra)
    run = check_config(cfg)
    assert run.backend.name == backend
    variant_cfg = OmegaConf.to_container(cfg.variant, resolve=True)
    env = make_env(OmegaConf.to_container(cfg.env, resolve=True), run.backend, build_transforms(variant_cfg))
    try:
        agent = build_agent(variant_cfg)
        n_actions = env.action_spec.space.n
        agent.build(env.observation_spec["observation"].shape[-1], n_actions, run.ppo, run.model, torch.device("cpu"))
        rollout = env.rollout(3, agent.collector_policy, break_when_any_done=False)
    finally:
        env.close()
    assert rollout.shape[-1] == 3 and rollout["action"].min() >= 0 and rollout["action"].max() < n_actions
    assert {"reward", "done", "collision", "deviation"} <= set(rollout["next"].keys())


def test_no_command_imports_another():
    """The top-level modules are the commands; what two of them share lives in a sub-package."""
    package = Path(safedrive.policies.rule.__file__).parents[1]
    commands = {p.stem for p in package.glob("*.py") if p.stem != "__init__"}
    assert {"train", "evaluate", "report", "frontier"} <= commands
    found = []
    for name in sorted(commands):
        for node in ast.walk(ast.parse((package / f"{name}.py").read_text())):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                targets = [f"{base}.{alias.name}" for alias in node.names] if base == "safedrive" else [base]
            else:
                continue
            found += [(name, t) for t in targets if t.split(".")[:2] in [["safedrive", c] for c in commands]]
    assert found == []


LAYERS = ("transforms", "common", "envs", "config", "models", "policies", "agents", "training", "analysis", "tuning")


def layer_of(module: str) -> int | None:
    """The layer of a module name (the commands, ``safedrive.<command>``, on top); None outside the project."""
    parts = module.split(".")
    if parts[0] == "transforms":
        return 0
    if parts[0] != "safedrive":
        return None
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else len(LAYERS)


def test_imports_run_one_way_down_the_layers():
    """docs/layout.md's layering: every import of a module, at its top or in a function, is of its own layer or a
    lower one."""
    root = Path(safedrive.policies.rule.__file__).parents[2]
    against = []
    for path in sorted([*(root / "safedrive").rglob("*.py"), *(root / "transforms").rglob("*.py")]):
        module = ".".join(path.relative_to(root).with_suffix("").parts).removesuffix(".__init__")
        own = layer_of(module)
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                names = [alias.name for alias in node.names] if isinstance(node, ast.Import) else []
            against += [f"{module} imports {name}" for name in names if (layer_of(name) or 0) > own]
    assert against == []
    assert layer_of("safedrive.train") == len(LAYERS) and layer_of("safedrive.common.errors") == 1
