"""Evaluation: N episodes of a policy on the plain task, every metric with a 95% confidence interval.

The command is :mod:`safedrive.evaluate`; the trainer calls :func:`evaluate_run` when ``final_eval.episodes`` asks
for an evaluation at the end of training (the objectives of a tuning study).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.envs import ExplorationType

from safedrive.analysis.attribution import CRASH_CLASSES, action_shares, attribute_crashes, crash_shares
from safedrive.analysis.episodes import run_episodes
from safedrive.analysis.stats import Interval, mean_ci, ratio_ci, wilson_ci
from safedrive.analysis.video import log_videos_to_wandb, record_videos
from safedrive.common.errors import ConfigError
from safedrive.common.metric_names import EVAL_METRICS as METRICS
from safedrive.common.metric_names import FINAL_EVAL, ROAD_METRICS
from safedrive.config.checkpoint import CHECKPOINT, load_checkpoint
from safedrive.config.cli import composed
from safedrive.config.variants import build_transforms
from safedrive.envs.backend import Backend, backend_class
from safedrive.envs.factory import make_env
from safedrive.envs.highway import ACTION_NAMES, ARRIVING_ROADS, META_ACTIONS, STRAIGHT_ROADS, action_names
from safedrive.policies.gap import GapRule
from safedrive.policies.reference import ConstantPolicy, load_actor, policy_shape
from safedrive.policies.rule import rule_actor
from safedrive.policies.teacher import Teacher
from safedrive.training.snapshots import run_label

DEFAULT_SEED = 12345
DEFAULT_ENVS = 10
DEFAULT_BACKEND = "envpool"  # its results are eval.json; another backend's are eval_<name>.json


@dataclass
class EvalSetup:
    """What an evaluation runs: ``episodes`` per run on ``backend`` (``num_envs`` side by side), seeded with
    ``seed``; the sampling policy if ``stochastic``; the agent without its shield if ``bare``; ``video`` episodes to
    mp4; ``name`` the result file (default: :func:`result_name`)."""

    episodes: int = 100
    backend: str = DEFAULT_BACKEND
    num_envs: int = DEFAULT_ENVS
    seed: int = DEFAULT_SEED
    stochastic: bool = False
    bare: bool = False
    video: int = 0
    name: str | None = None
    ttc: float = 8.0
    constant: str | None = None
    change_ttc: float | None = None
    last_ttc: float | None = None
    shield: bool = False
    env: str = "highway"


def eval_backend(name: str, num_envs: int) -> Backend:
    """The evaluation's backend: one highway-env env (gym), or ``num_envs`` EnvPool envs on up to 2 threads."""
    return backend_class(name).evaluation(num_envs)


def episode_columns(last: TensorDictBase) -> dict[str, np.ndarray]:
    """Per-episode statistics from the last step of each episode."""

    def column(key: str) -> np.ndarray:
        return last[key].reshape(-1).to(torch.float64).numpy()

    return {
        "env_return": column("episode_env_reward"),
        "episode_length": column("step_count"),
        "collisions": column("episode_collision"),
        "deviations": column("episode_deviation"),
        "speed_sum": column("episode_speed"),
    }


def summarize(episodes: dict[str, np.ndarray], policy_frequency: float) -> dict[str, Interval]:
    n = episodes["episode_length"].size
    distance = episodes["speed_sum"] / policy_frequency
    per_100km = ratio_ci(episodes["collisions"], distance / 1e5)
    return {
        "env_return": mean_ci(episodes["env_return"]),
        "episode_length": mean_ci(episodes["episode_length"]),
        "collision_rate": wilson_ci(int((episodes["collisions"] > 0).sum()), n),
        "deviation_rate": wilson_ci(int((episodes["deviations"] > 0).sum()), n),
        "mean_speed": mean_ci(episodes["speed_sum"] / episodes["episode_length"]),
        "distance": mean_ci(distance),
        "collisions_per_100km": per_100km,
    }


