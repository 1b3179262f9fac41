"""A resume restores everything a checkpoint saved, and a run stopped at a batch boundary then resumed is the
unbroken run, row for row and tensor for tensor.

The envs' simulator state is the one thing a checkpoint cannot carry (EnvPool's C++ state cannot be copied out,
docs/resume.md), so a resumed run's collector starts new episodes. The tests here take the envs out of the
comparison and test everything else through the real trainer: a run records the batches its real EnvPool collector
gives, then ``conftest.Replay`` stands in for the collector of two runs fed those same batches, one unbroken and
one stopped by Ctrl-C or SIGTERM at a batch boundary and resumed in a new :func:`train` call. The resumed job must
hold what the checkpoint saved when it starts collecting, and the two runs must end with the same weights,
optimiser moments, schedules, multiplier, DAgger dataset, RNG states and CSV rows.
"""

from __future__ import annotations

import csv
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import Restored, assert_same_state, compose_cfg, without_clock

from safedrive.common.errors import Stopped, Terminated
from safedrive.config.checkpoint import load_checkpoint
from safedrive.training import trainer

BATCH, BATCHES, STOP = 64, 4, 2  # 4 batches of 64 frames; the stopped run is stopped after its second
RUN = [
    "backend.num_envs=4",
    "env.config.duration=20",
    f"ppo.total_frames={BATCH * BATCHES}",
    f"ppo.frames_per_batch={BATCH}",
    "ppo.minibatch_size=32",
    "ppo.num_epochs=2",
    "progress=false",
    "logger=csv",
]
KICKSTART = ["variant.agent.warmup_frames=64", "variant.agent.kl_decay_frames=128"]
VARIANTS = {  # each saves state of its own beyond the policy, critic and optimiser
    "baseline, linear lr": ["variant=baseline", "ppo.lr_schedule=linear", "ppo.lr_final=0"],
    "lagrangian": ["variant=lagrangian", "variant.agent.cost_limit=0", "variant.agent.multiplier.lr=5"],
    "kickstart, DAgger": ["variant=kickstart", *KICKSTART, "variant.agent.aggregate=100"],
    "obs norm": ["model.obs_norm=true"],
}


def csv_rows(run: Path) -> dict[str, list[list[str]]]:
    """Every CSV series of a run but the wall clock's, as its rows of text."""
    found = {}
    for path in sorted((run / "csv" / "scalars").rglob("*.csv")):
        if path.name != "fps.csv":
            with path.open() as handle:
                found[str(path.relative_to(run))] = list(csv.reader(handle))
    return found


def recorded_batches(cfg: Any, run: Path, monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """The batches a real run's EnvPool collector gives it, in order."""
    batches: list[Any] = []
    real = trainer.make_collector

    class Recording:
        def __init__(self, collector: Any) -> None:
            self.collector = collector

        def __iter__(self) -> Iterator[Any]:
            for data in self.collector:
                batches.append(data.clone())
                yield data

        def __getattr__(self, name: str) -> Any:
            return getattr(self.collector, name)

    with monkeypatch.context() as patch:
        patch.setattr(trainer, "make_collector", lambda *args: Recording(real(*args)))
        trainer.train(cfg, run)
    assert len(batches) == BATCHES
    return batches


STOPS = {"baseline, linear lr": KeyboardInterrupt(), "lagrangian": Terminated(signal.SIGTERM)}  # SIGINT otherwise


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_a_run_stopped_at_a_batch_boundary_and_resumed_is_the_unbroken_run(variant, tmp_path, monkeypatch):
    cfg = compose_cfg(*RUN, *VARIANTS[variant])
    batches = recorded_batches(cfg, tmp_path / "recorded", monkeypatch)
    Restored(batches, BATCH).patch(monkeypatch)
    trainer.train(cfg, tmp_path / "unbroken")

    run, stop = tmp_path / "stopped", STOPS.get(variant, KeyboardInterrupt())
    stopped = Restored(batches, BATCH, stop_after=STOP, stop=stop).patch(monkeypatch)
    with pytest.raises(Stopped) as info:  # while the third batch is collected
        trainer.train(cfg, run)
    name, code = ("SIGTERM", 143) if isinstance(stop, Terminated) else ("SIGINT", 130)
    kept = STOP * BATCH
    assert info.value.exit_code == code and str(info.value).startswith(
        f"stopped by {name} at {kept} frames; the checkpoint of {kept} frames is kept in {run}; "
    )
    saved = load_checkpoint(run / "checkpoint.pt")
    assert saved["frames"] == kept and not saved["complete"]
    trainer.train(cfg, run)  # a new job in the same directory resumes from the checkpoint
    stopped.assert_restored(saved)  # what it restored is what was saved, tensor for tensor

    # From there it trains as the unbroken run did: the same rows, weights, moments and RNG states at the end.
    ends = [load_checkpoint(path / "checkpoint.pt") for path in (tmp_path / "unbroken", run)]
    assert ends[0]["frames"] == ends[1]["frames"] == BATCH * BATCHES and ends[1]["complete"]
    assert without_clock(ends[1]["history"]) == without_clock(ends[0]["history"])
    assert_same_state(*[{k: v for k, v in end.items() if k not in ("history", "config")} for end in ends], "end")
    assert csv_rows(run) == csv_rows(tmp_path / "unbroken")
    assert len(csv_rows(run)["csv/scalars/frames.csv"]) == BATCHES
