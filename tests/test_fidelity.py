"""The backends' fidelity: paired twins that must match step for step, and the fidelity table on a small sample."""

from __future__ import annotations

import pickle

import pytest
import torch
from conftest import compose_cfg, plain

from safedrive.analysis.twin import Ending, reference_policy, twin_episode
from safedrive.envs.backends.envpool import EnvPoolBackend
from safedrive.envs.backends.gym import GymBackend
from safedrive.fidelity import METRICS, compare, markdown
from safedrive.policies.reference import ConstantPolicy, RandomPolicy


def twin_config(duration: int) -> dict:
    """The twin's env config (Table 1's, ``conf/env``) with ``duration``-step episodes."""
    return {**plain(compose_cfg("backend=gym").env)["config"], "duration": duration}


@pytest.mark.slow
def test_stock_twins_match_envpool_step_for_step_under_a_constant_policy():
    """Constant SLOWER from three EnvPool start states: seed 1000 crashes at step 9 on both; seed 1003 parts at step
    1 over a MOBIL tie and matches to the end with EnvPool's tie-break. Matching: every vehicle's x, y and speed
    within 1e-3 after every step, the same crash and the same end step."""
    config, slower = twin_config(12), reference_policy("slower", 3)
    episodes = {seed: twin_episode(config, seed, slower) for seed in (1000, 1001, 1003)}
    assert {seed: e.plain.envpool for seed, e in episodes.items()} == {
        1000: Ending(9, True),
        1001: Ending(12, False),
        1003: Ending(12, False),
    }
    for seed in (1000, 1001):
        assert episodes[seed].plain.parting is None and episodes[seed].tie_break is None, episodes[seed].line()
    tied = episodes[1003]
    assert [(p.step, p.cause) for p in tied.partings] == [(1, "tie-break")], tied.line()
    assert tied.plain.parting.cause == "lane change" and tied.tie_break.parting is None, tied.line()
    assert tied.tie_break.stock == tied.tie_break.envpool == Ending(12, False)
    assert all(twin.observation_gap < 1e-5 for e in episodes.values() for twin in (e.plain, e.tie_break) if twin)


@pytest.mark.slow
def test_stock_twins_match_envpool_under_the_lane_changing_teacher():
    """The driver study's teacher (SLOWER, lane changes at TTC 20 s, a swerve under 1.5 s, behind the shield) acts on
    each backend's own observation; it changes lanes twice in each episode, and the twins match to the end, seed 1010
    with EnvPool's tie-break."""
    teacher = reference_policy("teacher", 3, change_ttc=20.0, shield=True, last_ttc=1.5)
    for seed in (1002, 1010):
        episode = twin_episode(twin_config(12), seed, teacher)
        assert episode.lane_changes == 2 and episode.matched, episode.line()
        assert {p.cause for p in episode.partings} <= {"tie-break"}, episode.line()
        assert episode.stock == episode.plain.envpool == Ending(12, False)
        assert max(twin.observation_gap for twin in (episode.plain, episode.tie_break) if twin) < 1e-5


def test_a_twin_one_vehicle_off_by_1cm_per_s_parts_and_says_where(monkeypatch):
    """The check itself: vehicle 5 started 0.01 m/s faster on stock parts from EnvPool within the episode."""
    import safedrive.analysis.twin as twin

    copy = twin.twin_vehicles

    def perturbed(road, state):
        vehicles = copy(road, state)
        vehicles[5].speed += 0.01
        return vehicles

    monkeypatch.setattr(twin, "twin_vehicles", perturbed)
    episode = twin_episode(twin_config(6), 1001, reference_policy("slower", 3))
    assert not episode.matched and episode.partings[0].cause in ("drift", "lane change"), episode.line()
    assert "vehicle 5's" in episode.partings[0].detail