def arrival(last: TensorDictBase, episodes: dict[str, np.ndarray], policy_frequency: float) -> dict[str, Interval]:
    """On a road whose episode ends at the destination: the share of episodes that arrive (ended by termination with
    no collision and no deviation), the time the arriving ones take (s), and the collisions per 100 episodes (per
    100 crossings: distance means little on a 100 m route)."""
    terminated = last["terminated"].reshape(-1).numpy()
    arrived = terminated & (episodes["collisions"] == 0) & (episodes["deviations"] == 0)
    times = episodes["episode_length"][arrived] / policy_frequency
    nan = float("nan")
    return {
        "arrival_rate": wilson_ci(int(arrived.sum()), arrived.size),
        "time_to_arrive": mean_ci(times) if times.size > 1 else (float(times.mean()) if times.size else nan, nan, nan),
        "collisions_per_100_episodes": tuple(100 * value for value in mean_ci(episodes["collisions"])),
    }


def deployed_transforms(variant: dict[str, Any], bare: bool) -> list[Any]:
    """The variant's transforms that act in deployment (a shield: ``acts_in_deployment``); none if ``bare``."""
    if bare:
        return []
    return [transform for transform in build_transforms(variant) if getattr(transform, "acts_in_deployment", False)]


def measure(
    env_cfg: dict[str, Any],
    policy: Any,
    args: EvalSetup,
    transforms: Sequence[Any] = (),
    desc: str | None = None,
) -> dict[str, Any]:
    """``args.episodes`` episodes of ``policy`` on the plain task (with the deployed ``transforms`` only, e.g.
    a shield): metrics, crash attribution, action shares and the shield's share of steps. ``desc`` names the
    progress bar."""
    backend = eval_backend(args.backend, args.num_envs)
    num_envs = backend.batch[1]
    env_fn = partial(make_env, env_cfg, backend, transforms)
    exploration = ExplorationType.RANDOM if args.stochastic else ExplorationType.DETERMINISTIC
    last, steps = run_episodes(env_fn, policy, args.episodes, num_envs, args.seed, exploration, desc)
    actions = steps["action"].reshape(-1)
    shielded = steps.get(("next", "shielded"), None)
    episodes = episode_columns(last)
    crashed = last["episode_collision"].reshape(-1) > 0
    lanes = int(env_cfg["config"].get("lanes_count", 4))
    straight, frequency = env_cfg["id"] in STRAIGHT_ROADS, float(env_cfg["config"].get("policy_frequency", 1))
    labels = attribute_crashes(last["observation"][crashed], lanes) if straight else ["unknown"] * int(crashed.sum())
    crashes = crash_shares(labels) if crashed.any() else {}
    metrics = summarize(episodes, frequency)
    if env_cfg["id"] in ARRIVING_ROADS:
        metrics |= arrival(last, episodes, frequency)
    names = action_names(env_cfg["config"].get("action"))
    return {
        "eval_seed": args.seed,
        "episodes": args.episodes,
        "backend": args.backend,
        "num_envs": num_envs,
        "policy": "stochastic" if args.stochastic else "deterministic",
        "confidence": 0.95,
        "metrics": {name: dict(zip(("mean", "low", "high"), value, strict=True)) for name, value in metrics.items()},
        "crashes": int(crashed.sum()),
        "crash_attribution": crashes,
        "action_shares": dict(zip(names, action_shares(actions, len(names)), strict=True)),
        "shielded_share": None if shielded is None else float(shielded.to(torch.float64).mean()),
        "per_episode": {name: values.tolist() for name, values in episodes.items()},
    }


