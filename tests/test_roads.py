"""Roads other than highway-v0 (``env=merge``, ``roundabout``, ``intersection``, ``highway_fast``): each group composes
and builds on the gym backend with its road's observation and actions, a key the road does not read and the
policies that assume a straight road are refused in one line before any env is built, and the intersection's
evaluation reports arrivals, computed here by hand."""

from __future__ import annotations

import json

import pytest
import torch
from conftest import assert_one_line_error, compose_cfg, env_of
from tensordict import TensorDict

import safedrive.training.trainer
from safedrive import evaluate, frontier
from safedrive.analysis.evaluation import arrival, final_objectives
from safedrive.config.checkpoint import load_checkpoint
from safedrive.config.schema import check_config
from safedrive.envs.highway import action_names

GYM = ["backend=gym", "backend.num_workers=1"]
ROADS = {
    "merge": ("merge-v0", 5, 10),
    "roundabout": ("roundabout-v0", 5, 10),
    "intersection": ("intersection-v0", 3, 15),
    "highway_fast": ("highway-fast-v0", 5, 10),
}


@pytest.mark.parametrize("group", sorted(ROADS))
def test_each_road_builds_with_its_own_observation_and_actions(group):
    env_id, n_actions, vehicles = ROADS[group]
    cfg = compose_cfg(*GYM, f"env={group}")
    assert check_config(cfg).env.id == env_id
    env = env_of(cfg, seed=3)
    try:
        assert env.action_spec.space.n == n_actions
        assert env.observation_spec["observation"].shape[-1] == 7 * vehicles  # presence, x, y, vx, vy, cos_h, sin_h
        step = env.rand_step(env.reset())
        assert step["next", "collision"].dtype == torch.bool and step["next", "deviation"].dtype == torch.bool
    finally:
        env.close()


def test_a_key_the_road_does_not_read_is_one_line():
    assert_one_line_error(
        [*GYM, "env=merge", "+env.config.lanes_count=3"],
        "env.config.lanes_count=3 is not allowed; env.config.lanes_count must be a key of merge-v0's config: ",
    )


@pytest.mark.parametrize(
    "override, message",
    [
        (
            "env.config.controlled_vehicles=2",
            "env.config.controlled_vehicles=2 is not allowed; env.config.contr",
        ),
        ("env.config.spawn_probability=1.5", "env.config.spawn_probability=1.5 is not allowed; env.config.spawn"),
        ("env.config.destination=o7", "env.config.destination='o7' is not allowed; env.config.destination must be"),
    ],
)
def test_the_intersections_keys_have_ranges(override, message):
    assert_one_line_error([*GYM, "env=intersection", override], message)


@pytest.mark.parametrize(
    "variant, policy",
    [
        ("shield", "safedrive.policies.rule.TTCShield"),
        ("kickstart", "safedrive.policies.teacher.Teacher"),
        ("lagrangian_shield", "safedrive.policies.rule.TTCShield"),
    ],
)
def test_the_straight_road_policies_are_refused_on_another_road(variant, policy):
    assert_one_line_error(
        [*GYM, "env=intersection", f"variant={variant}"],
        f"env.id='intersection-v0' is not allowed; env.id must be one of highway-v0, highway-fast-v0 for "
        f"variant={variant}: its {policy} assumes",
    )


def test_the_constraints_are_allowed_on_every_road():
    for group in ROADS:
        for variant in ("soft", "hard", "lagrangian"):
            check_config(compose_cfg(*GYM, f"env={group}", f"variant={variant}"))


def test_envpool_and_a_final_evaluation_on_it_refuse_the_other_roads_before_training():
    assert_one_line_error(
        ["env=merge"], "env.id='merge-v0' is not available with backend=envpool; allowed: highway-v0, highway-fast-v0"
    )
    assert_one_line_error(
        [*GYM, "env=roundabout", "final_eval.episodes=5"],
        "final_eval.backend='envpool' is not allowed; final_eval.backend must be a backend that has "
        "env.id=roundabout-v0: gym",
    )


def test_the_intersections_actions_are_longitudinal():
    cfg = compose_cfg(*GYM, "env=intersection")
    assert action_names(dict(cfg.env.config.action)) == ("SLOWER", "IDLE", "FASTER")
    assert len(action_names(dict(compose_cfg(*GYM, "env=merge").env.config.action))) == 5