def test_a_trained_policy_twin_gets_the_observations_of_its_training_env():
    """A committed driver policy (attention, greedy): EnvPool's raw observation mapped as the twin maps it is the
    envpool training env's ``observation``, and its twins match over a short episode."""
    from pathlib import Path

    from safedrive.analysis.twin import trained_policy
    from safedrive.envs.backends.envpool import raw_pool
    from safedrive.envs.factory import make_env

    policy, env_cfg = trained_policy(Path(__file__).parents[1] / "zoo/swerving_teacher_students/seed1")
    pool, to_observation = raw_pool("highway-v0", env_cfg["config"], 1002)
    env = make_env(env_cfg, EnvPoolBackend(name="envpool", num_envs=1, num_threads=1), seed=1002)
    assert torch.equal(to_observation(pool.reset()[0]), env.reset()["observation"])
    episode = twin_episode({**env_cfg["config"], "duration": 6}, 1002, policy)
    assert episode.matched and episode.plain.observation_gap < 1e-5, episode.line()


def test_the_fidelity_table_has_a_row_per_policy_and_metric_with_intervals(capsys):
    env_cfg = plain(compose_cfg("env.id=highway-fast-v0", "env.config.duration=20").env)
    backends = {
        "gym": GymBackend(name="gym", num_workers=1),
        "envpool": EnvPoolBackend(name="envpool", num_envs=1, num_threads=1),
    }
    policies = {"idle": ConstantPolicy(1), "random": RandomPolicy(0)}
    rows = compare(env_cfg, backends, policies, count=4, seed=0)
    assert [(r["policy"], r["metric"]) for r in rows] == [(p, m) for p in policies for m in METRICS]
    for row in rows:
        assert row["gym episodes"] == row["envpool episodes"] == 4
        for backend in backends:
            mean, low, high = row[backend]
            assert low <= mean <= high
    speed = next(r for r in rows if r["metric"] == "mean speed (m/s)")
    assert 15 < speed["gym"][0] < 35 and 15 < speed["envpool"][0] < 35
    table = markdown(rows, list(backends))
    assert table.count("\n") == len(rows) + 1 and "| idle | crash rate |" in table
    progress = capsys.readouterr().err  # one bar per policy and backend, with the episodes done
    for policy in policies:
        for backend in backends:
            assert f"{policy} ({backend}): 100%" in progress and "4/4" in progress


def test_a_trained_checkpoint_loads_as_a_deterministic_policy(tmp_path):
    from conftest import TINY_PPO
    from tensordict import TensorDict

    from safedrive.policies.reference import load_policy
    from safedrive.training.trainer import train

    cfg = compose_cfg("backend.num_envs=4", *TINY_PPO, "logger=none", "progress=false")
    train(cfg, tmp_path / "run")
    policy = load_policy(tmp_path / "run" / "checkpoint.pt")
    td = TensorDict({"observation": torch.randn(6, 70)}, [6])
    first, again = policy(td.clone())["action"], policy(td.clone())["action"]
    assert first.shape == (6,) and torch.equal(first, again)
    assert torch.equal(first, policy(td.clone())["logits"].argmax(-1))
    copied = pickle.loads(pickle.dumps(policy))  # what a --gym-workers process receives
    assert torch.equal(copied(td.clone())["action"], first)


def test_fidelity_cli_rejects_a_missing_checkpoint(tmp_path, capsys):
    from safedrive.fidelity import main

    with pytest.raises(SystemExit):
        main(["--checkpoint", str(tmp_path / "nope.pt")])
    assert "is not a file" in capsys.readouterr().err


@pytest.mark.slow
def test_gym_episodes_spread_over_worker_processes():
    """Two worker processes: 3 + 2 whole episodes, the workers play different episodes, and the same seed
    plays the same ones again."""
    from functools import partial

    from safedrive.analysis.episodes import run_episodes
    from safedrive.envs.factory import make_env

    env_cfg = plain(compose_cfg("env.id=highway-fast-v0", "env.config.duration=20").env)
    env_fn = partial(make_env, env_cfg, GymBackend(name="gym", num_workers=1))
    spread, steps = run_episodes(env_fn, ConstantPolicy(1), 5, num_envs=2, seed=3, processes=True)
    again, _ = run_episodes(env_fn, ConstantPolicy(1), 5, num_envs=2, seed=3, processes=True)
    assert spread.shape == (5,) and bool(spread["done"].all())
    assert int(spread["step_count"].sum()) == steps.numel()  # every step of the 5 episodes, none after
    assert not torch.equal(spread["observation"][3], spread["observation"][0])  # worker 1's first, worker 0's
    assert torch.equal(spread["observation"], again["observation"])
