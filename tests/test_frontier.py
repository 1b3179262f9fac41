"""The frontier of a real evaluated sweep: configs grouped, the table and tests against the baseline, figures."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import TINY_ENVPOOL, compose_cfg
from omegaconf import OmegaConf
from PIL import Image

from safedrive.analysis.runs import Run, load_runs
from safedrive.common.errors import ConfigError
from safedrive.evaluate import main as evaluate
from safedrive.frontier import build, labels, main, table, training_minutes
from safedrive.training.trainer import train


@pytest.fixture(scope="module")
def rule_eval(tmp_path_factory):
    out = tmp_path_factory.mktemp("rule")
    [result] = evaluate([str(out), "--rule", "--episodes", "8", "--num-envs", "4"])
    return out / "eval.json", result


def test_the_rule_reference_is_evaluated_like_a_run(rule_eval):
    path, _ = rule_eval
    saved = json.loads(path.read_text())
    assert saved["variant"] == "rule" and saved["episodes"] == 8 and len(saved["per_episode"]["env_return"]) == 8
    assert sum(saved["action_shares"].values()) == pytest.approx(1.0)
    assert saved["crashes"] == sum(1 for c in saved["per_episode"]["collisions"] if c > 0)


def drawn(path, size: tuple[int, int]) -> bool:
    """A figure of ``size`` pixels, saved with its palette, with more than a few colours on it (points and lines)."""
    with Image.open(path) as image:
        return image.size == size and image.mode == "P" and len(image.getcolors(256) or []) > 8


@pytest.mark.slow
def test_frontier_of_a_sweep(evaluated_sweep, rule_eval, tmp_path):
    sweep, _ = evaluated_sweep
    text = build([sweep], tmp_path, "eval.json", [rule_eval[0], rule_eval[0]])
    rows = [line for line in text.splitlines() if line.startswith("| ")]
    configs = [row.split(" | ")[0].strip("| ") for row in rows]
    assert configs[:4] == ["config", "baseline", "soft", "hard"] and "rule (reference, 8 episodes)" in configs
    tests = [row for row in rows if row.startswith("| env return | ") or row.startswith("| collisions / 100 km | ")]
    assert len(tests) == 2 * 2  # soft and hard against the baseline, two of the five metrics
    assert drawn(tmp_path / "frontier.png", (700, 450)) and (tmp_path / "frontier.md").read_text() == text
    rule = json.loads(rule_eval[0].read_text())["metrics"]
    line = f"- reference rule (8 episodes, eval seed 12345): env return {rule['env_return']['mean']:.1f}, "
    assert text.count(line) == 2 and "![learning curves](learning.png)" in text  # a line per reference
    # the rule's 8 episodes are the runs' own: each run's crashing episodes are paired with its, per reference
    assert text.count("Crashing episodes against rule (reference) on the same 8 episodes") == 2
    assert drawn(tmp_path / "learning.png", (1100, 400))
    named = build([sweep], tmp_path / "named", "eval.json", named={sweep: "all six"})
    assert "| all six | 6 | " in named  # the runs under the directory, as one config
    linked = tmp_path / "linked"  # a directory of links to runs elsewhere names them too
    linked.mkdir()
    for run in sorted(p for p in sweep.iterdir() if (p / "checkpoint.pt").is_file())[:2]:
        (linked / run.name).symlink_to(run)
    assert "| two linked | 2 | " in build([linked], tmp_path / "linked_out", "eval.json", named={linked: "two linked"})


def test_configs_of_one_variant_are_told_apart_by_the_keys_they_differ_in(tmp_path):
    for limit in (0.1, 0.3):
        cfg = compose_cfg(*TINY_ENVPOOL, "variant=lagrangian", f"variant.agent.cost_limit={limit}", "logger=csv")
        train(cfg, tmp_path / f"run{limit}")
    runs = load_runs(tmp_path, [])
    assert sorted(labels(runs).values()) == ["lagrangian cost_limit=0.1", "lagrangian cost_limit=0.3"]


def test_a_key_an_older_run_lacks_reads_as_its_default(tmp_path):
    """A run saved before ``model.obs_norm`` existed groups with today's default (false), not apart from it."""
    for name, obs_norm in (("new", "false"), ("norm", "true")):
        train(compose_cfg(*TINY_ENVPOOL, f"model.obs_norm={obs_norm}", "logger=csv"), tmp_path / name)
    old = tmp_path / "old"
    train(compose_cfg(*TINY_ENVPOOL, "logger=csv"), old)
    config = OmegaConf.load(old / "config.yaml")
    del config.model["obs_norm"]
    OmegaConf.save(config, old / "config.yaml")
    names = {path.name: label for path, label in labels(load_runs(tmp_path, [])).items()}
    assert names == {
        "new": "baseline obs_norm=False",
        "old": "baseline obs_norm=False",
        "norm": "baseline obs_norm=True",
    }


def test_the_rule_threshold_is_a_flag(tmp_path, capsys):
    [result] = evaluate([str(tmp_path), "--rule", "--ttc", "12", "--episodes", "4", "--num-envs", "2"])
    assert result["ttc"] == 12.0 and json.loads((tmp_path / "eval.json").read_text())["ttc"] == 12.0
    for bad in ("-1", "nan"):
        with pytest.raises(SystemExit) as info:
            evaluate([str(tmp_path), "--rule", "--ttc", bad])
        assert info.value.code == 2
        assert capsys.readouterr().err.strip().endswith(f"error: --ttc={float(bad)} is not allowed; --ttc must be >= 0")