def test_arrival_by_hand():
    """Five ended episodes: arrived (terminated, clean; 10 steps), crashed, truncated, off the road, arrived (6
    steps): 2 of 5 arrive, in 8 s on average at 1 policy step per second; 1 crash in 5 is 20 per 100 crossings."""
    last = TensorDict({"terminated": torch.tensor([[True], [True], [False], [True], [True]])}, [5])
    episodes = {
        "collisions": torch.tensor([0.0, 1, 0, 0, 0]).numpy(),
        "deviations": torch.tensor([0.0, 0, 0, 1, 0]).numpy(),
        "episode_length": torch.tensor([10.0, 5, 13, 7, 6]).numpy(),
    }
    metrics = arrival(last, episodes, policy_frequency=1.0)
    assert metrics["arrival_rate"][0] == pytest.approx(0.4)
    assert metrics["time_to_arrive"][0] == pytest.approx(8.0)
    assert metrics["collisions_per_100_episodes"][0] == pytest.approx(20.0)
    assert arrival(last, episodes, policy_frequency=2.0)["time_to_arrive"][0] == pytest.approx(4.0)


@pytest.mark.slow
def test_a_tiny_intersection_run_trains_and_reports_its_arrivals(tmp_path):
    run = tmp_path / "run"
    overrides = [
        *GYM,
        "env=intersection",
        "variant=lagrangian",
        "ppo.total_frames=64",
        "ppo.frames_per_batch=32",
        "ppo.minibatch_size=16",
        "ppo.num_epochs=1",
        "final_eval.episodes=4",
        "final_eval.backend=gym",
        "final_eval.num_envs=1",
        "logger=csv",
    ]
    cfg = compose_cfg(*overrides)
    safedrive.training.trainer.train(cfg, run)
    objectives = final_objectives(cfg, run, load_checkpoint(run / "checkpoint.pt"))  # as safedrive.train ends
    result = json.loads((run / "eval_final.json").read_text())
    assert objectives == [result["metrics"][name]["mean"] for name in cfg.tune.objectives]
    assert list(result["action_shares"]) == ["SLOWER", "IDLE", "FASTER"]
    assert 0.0 <= result["metrics"]["arrival_rate"]["mean"] <= 1.0
    crashes = result["crashes"]
    assert result["metrics"]["collisions_per_100_episodes"]["mean"] == pytest.approx(100 * crashes / 4)
    assert crashes == 0 or result["crash_attribution"]["unknown"] == 1.0  # attribution's geometry is the highway's
    text = frontier.build([run], tmp_path / "frontier", "eval_final.json")  # the frontier reads the road's metrics
    head = next(line for line in text.splitlines() if line.startswith("| config | seeds |"))
    assert "arrival rate" in head and "collisions / 100 crossings" in head and "collisions / 100 km" not in head


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--env", "intersection", "--ttc", "5"], "--env=intersection (intersection-v0): --ttc, --change-ttc and"),
        (["--env", "intersection"], "env.id='intersection-v0' is not available with backend=envpool"),
        (["--env", "merge", "--constant", "slower", "--shield"], "--env=merge (merge-v0): the rule, the shield and"),
        (["--env", "intersection", "--constant", "left", "--backend", "gym"], "--constant=left is not an action of"),
        (["--env", "roundabout", "--constant", "idle"], "env.id='roundabout-v0' is not available with backend=envpool"),
    ],
)
def test_a_reference_policy_off_its_road_is_one_line(tmp_path, capsys, flags, message):
    with pytest.raises(SystemExit) as exit_:
        evaluate.main([str(tmp_path / "ref"), "--rule", *flags])
    err = capsys.readouterr().err.strip()
    assert exit_.value.code == 2 and err.startswith(f"error: {message}") and "\n" not in err, err
    assert not (tmp_path / "ref").exists()  # refused before anything is written


@pytest.mark.slow
def test_stopping_at_the_intersection_is_safe_and_earns_nothing(tmp_path):
    """Constant SLOWER (target speed 0) on intersection-v0: no crash, no arrival, and a return of 0 (its reward
    pays for speed and arrival only), on 3 stock episodes."""
    flags = ["--env", "intersection", "--constant", "slower", "--backend", "gym", "--episodes", "3", "--num-envs", "1"]
    (result,) = evaluate.main([str(tmp_path / "stop"), "--rule", *flags])
    metrics = {name: value["mean"] for name, value in result["metrics"].items()}
    assert result["crashes"] == 0 and metrics["arrival_rate"] == 0.0 and metrics["env_return"] == pytest.approx(0.0)
    assert result["action_shares"] == {"SLOWER": 1.0, "IDLE": 0.0, "FASTER": 0.0}


SIGNAL_ROADS = ["highway", *sorted(ROADS)]
ACTIONS = {
    group: ("LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER") for group in ("merge", "roundabout", "highway_fast")
}


@pytest.fixture(params=SIGNAL_ROADS)
def idled(request):
    """A road's gym-backend training env after one IDLE step, with its highway-env env (to place vehicles by hand),
    the IDLE action and that step."""
    group = request.param
    cfg = compose_cfg(*GYM, f"env={group}")
    env = env_of(cfg, seed=3)
    action = TensorDict(
        {"action": torch.tensor(action_names(dict(cfg.env.config.get("action", {}))).index("IDLE"))}, []
    )
    try:
        yield env, env.base_env._env.unwrapped, action, env.step(env.reset().update(action))
    finally:
        env.close()


