"""A run's saved config (``config.yaml``, and the copy in its checkpoint), read back as today's safedrive reads it.

Runs written before safedrive's modules moved into sub-packages name their agent and their shield's rule by the
old module paths; runs written before ``model.name`` have a model node of the MLP's keys only, runs written
before ``ppo.lr_schedule`` trained at a constant rate, and runs written before ``model.closing``,
``ppo.lr_frames``, a kickstart agent's ``aggregate``, ``kl_hold_frames``, ``kl_floor``, ``corrections``,
``swerve_weight`` and ``refit``, ``env.charge_lane_changes`` and ``seed_blocks`` trained without them; and runs
written before the kickstart agent's retired keys (``balance``, ``corrections``, ``corrections_coeff``,
``swerve_weight``, ``kl_floor_scope``, and the teacher's ``first`` and ``escape_ttc``) name them.
:func:`upgrade` maps those ``_target_`` paths to today's, fills in the missing keys as those runs had them and
drops a retired key where it holds the value that changed nothing, so that old runs still evaluate, resume and
report; every reader of a saved config goes through it. A run that set a retired key otherwise keeps it, and the
agent refuses it by name.

>>> upgrade({"variant": {"agent": {"_target_": "safedrive.lagrangian.LagrangianAgent", "cost_limit": 0.1}}})
{'variant': {'agent': {'_target_': 'safedrive.agents.lagrangian.LagrangianAgent', 'cost_limit': 0.1}}}
>>> upgrade({"model": {"hidden_sizes": [128, 64], "activation": "relu", "obs_norm": False}})["model"]["name"]
'mlp'
>>> upgrade({"ppo": {"lr": 0.001}})["ppo"]
{'lr': 0.001, 'lr_schedule': 'constant', 'lr_final': 0.0, 'lr_frames': None}
>>> upgrade({"model": {"name": "attention", "heads": 2}})["model"]
{'closing': False, 'name': 'attention', 'heads': 2}
>>> kickstart = {"_target_": "safedrive.agents.kickstart.KickstartAgent"}
>>> sorted(upgrade({"variant": {"agent": kickstart}})["variant"]["agent"].items())  # doctest: +ELLIPSIS
[('_target_', ...), ('aggregate', None), ('kl_floor', 0.0), ('kl_hold_frames', 0), ('refit', None)]
>>> sorted(upgrade({"variant": {"agent": {**kickstart, "balance": False, "swerve_weight": 3.0}}})["variant"]["agent"])
['_target_', 'aggregate', 'kl_floor', 'kl_hold_frames', 'refit', 'swerve_weight']
>>> teacher = {"constant": "slower", "first": "left", "escape_ttc": None, "last_ttc": 1.5}
>>> upgrade({"variant": {"agent": {**kickstart, "teacher": teacher}}})["variant"]["agent"]["teacher"]
{'constant': 'slower', 'last_ttc': 1.5}
>>> upgrade({"env": {"id": "highway-v0"}})["env"]
{'charge_lane_changes': False, 'id': 'highway-v0'}
>>> upgrade({"seed": 1})
{'seed_blocks': False, 'seed': 1}
>>> flat({"ppo": {"lr": 0.001, "gamma": 0.98}, "seed": 1})
{'ppo.lr': 0.001, 'ppo.gamma': 0.98, 'seed': 1}
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

# Module paths of the flat layout -> today's, for the classes that configs name with ``_target_``.
MOVED = {
    "safedrive.agent.": "safedrive.agents.ppo.",
    "safedrive.lagrangian.": "safedrive.agents.lagrangian.",
    "safedrive.rule.": "safedrive.policies.rule.",
}

# The keys a model node gained with ``model.name``, as an MLP (every model before them) has them.
OLD_MODEL = {"name": "mlp", "embed_sizes": [], "heads": 0, "depth": 0}

# The keys the ppo node gained with the learning-rate schedule, as every run before them trained: constant.
OLD_PPO = {"lr_schedule": "constant", "lr_final": 0.0}

# Keys added later with a default that is how every run before them trained: the attention's closing-rate
# feature (off), the kickstart agents' aggregated dataset (none), teacher-term hold (0 frames), floor (0, on all
# states), hindsight corrections (none) and swerve weight (1), and the lane-change charge (off).
OLD_MODEL_CLOSING = {"closing": False}
OLD_KICKSTART = {"aggregate": None, "kl_hold_frames": 0, "kl_floor": 0.0, "refit": None}
# The kickstart agents' retired keys, each with the value at which it changed nothing.
RETIRED_KICKSTART = {
    "balance": False,
    "kl_floor_scope": "all",
    "corrections": None,
    "corrections_coeff": 1.0,
    "swerve_weight": 1.0,
}
RETIRED_TEACHER = {"first": "left", "escape_ttc": None}  # a teacher's retired keys, at their no-op values
OLD_ENV = {"charge_lane_changes": False}
OLD_PPO_FRAMES = {"lr_frames": None}  # the schedule over the run's own frames
OLD_TOP = {"seed_blocks": False}  # the training envs seeded with seed + frames
KICKSTART_AGENTS = ("safedrive.agents.kickstart.", "safedrive.agents.kickstart_lagrangian.")


def upgrade(config: Any) -> Any:
    """A plain saved config (nested dicts and lists) with every moved ``_target_`` path replaced by today's, a
    model node that predates ``model.name`` completed with the MLP's keys, a ppo node that predates
    ``ppo.lr_schedule`` with a constant rate, and the keys added since with how runs before them trained
    (``model.closing`` false, a kickstart agent's ``aggregate`` null, ``kl_hold_frames`` 0 and ``kl_floor`` 0,
    ``env.charge_lane_changes`` false, ``seed_blocks`` false)."""
    config = _targets(config)
    if isinstance(config, Mapping) and isinstance(config.get("model"), Mapping) and "name" not in config["model"]:
        config = {**config, "model": {**config["model"], **OLD_MODEL}}
    if isinstance(config, Mapping) and isinstance(config.get("ppo"), Mapping) and "lr_schedule" not in config["ppo"]:
        config = {**config, "ppo": {**config["ppo"], **OLD_PPO}}
    if isinstance(config, Mapping) and isinstance(config.get("ppo"), Mapping):
        config = {**config, "ppo": {**config["ppo"], **OLD_PPO_FRAMES, **config["ppo"]}}
    if isinstance(config, Mapping) and isinstance(config.get("model"), Mapping):
        config = {**config, "model": {**OLD_MODEL_CLOSING, **config["model"]}}
    if isinstance(config, Mapping) and isinstance(config.get("env"), Mapping):
        config = {**config, "env": {**OLD_ENV, **config["env"]}}
    if isinstance(config, Mapping) and "seed" in config:  # a whole run's config
        config = {**OLD_TOP, **config}
    return _old_agent(config)


def _old_agent(config: Any) -> Any:
    """A kickstart agent node saved before ``aggregate``, ``kl_hold_frames`` or ``kl_floor`` existed, completed
    as it trained (:data:`OLD_KICKSTART`); its retired keys, and its teacher's, dropped where they held their no-op
    values (:data:`RETIRED_KICKSTART`, :data:`RETIRED_TEACHER`)."""
    variant = config.get("variant") if isinstance(config, Mapping) else None
    agent = variant.get("agent") if isinstance(variant, Mapping) else None
    if not (isinstance(agent, Mapping) and str(agent.get("_target_", "")).startswith(KICKSTART_AGENTS)):
        return config
    kept = _without_retired(agent, RETIRED_KICKSTART)
    if isinstance(kept.get("teacher"), Mapping):
        kept["teacher"] = _without_retired(kept["teacher"], RETIRED_TEACHER)
    return {**config, "variant": {**variant, "agent": {**OLD_KICKSTART, **kept}}}


def _without_retired(node: Mapping[str, Any], retired: Mapping[str, Any]) -> dict[str, Any]:
    return {key: value for key, value in node.items() if key not in retired or retired[key] != value}


def _targets(node: Any) -> Any:
    if isinstance(node, Mapping):
        return {key: _moved(value) if key == "_target_" else _targets(value) for key, value in node.items()}
    if isinstance(node, list):
        return [_targets(item) for item in node]
    return node


def _moved(target: Any) -> Any:
    for old, new in MOVED.items():
        if isinstance(target, str) and target.startswith(old):
            return new + target[len(old) :]
    return target


def load_saved(path: Path) -> DictConfig:
    """A saved ``config.yaml`` (a file, or the run directory that holds it), upgraded."""
    path = path / "config.yaml" if path.is_dir() else path
    return OmegaConf.create(upgrade(OmegaConf.to_container(OmegaConf.load(path))))


def flat(node: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested config as ``{"dotted.key": value}``."""
    out: dict[str, Any] = {}
    for key, value in node.items():
        if isinstance(value, Mapping):
            out |= flat(value, f"{prefix}{key}.")
        else:
            out[f"{prefix}{key}"] = value
    return out