def test_a_constant_meta_action_behind_the_shield_is_a_reference(tmp_path, capsys):
    """``--constant slower --shield``: every proposed action is SLOWER, the shield replaces some, and the
    frontier names the reference by what it is."""
    [result] = evaluate(
        [str(tmp_path), "--rule", "--constant", "slower", "--shield", "--episodes", "6", "--num-envs", "3"]
    )
    assert result["variant"] == "slower + shield" and result["ttc"] is None
    assert result["action_shares"]["SLOWER"] == 1.0 and result["shielded_share"] is not None
    [alone] = evaluate(
        [str(tmp_path / "alone"), "--rule", "--constant", "slower", "--episodes", "6", "--num-envs", "3"]
    )
    assert alone["variant"] == "slower" and alone.get("shielded_share") is None
    rows = table({}, "eval.json", [json.loads((tmp_path / "eval.json").read_text())])
    assert any(row.startswith("| slower + shield (reference, 6 episodes) | - | ") for row in rows)
    with pytest.raises(SystemExit) as info:
        evaluate([str(tmp_path), "--constant", "slower"])
    assert info.value.code == 2 and "give --rule as well" in capsys.readouterr().err


def test_training_minutes_and_labels_by_hand(tmp_path, capsys):
    run = Run(tmp_path / "a" / "0", "baseline", 1, {"perf/fps": {64: 32.0, 1024: 512.0}}, {})
    assert training_minutes(run) == pytest.approx(1024 / 512 / 60)
    assert np.isnan(training_minutes(Run(tmp_path, "baseline", 1, {}, {})))
    with pytest.raises(SystemExit):
        main([str(tmp_path / "a"), "--out", str(tmp_path / "out"), "--label", f"{tmp_path / 'b'}=other"])
    assert "--label" in capsys.readouterr().err


def test_a_policy_without_training_logs_is_drawn_and_tabled_but_not_curved(tmp_path, capsys):
    """A refitted or copied policy (a checkpoint and config, no CSV logs) joins the frontier and its table, with no
    training time, and stays out of the learning curves; the report still refuses it."""
    trained = tmp_path / "trained"
    train(compose_cfg(*TINY_ENVPOOL, "logger=csv"), trained / "run")
    copied = tmp_path / "copied" / "run"
    copied.mkdir(parents=True)
    for name in ("config.yaml", "checkpoint.pt"):
        (copied / name).write_bytes((trained / "run" / name).read_bytes())
    for run in (trained / "run", copied):
        evaluate([str(run), "--episodes", "4", "--num-envs", "2"])
    assert (
        json.loads((copied / "eval.json").read_text())["per_episode"]
        == json.loads((trained / "run" / "eval.json").read_text())["per_episode"]
    )  # the same policy on the same episodes
    text = build([trained, tmp_path / "copied"], tmp_path / "out", "eval.json", named={tmp_path / "copied": "copy"})
    rows: dict[str, list[str]] = {}  # the first table's row of each config
    for line in text.splitlines():
        if line.startswith("| "):
            rows.setdefault(line.split(" | ")[0].strip("| "), line.split(" | "))
    assert rows["copy"][1] == "1" and rows["copy"][-1].strip(" |") == "-"
    assert rows["baseline"][-1].strip(" |") != "-"  # the trained run's frames over its last perf/fps
    [sentence] = [line for line in text.splitlines() if line.startswith("No training logs")]
    assert sentence.startswith("No training logs for some runs of `copy` (") and "`baseline`" not in sentence
    assert (tmp_path / "out" / "learning.png").is_file() and (tmp_path / "out" / "frontier.png").is_file()
    with pytest.raises(ConfigError, match="has no CSV logs"):
        load_runs(tmp_path / "copied", [])


def test_the_paired_crash_test_by_hand():
    """Two seeds of 4 episodes: the baseline crashes in episodes 0 and 1 of both; ``safe`` only in episode 1 of seed 1
    (3 crashes in the baseline's alone, none of its own: McNemar p = 2 * 0.5**3 = 0.25); ``same`` copies the
    baseline (no discordant pair: p 1). Holm over the two: 0.5 and 1."""
    from types import SimpleNamespace

    from safedrive.analysis.shared import paired_section

    def run(seed: int, collisions: list[int]):
        evaluation = {"eval_seed": 7, "episodes": 4, "backend": "gym", "num_envs": 1, "train_seed": seed}
        return SimpleNamespace(evaluations={"e.json": evaluation | {"per_episode": {"collisions": collisions}}})

    base = [run(2, [1, 1, 0, 0]), run(1, [1, 1, 0, 0])]
    groups = {"baseline": base, "safe": [run(1, [0, 1, 0, 0]), run(2, [0, 0, 0, 0])], "same": base}
    lines = paired_section(groups, "e.json", "baseline")
    assert "| safe | 8 | 1 | 4 | 0 | 3 | 0.25 | 0.5 |" in lines and "| same | 8 | 4 | 4 | 0 | 0 | 1 | 1 |" in lines
    stripped = {**groups, "safe": [run(1, [0, 1, 0, 0])]}
    del stripped["safe"][0].evaluations["e.json"]["per_episode"]
    assert paired_section(stripped, "e.json", "baseline") == []  # a file without its episodes: no section