def test_a_hand_made_crash_is_a_collision_on_every_road(idled):
    """A parked vehicle placed on the ego: the step reads ``collision``, the step before without it did not."""
    from highway_env.vehicle.kinematics import Vehicle

    env, highway, action, clean = idled
    assert not clean["next", "collision"].item()
    parked = Vehicle(highway.road, highway.vehicle.position.copy(), heading=highway.vehicle.heading, speed=0.0)
    parked.route = []  # intersection-v0 clears vehicles without a route
    highway.road.vehicles.append(parked)
    assert env.step(clean["next"].update(action))["next", "collision"].item()


def test_a_hand_made_off_road_state_is_a_deviation_on_every_road(idled):
    """The ego moved 60 m to the left of its lane, where no road of these maps runs: ``deviation`` is set."""
    import numpy as np

    env, highway, action, clean = idled
    assert not clean["next", "deviation"].item()
    ego = highway.vehicle
    ego.position = ego.position + 60.0 * np.array([np.sin(ego.heading), -np.cos(ego.heading)])
    assert env.step(clean["next"].update(action))["next", "deviation"].item()


@pytest.mark.slow
@pytest.mark.parametrize(
    "group, variant", [("merge", "soft"), ("roundabout", "hard"), ("highway_fast", "lagrangian"), ("merge", "baseline")]
)
def test_each_road_trains_one_short_batch(tmp_path, group, variant):
    """One 32-frame batch of each road on the gym backend, each constraint on some road: the checkpoint holds the
    frames, the CSV log one env return at step 32; the run evaluates on 2 stock episodes and the frontier tables it."""
    tiny = ["ppo.total_frames=32", "ppo.frames_per_batch=32", "ppo.minibatch_size=16", "ppo.num_epochs=1"]
    safedrive.training.trainer.train(
        compose_cfg(*GYM, f"env={group}", f"variant={variant}", *tiny, "logger=csv"), tmp_path
    )
    assert load_checkpoint(tmp_path / "checkpoint.pt")["frames"] == 32
    rows = (tmp_path / "csv" / "scalars" / "train" / "env_return.csv").read_text().strip().splitlines()
    assert len(rows) == 1 and rows[0].startswith("32,")
    (result,) = evaluate.main([str(tmp_path), "--backend", "gym", "--episodes", "2", "--num-envs", "1"])
    assert result["episodes"] == 2 and list(result["action_shares"]) == list(ACTIONS[group])
    text = frontier.build([tmp_path], tmp_path / "frontier", "eval_gym.json")
    assert f"| {variant} | 1 |" in text


def test_the_road_benchmark_times_the_batches_after_the_first(tmp_path):
    """``benchmarks/road_fps.py`` reads the cumulative ``perf/fps`` log: 1024 frames at 100/s end at 10.24 s and 3072
    at 150/s at 20.48 s, so the 2048 frames between took 10.24 s: 200 frames/s."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "benchmarks" / "road_fps.py"
    spec = importlib.util.spec_from_file_location("road_fps", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    perf = tmp_path / "csv" / "scalars" / "perf"
    perf.mkdir(parents=True)
    (perf / "fps.csv").write_text("1024,100.0\n2048,120.0\n3072,150.0\n")
    assert module.steady_rate(tmp_path) == pytest.approx(200.0)


@pytest.mark.parametrize(
    "group, override, message",
    [
        ("merge", "env.config.merging_speed_reward=abc", "env.config.merging_speed_reward='abc' is not allowed; "),
        (
            "roundabout",
            "+env.config.incoming_vehicle_destination=7",
            "env.config.incoming_vehicle_destination=7 is not",
        ),
        ("highway_fast", "env.config.lanes_count=0", "env.config.lanes_count=0 is not allowed; env.config.lanes_count"),
        ("intersection", "env.config.initial_vehicle_count=-1", "env.config.initial_vehicle_count=-1 is not allowed"),
    ],
)
def test_each_roads_group_refuses_a_bad_value_in_one_line(group, override, message):
    assert_one_line_error([*GYM, f"env={group}", override], message)


def test_a_road_built_after_the_intersection_has_stock_traffic():
    """intersection-v0's reset sets IDMVehicle.DISTANCE_WANTED to 7 m for the whole process; a gym env of another
    road built afterwards has highway-env's own value back."""
    from highway_env.vehicle.behavior import IDMVehicle

    from safedrive.envs.backends.gym import stock_traffic

    stock = stock_traffic()["DISTANCE_WANTED"]
    env = env_of(compose_cfg(*GYM, "env=intersection"), seed=3)
    env.reset()
    assert IDMVehicle.DISTANCE_WANTED == 7 != stock
    env.close()
    env_of(compose_cfg(*GYM, "env=merge"), seed=3).close()
    assert stock == IDMVehicle.DISTANCE_WANTED
