"""The sweep report: figures that decode, a final table with tests, and its arithmetic by hand."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest

from safedrive.analysis.learning import curve_matrix, trailing_mean
from safedrive.analysis.plots import band
from safedrive.analysis.runs import Run
from safedrive.common.metric_names import EVAL_METRICS as METRICS
from safedrive.report import Cutoff, final_table, main, stable_lengths, training_table

FIGURES = {
    "fig1_baseline.png": (400, 1100),
    "fig2_soft.png": (400, 1100),
    "fig3_hard.png": (400, 1100),
    "fig4_episode_length.png": (450, 700),
    "fig5_collisions.png": (450, 700),
}


@pytest.mark.slow
def test_report_writes_decodable_figures_and_the_final_table(evaluated_sweep, tmp_path, capsys):
    sweep, _ = evaluated_sweep
    reference = tmp_path / "slower_shield.json"  # the fields of an evaluate --rule result that the curves read
    metrics = {"env_return": {"mean": 71.0}, "collisions_per_100km": {"mean": 10.3}}
    reference.write_text(
        json.dumps({"variant": "slower + shield", "episodes": 1000, "eval_seed": 1, "metrics": metrics})
    )
    out = [
        "--out",
        str(tmp_path / "report"),
        "--smooth",
        "1",
        "--eval-file",
        "eval.json",
        "--reference",
        str(reference),
    ]
    main([str(sweep), *out])
    for name, size in (FIGURES | {"learning.png": (400, 1100)}).items():
        image = imageio.imread(tmp_path / "report" / name)
        assert image.shape[:2] == size, name
        pixels = image[..., :3].reshape(-1, 3)
        assert len(np.unique(pixels, axis=0)) > 50 and pixels.std() > 10, name  # drawn, not blank
    text = (tmp_path / "report" / "report.md").read_text()
    assert capsys.readouterr().out.strip() == text.strip()
    assert "| PPO-Baseline | 1, 2 | 2 |" in text
    line = "- reference slower + shield (1000 episodes, eval seed 1): env return 71.0, 10.3 collisions per 100 km"
    assert line in text.splitlines() and "![learning curves](learning.png)" in text
    for name in FIGURES:
        assert f"({name})" in text
    table = [line for line in text.splitlines() if line.startswith("| ") and "[" in line and "`" not in line]
    assert len(table) == len(METRICS)  # one row per metric, three variant columns
    training = [line for line in text.splitlines() if line.startswith("| `train/")]
    assert len(training) == 4 and all(line.count("[") == 3 for line in training)
    assert all(line.count("[") == 3 for line in table)
    tests = [line for line in text.splitlines() if " - PPO-" in line]
    assert len(tests) == 3 * len(METRICS)


def run(variant: str, seed: int, length: dict[int, float], episodes: dict[int, float], env_return: float) -> Run:
    scalars = {
        "train/episode_length": length,
        "train/episodes": episodes,
        "train/episode_return": length,
        "train/env_return": length,
        "train/collisions_per_episode": length,
    }
    evaluation = {"metrics": {m: {"mean": env_return if m == "env_return" else 1.0} for m in METRICS}}
    return Run(Path(f"{variant}{seed}"), variant, seed, scalars, {"eval.json": evaluation})


def test_curves_over_seeds_by_hand():
    a = run("soft", 1, {10: 2.0, 20: 4.0, 30: 6.0}, {10: 1, 20: 1, 30: 1}, 0.0)
    b = run("soft", 2, {10: 4.0, 30: 10.0}, {10: 1, 20: 0, 30: 1}, 0.0)  # no episode ended at 20
    frames, matrix = curve_matrix([a, b], "train/episode_length", window=1)
    assert frames.tolist() == [10, 20, 30]
    np.testing.assert_array_equal(matrix, [[2.0, 4.0], [4.0, np.nan], [6.0, 10.0]])
    mean, low, high = band(matrix)
    half = 12.706204736174707 * np.sqrt(2.0) / np.sqrt(2)  # t(0.975, 1) * sd([2, 4]) / sqrt(2)
    assert mean.tolist() == [3.0, 4.0, 8.0]
    assert low[0] == pytest.approx(3.0 - half) and high[0] == pytest.approx(3.0 + half)
    assert low[1] == high[1] == 4.0  # one seed: no band
    np.testing.assert_allclose(trailing_mean(np.array([1.0, np.nan, 3.0, 5.0]), 2), [1.0, np.nan, 3.0, 4.0])


def test_figure_4_cut_off_by_hand():
    a = run("hard", 1, {10: 5.0, 20: 6.0, 30: 7.0, 40: 8.0}, {10: 50, 20: 30, 30: 10, 40: 10}, 0.0)
    assert stable_lengths([a], Cutoff(fraction=0.5)).tolist() == [7.0, 8.0]  # frames > 20
    assert stable_lengths([a], Cutoff(episodes=70)).tolist() == [6.0, 7.0, 8.0]  # past 70 episodes: 80, 90, 100
    assert Cutoff(episodes=70).label == "after episode 70"


def test_final_table_and_tests_by_hand():
    groups = {
        "baseline": [run("baseline", s, {1: 1.0}, {1: 1}, r) for s, r in ((1, 1.0), (2, 2.0), (3, 3.0))],
        "hard": [run("hard", s, {1: 1.0}, {1: 1}, r) for s, r in ((1, 4.0), (2, 5.0), (3, 6.0), (4, 7.0))],
    }
    cells, tests = final_table(groups, "eval.json")
    assert cells["baseline"]["env_return"][:1] == (2.0,) and cells["hard"]["env_return"][3] == 4
    [test] = [t for t in tests if t["metric"] == "env_return"]
    assert test["diff"] == -3.5 and test["p_holm"] == pytest.approx(test["p"])  # one pair: no correction
    assert 0 < test["p"] < 0.05
    same = [t for t in tests if t["metric"] == "episode_length"]
    assert same[0]["p"] == 1.0  # identical values on both sides


@pytest.mark.slow
def test_bad_input_is_one_line(evaluated_sweep, tmp_path, capsys):
    sweep, _ = evaluated_sweep
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit) as info:
        main([str(tmp_path / "empty")])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: no runs in {tmp_path / 'empty'}: looked for */config.yaml with CSV logs in */csv/scalars/"
    partial = tmp_path / "partial"
    for name in ("0_baseline_seed1", "1_baseline_seed2"):
        shutil.copytree(sweep / name, partial / name, ignore=shutil.ignore_patterns("wandb"))
    (partial / "1_baseline_seed2" / "eval.json").unlink()
    with pytest.raises(SystemExit):
        main([str(partial)])
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "1 runs lack eval.json" in err and "1_baseline_seed2" in err


def test_end_of_training_table_by_hand():
    a = run("soft", 1, {10: 1.0, 20: 3.0, 30: 5.0}, {10: 1, 20: 1, 30: 1}, 0.0)
    b = run("soft", 2, {10: 2.0, 20: 4.0, 30: 8.0}, {10: 1, 20: 1, 30: 1}, 0.0)
    lines = training_table({"soft": [a, b]}, last=2)
    row = next(line for line in lines if line.startswith("| `train/episode_length`"))
    half = 12.706204736174707 * np.std([4.0, 6.0], ddof=1) / np.sqrt(2)  # seeds' last-2 means: 4 and 6
    assert row == f"| `train/episode_length` | 5 [{5 - half:.3g}, {5 + half:.3g}] |"
