"""Where students first depart from their teacher on one of safedrive.evaluate's episodes, and what it costs.

    python departure.py OUT.json POLICY_DIR [POLICY_DIR ...] --episode 38

safedrive.evaluate's episode K (100 episodes, 10 EnvPool envs, eval seed 12345) is env K // 10's episode K % 10.
For each policy directory (a teacher-guided student: its config names its teacher), this drives that env's first
episodes up to K with the student alone and with its teacher, as safedrive.evaluate does, and records each one's
episode length, the first step at which their actions differ (the observations agree up to it), the teacher's
action there and why it takes it (the constant, the early change, the shield or the swerve), the time to
collision ahead, and the student's probability of the teacher's action.
"""

import argparse
import json
from functools import partial
from pathlib import Path

import torch
from hydra.utils import instantiate
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType

from safedrive.analysis.episodes import STEPS_PER_BATCH
from safedrive.analysis.evaluation import EvalSetup, eval_backend
from safedrive.config.checkpoint import load_checkpoint
from safedrive.envs.factory import make_env
from safedrive.envs.highway import ACTION_NAMES
from safedrive.policies.reference import load_actor, policy_shape

SETUP = EvalSetup()  # safedrive.evaluate's defaults: 100 episodes, 10 envs, eval seed 12345


def drive(env_cfg: dict, policy, env: int, episodes: int) -> TensorDict:
    """Every step of env ``env``'s first ``episodes`` episodes, as safedrive.evaluate's collector drives them."""
    torch.manual_seed(SETUP.seed)
    collector = Collector(
        partial(make_env, env_cfg, eval_backend("envpool", SETUP.num_envs), []),
        policy,
        auto_register_policy_transforms=False,
        frames_per_batch=SETUP.num_envs * STEPS_PER_BATCH,
        total_frames=-1,
        exploration_type=ExplorationType.DETERMINISTIC,
    )
    collector.set_seed(SETUP.seed)
    collector.reset()
    rows = []
    for data in collector:
        rows.append(data.reshape(SETUP.num_envs, -1)[env].select("observation", "action", ("next", "done")).clone())
        if sum(int(row["next", "done"].sum()) for row in rows) >= episodes:
            break
    collector.shutdown()
    return torch.cat(rows)


def last_episode(steps: TensorDict, index: int) -> TensorDict:
    ends = steps["next", "done"].reshape(-1).nonzero().squeeze(-1).tolist()
    start = ends[index - 1] + 1 if index else 0
    return steps[start : ends[index] + 1]


def compare(run: Path, episode: int) -> dict:
    state = load_checkpoint(run / "checkpoint.pt")
    actor = load_actor(state, *policy_shape(state))
    teacher = instantiate(state["config"]["variant"]["agent"]["teacher"])
    env_cfg = state["config"]["env"]
    env, index = divmod(episode, SETUP.episodes // SETUP.num_envs)
    taught = TensorDictModule(teacher, in_keys=["observation"], out_keys=["action"])
    ours, theirs = (last_episode(drive(env_cfg, p, env, index + 1), index) for p in (actor, taught))
    length = min(len(ours), len(theirs))
    differ = (ours["action"][:length] != theirs["action"][:length]).nonzero()
    step = int(differ[0]) if len(differ) else None
    out = {"run": str(run), "episode": episode, "length": len(ours), "teacher_length": len(theirs)}
    if step is None:
        return out | {"first_departure": None}
    obs = theirs["observation"][step : step + 1]
    assert torch.equal(ours["observation"][: step + 1], theirs["observation"][: step + 1]), "not the same episode"
    vehicles, _, centre = teacher.beside.locate(obs)
    keep = torch.full((1,), ACTION_NAMES.index("SLOWER"))
    early = int(teacher.change_early(obs, keep))
    why = "constant" if early == int(keep) else "early change"
    why = "shield" if int(teacher.planned(obs)) != early else why
    why = "swerve" if bool(teacher.swerving(obs)) else why
    with torch.no_grad():
        probs = actor.module[0](TensorDict({"observation": obs}, [1]))["logits"].softmax(-1)[0]
    action = int(theirs["action"][step])
    return out | {
        "first_departure": step,
        "teacher_action": ACTION_NAMES[action],
        "student_action": ACTION_NAMES[int(ours["action"][step])],
        "why": why,
        "ttc_ahead": float(teacher.beside.time_to_collision(vehicles, centre)),
        "student_p_teacher_action": float(probs[action]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out")
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--episode", type=int, required=True, help="safedrive.evaluate's episode index (0 to 99)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = [compare(run, args.episode) for run in args.runs]
    for row in rows:
        print(json.dumps(row))
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