def result_name(backend: str, stochastic: bool, bare: bool = False, video: bool = False) -> str:
    """``eval.json``; ``eval_stochastic.json`` for the sampling policy; ``eval_<backend>*.json`` on a backend other
    than the default (``eval_gym.json``); ``eval_bare*.json`` for the agent without its shield; ``eval*_video.json``
    for an evaluation that records videos (a short one, kept apart from the full evaluation).

    Examples:
        >>> result_name("envpool", False), result_name("gym", True, bare=True), result_name("gym", False, video=True)
        ('eval.json', 'eval_bare_gym_stochastic.json', 'eval_gym_video.json')
    """
    on = "" if backend == DEFAULT_BACKEND else f"_{backend}"
    parts = ("_bare" if bare else "", on, "_stochastic" if stochastic else "", "_video" if video else "")
    return "eval" + "".join(parts) + ".json"


def setup_name(args: EvalSetup) -> str:
    """The result file of an evaluation ``args``: its ``name``, or :func:`result_name`'s."""
    return args.name or result_name(args.backend, args.stochastic, args.bare, bool(args.video))


def write_result(out_dir: Path, result: dict[str, Any], name: str) -> None:
    tmp = out_dir / f".{name}.tmp"
    tmp.write_text(json.dumps(result, indent=1))
    tmp.replace(out_dir / name)


