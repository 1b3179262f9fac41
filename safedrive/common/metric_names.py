"""The names safedrive logs and reports, in one light module (no torch): the trainer, the evaluation and
the report read them from here."""

# ClipPPOLoss's outputs, as logged.
LOSS_METRICS = {
    "loss_objective": "loss/objective",
    "loss_critic": "loss/critic",
    "loss_entropy": "loss/entropy",
    "entropy": "loss/policy_entropy",
    "kl_approx": "loss/kl_approx",
    "clip_fraction": "loss/clip_fraction",
}
# Logged name -> the per-episode entry read at ``done``.
EPISODE_METRICS = {
    "train/episode_return": "episode_reward",
    "train/env_return": "episode_env_reward",
    "train/episode_length": "step_count",
    "train/collisions_per_episode": "episode_collision",
    "train/deviations_per_episode": "episode_deviation",
}
# safedrive.evaluate's metrics, with their table headings.
EVAL_METRICS = {
    "env_return": "env return",
    "episode_length": "episode length (steps)",
    "collision_rate": "collision rate",
    "deviation_rate": "deviation rate",
    "mean_speed": "mean speed (m/s)",
    "distance": "distance (m)",
    "collisions_per_100km": "collisions / 100 km",
}
# The metrics of a road whose episode ends at the destination (safedrive.envs.highway.ARRIVING_ROADS), beside those.
ROAD_METRICS = {
    "arrival_rate": "arrival rate",
    "time_to_arrive": "time to arrive (s)",
    "collisions_per_100_episodes": "collisions / 100 crossings",
}
# Who ran into whom, from the last observation of a crashed episode (safedrive.analysis.attribution).
CRASH_CLASSES = ("ego_into_other", "other_into_ego", "unknown")
# The final evaluation of a run (``final_eval``): the objectives of a tuning study are read there.
FINAL_EVAL = "eval_final.json"
