"""Where a batch's collection time goes: the pipeline's collector against the floor's loop, side by side.

    python benchmarks/collect_overhead.py               # 20 batches each, 3 interleaved rounds (about 1 minute)
    python benchmarks/collect_overhead.py --rounds 1    # a quick look

Both collect batches of the default config (``conf/``: 64 EnvPool envs, 1,024 frames per batch) with the same
policy weights, in this process:

- the pipeline: the collector that ``python -m safedrive.train`` builds (TorchRL's ``Collector``, the
  baseline's transforms, the EnvPool env wrapper and its partial resets);
- the floor: ``benchmarks/floor.py``'s plain loop (``Runner.collect``).

Each batch is timed whole, and the time inside EnvPool's own ``send`` and ``recv`` calls (the simulation, and
the wait for its threads) is summed apart. What is left is the Python around the simulator. Prints the
medians per batch over all rounds, and the pipeline's time over the floor's.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from functools import partial, wraps
from pathlib import Path
from typing import Any

import envpool
import torch
from envpool.python.envpool import EnvPoolMixin

from safedrive.config.cli import composed
from safedrive.config.variants import build_agent, build_transforms
from safedrive.envs.factory import make_env
from safedrive.training.trainer import env_shapes, job_config, make_collector

sys.path.insert(0, str(Path(__file__).resolve().parent))
import floor  # benchmarks/floor.py

IN_ENVPOOL = [0.0]  # seconds inside EnvPool since the last reset of this counter
CPUS = 2  # the job's CPU budget: EnvPool threads on both sides


def count_envpool_time() -> None:
    """EnvPool's ``send`` and ``recv``, wrapped to add their time to ``IN_ENVPOOL``."""
    for name in ("send", "recv"):
        method = getattr(EnvPoolMixin, name)

        @wraps(method)
        def timed(*args: Any, _method: Callable = method, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return _method(*args, **kwargs)
            finally:
                IN_ENVPOOL[0] += time.perf_counter() - start

        setattr(EnvPoolMixin, name, timed)


def pipeline_batches(seed: int, batches: int) -> tuple[Callable[[], Any], torch.nn.Module]:
    """One batch of the training collector per call (``batches`` of them); also the policy network, whose
    weights the floor copies."""
    cfg = composed([f"seed={seed}"])
    cfg.ppo.total_frames = batches * cfg.ppo.frames_per_batch
    run, config = job_config(cfg, CPUS)
    env_fn = partial(make_env, config["env"], run.backend, build_transforms(config["variant"]))
    agent = build_agent(config["variant"])
    agent.build(*env_shapes(env_fn), run.ppo, run.model, torch.device("cpu"))
    iterator = iter(make_collector(env_fn, agent.actor, run, torch.device("cpu"), 0))
    return lambda: next(iterator), agent.actor.module[0].module


def floor_batches(seed: int, weights: torch.nn.Module) -> Callable[[], Any]:
    """One batch of the floor's loop per call, with the pipeline policy's weights."""
    scenario, kwargs, backend, model, hp = floor.load_config(1)
    threads = min(backend["num_threads"], CPUS)  # as the pipeline's job caps them
    pool = envpool.make_gymnasium(scenario, num_envs=backend["num_envs"], num_threads=threads, seed=seed, **kwargs)
    activation = floor.ACTIVATIONS[model["activation"]]
    actor = floor.mlp(weights[0].in_features, model["hidden_sizes"], pool.action_space.n, activation)
    actor.load_state_dict(weights.state_dict())
    runner = floor.Runner(pool, backend["num_envs"])
    return lambda: runner.collect(actor, hp.frames_per_batch // backend["num_envs"])


def timed_batches(collect: Callable[[], Any], batches: int) -> list[tuple[float, float]]:
    """``(wall, inside EnvPool)`` seconds of each of ``batches`` batches."""
    times = []
    for _ in range(batches):
        IN_ENVPOOL[0] = 0.0
        start = time.perf_counter()
        collect()
        times.append((time.perf_counter() - start, IN_ENVPOOL[0]))
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batches", type=int, default=20, help="batches per round and program")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds")
    args = parser.parse_args()
    if args.batches < 1 or args.rounds < 1:
        parser.error("--batches and --rounds must be positive")
    torch.set_num_threads(1)
    torch.distributions.Distribution.set_default_validate_args(False)  # as TorchRL sets it on import
    torch.manual_seed(0)
    count_envpool_time()
    pipeline, weights = pipeline_batches(0, 1 + args.rounds * args.batches)
    runs = {"pipeline": pipeline, "floor": floor_batches(0, weights)}
    for collect in runs.values():
        collect()  # warm-up: the first batch of each
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in runs}
    for round_ in range(args.rounds):
        names = list(runs) if round_ % 2 == 0 else list(runs)[::-1]
        for name in names:
            times[name] += timed_batches(runs[name], args.batches)

    medians = {}
    for name, pairs in times.items():
        wall = statistics.median(w for w, _ in pairs)
        inside = statistics.median(e for _, e in pairs)
        outside = statistics.median(w - e for w, e in pairs)
        medians[name] = (wall, inside, outside)
    print(f"| per batch of 1,024 frames (median of {args.rounds * args.batches}, ms) | wall | in EnvPool | outside |")
    print("|---|---|---|---|")
    for name, (wall, inside, outside) in medians.items():
        print(f"| {name} | {wall * 1e3:.1f} | {inside * 1e3:.1f} | {outside * 1e3:.1f} |")
    (wall_p, _, out_p), (wall_f, _, out_f) = medians["pipeline"], medians["floor"]
    print(f"\npipeline / floor: {wall_p / wall_f:.2f}x wall; outside EnvPool {out_p * 1e3:.1f} ms against")
    print(f"{out_f * 1e3:.1f} ms, {(out_p - out_f) * 1e3:.1f} ms more per batch")


if __name__ == "__main__":
    main()