def fuller(path: Path, episodes: int) -> int | None:
    """The episodes of the result at ``path`` where it holds more than ``episodes`` (one that a new evaluation of
    ``episodes`` would replace), else None."""
    try:
        held = int(json.loads(path.read_text())["episodes"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return held if held > episodes else None


def evaluate_run(run_dir: Path, args: EvalSetup) -> dict[str, Any]:
    """Evaluates one run directory's final policy and writes its ``eval.json``; returns what it wrote."""
    state = load_checkpoint(run_dir / CHECKPOINT)
    cfg = state["config"]
    probe = make_env(cfg["env"], eval_backend(args.backend, 1))
    obs_dim, n_actions = probe.observation_spec["observation"].shape[-1], probe.action_spec.space.n
    probe.close()
    if policy_shape(state) != (obs_dim, n_actions):
        raise ConfigError(
            f"{run_dir}: the policy takes {policy_shape(state)[0]} observations and {policy_shape(state)[1]} actions,"
            f" the env of its config gives {obs_dim} and {n_actions}: an incompatible config"
        )
    actor = load_actor(state, obs_dim, n_actions)
    meta = {
        "run": str(run_dir),
        "variant": cfg["variant"]["name"],
        "train_seed": cfg["seed"],
        "frames": state["frames"],
        "bare": args.bare,
    }
    transforms = deployed_transforms(cfg["variant"], args.bare)
    result = meta | measure(cfg["env"], actor, args, transforms, f"{run_label(run_dir)} ({args.backend})")
    if args.video:
        videos = record_videos(cfg, actor, args.video, args.seed, run_dir / "videos", args.stochastic)
        result["videos"] = [str(path) for path in videos]
        if cfg["logger"].get("wandb"):
            log_videos_to_wandb(run_dir, videos, result["metrics"], step=state["frames"])
    write_result(run_dir, result, setup_name(args))
    return result


# The roads with a rule and a shield of their own (the variant whose shield node holds them); the straight roads'
# are the TTC rule's and variant=shield's.
ROAD_SHIELDS = {"intersection-v0": "gap_shield"}


def evaluate_rule(out_dir: Path, args: EvalSetup) -> dict[str, Any]:
    """A reference policy on the default env config, into ``out_dir/eval.json``: the hand-written rule
    (:mod:`safedrive.policies.rule`; at the crossing the gap rule, :mod:`safedrive.policies.gap`), or with
    ``--constant`` one meta-action throughout (with ``--change-ttc``, changing lanes where the rule at that threshold
    would: :class:`~safedrive.policies.teacher.Teacher`); with ``--shield``, behind the road's shield variant's shield
    (``conf/variant/shield.yaml``, ``gap_shield.yaml``)."""
    road = OmegaConf.to_container(composed(["backend=gym", f"env={args.env}"]).env, resolve=True)
    check_rule_road(road["id"], args)
    names = action_names(road["config"].get("action"))
    if args.constant is not None and ACTION_NAMES[META_ACTIONS[args.constant]] not in names:
        raise ConfigError(f"--constant={args.constant} is not an action of {road['id']}: {', '.join(names)}")
    backend_class(args.backend).evaluation(1).check_env(road["id"], road["config"])
    shield_variant = ROAD_SHIELDS.get(road["id"], "shield")
    ruled = args.constant is None or args.shield or args.change_ttc is not None
    variant = f"variant={shield_variant}" if ruled else "variant=baseline"  # the shield's node holds the road's keys
    cfg = OmegaConf.to_container(composed(["backend=gym", f"env={args.env}", variant]), resolve=True)
    env_cfg = cfg["env"]
    lanes = int(env_cfg["config"].get("lanes_count", 1))
    out_dir.mkdir(parents=True, exist_ok=True)
    early = {"change_ttc": args.change_ttc}
    own_shield = args.last_ttc is not None  # the swerve acts on the shield's action: the teacher holds the shield
    ttc: float | None = None
    if args.constant is None and road["id"] in ROAD_SHIELDS:
        keys = {
            key: value for key, value in cfg["variant"]["transforms"]["shield"]["shield"].items() if key != "_target_"
        }
        policy, name = TensorDictModule(GapRule(**keys), in_keys=["observation"], out_keys=["action"]), "gap rule"
    elif args.constant is None:
        policy, name, ttc = rule_actor(lanes, ttc=args.ttc), "rule", args.ttc
    elif args.change_ttc is None and not own_shield:
        policy, name = ConstantPolicy(names.index(ACTION_NAMES[META_ACTIONS[args.constant]])), args.constant
    else:
        teacher = Teacher(lanes, args.constant, shield=own_shield, **early, last_ttc=args.last_ttc)
        policy = TensorDictModule(teacher, in_keys=["observation"], out_keys=["action"])
        name = teacher_name(args)
    transforms = deployed_transforms(cfg["variant"], bare=not args.shield or own_shield)
    variant = f"{name} + shield" if args.shield else name
    meta = {"run": str(out_dir), "variant": variant, "ttc": ttc, "train_seed": None, "frames": 0}
    if args.change_ttc is not None:
        meta |= early
    if own_shield:
        meta["last_ttc"] = args.last_ttc
    result = meta | measure(env_cfg, policy, args, transforms, f"{variant} ({args.backend})")
    write_result(out_dir, result, result_name(args.backend, args.stochastic))
    return result


def check_rule_road(env_id: str, args: EvalSetup) -> None:
    """The TTC rule, its shield and the early lane changes hold on the straight roads; a road of
    :data:`ROAD_SHIELDS` has a rule and a shield of its own, and no ``--ttc``, ``--change-ttc`` or ``--last-ttc``."""
    ruled = args.constant is None or args.shield or args.change_ttc is not None or args.last_ttc is not None
    if env_id in STRAIGHT_ROADS or not ruled:
        return
    lane_keys = args.change_ttc is not None or args.last_ttc is not None or args.ttc != EvalSetup.ttc
    if env_id in ROAD_SHIELDS and not lane_keys:
        return
    if env_id in ROAD_SHIELDS:
        raise ConfigError(
            f"--env={args.env} ({env_id}): --ttc, --change-ttc and --last-ttc are the straight roads' rule's "
            f"({', '.join(STRAIGHT_ROADS)}); this road's rule and shield are conf/variant/{ROAD_SHIELDS[env_id]}.yaml"
        )
    own = ", ".join(ROAD_SHIELDS)
    raise ConfigError(
        f"--env={args.env} ({env_id}): the rule, the shield and the early lane changes assume a straight "
        f"road of parallel lanes ({', '.join(STRAIGHT_ROADS)}) or the crossing ({own}); on this road give "
        "--constant alone"
    )


def teacher_name(args: EvalSetup) -> str:
    """A reference Teacher's name: its constant and its keys."""
    name = str(args.constant)
    if args.change_ttc is not None:
        name += f", lane changes at TTC {args.change_ttc:g} s"
    return name + ("" if args.last_ttc is None else f", a swerve under {args.last_ttc:g} s")


def table(results: Sequence[dict[str, Any]]) -> str:
    shown = {**METRICS, **{name: text for name, text in ROAD_METRICS.items() if name in results[0]["metrics"]}}
    head = "| run | " + " | ".join(shown.values()) + " |"
    lines = [head, "|" + "---|" * (len(shown) + 1)]
    for result in results:
        cells = []
        for name in shown:
            value = result["metrics"][name]
            cells.append(f"{value['mean']:.3g} [{value['low']:.3g}, {value['high']:.3g}]")
        lines.append(f"| {run_label(Path(result['run']))} | " + " | ".join(cells) + " |")
    names = list(results[0]["action_shares"])
    crash_head = "| run | crashes | ego into other | other into ego | unknown | "
    lines += ["", crash_head + " | ".join(names) + " | shielded |"]
    lines.append("|" + "---|" * (6 + len(names)))
    for result in results:
        shares = result["crash_attribution"]
        cells = [f"{shares.get(name, 0.0):.0%}" for name in CRASH_CLASSES]
        actions = [f"{share:.1%}" for share in result["action_shares"].values()]
        shielded = result.get("shielded_share")
        actions.append("-" if shielded is None else f"{shielded:.1%}")
        lines.append(
            f"| {run_label(Path(result['run']))} | {result['crashes']} | " + " | ".join(cells + actions) + " |"
        )
    return "\n".join(lines)


def final_objectives(cfg: DictConfig, run_dir: Path, state: dict[str, Any]) -> list[float] | None:
    """The final evaluation's ``tune.objectives`` (the means), evaluating the final policy into ``eval_final.json``
    unless that file already holds this policy (``state``, the run's checkpoint) under this setup; None when
    ``final_eval.episodes`` is 0."""
    final = OmegaConf.to_container(cfg.final_eval, resolve=True)
    if not final["episodes"]:
        return None
    path, frames = run_dir / FINAL_EVAL, state["frames"]
    setup = EvalSetup(final["episodes"], final["backend"], min(final["num_envs"], final["episodes"]), final["seed"])
    result = json.loads(path.read_text()) if path.is_file() else {}
    same = (result.get("episodes"), result.get("eval_seed"), result.get("backend"), result.get("frames"))
    if same != (setup.episodes, setup.seed, setup.backend, frames):
        setup.name = FINAL_EVAL
        result = evaluate_run(run_dir, setup)
    return [result["metrics"][name]["mean"] for name in cfg.tune.objectives]


def closing_line(run_dir: Path, state: dict[str, Any]) -> str:
    """What a finished job says last: where the run is, its final env return (``state``, the run's checkpoint),
    and how to evaluate it."""
    last = state["history"][-1][1] if state["history"] else {}
    env_return = last.get("train/env_return", float("nan"))
    said = f"env return {env_return:.1f} (last batch)" if env_return == env_return else "no episode ended last batch"
    final = run_dir / FINAL_EVAL
    if final.is_file():  # the final evaluation's own numbers, where the run asked for one
        result = json.loads(final.read_text())
        metrics = {name: value["mean"] for name, value in result["metrics"].items()}
        safety = (
            f"{metrics['collisions_per_100_episodes']:.1f} collisions per 100 crossings, arrival rate "
            f"{metrics['arrival_rate']:.2f}"
            if "arrival_rate" in metrics
            else f"{metrics['collisions_per_100km']:.1f} collisions per 100 km"
        )
        said += f"; final evaluation ({result['episodes']} episodes): env return {metrics['env_return']:.1f}, {safety}"
    return f"{run_dir}: {state['frames']} frames, {said}; evaluate: python -m safedrive.evaluate {run_dir}"
