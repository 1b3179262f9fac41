"""The experiment presets: what +experiment=driver changes against Table 1 is what the README's table says, and
+experiment=driver_kickstart, driver_kickstart_early, driver_kickstart_dagger, driver_kickstart_swerve,
driver_scratch and driver_scratch_charged are the command lines that docs/safety/driver.md measured."""

from __future__ import annotations

import re
from pathlib import Path

from conftest import compose_cfg, plain

from safedrive.config.saved import flat

README = Path(__file__).resolve().parents[1] / "README.md"


def changed(*overrides: str) -> dict[str, tuple]:
    default, preset = flat(plain(compose_cfg())), flat(plain(compose_cfg(*overrides)))
    return {key: (default[key], preset[key]) for key in default if default[key] != preset[key]}


def test_the_driver_preset_changes_what_the_readme_table_lists():
    section = README.read_text().split("## PPO settings for driving")[1].split("\n## ")[0]
    rows = re.findall(r"^\| `([a-z_.]+)` \| ([^|]+) \| ([^|]+) \|", section, flags=re.M)
    listed = {key: (float(old.replace(",", "")), float(new.replace(",", ""))) for key, old, new in rows}
    ppo = {key: value for key, value in changed("+experiment=driver").items() if key.startswith("ppo.")}
    assert listed.keys() == ppo.keys()
    for key, (old, new) in ppo.items():
        assert listed[key] == (float(old), float(new)), key
    assert set(changed("+experiment=driver")) - set(ppo) == {"logger.wandb"}  # and CSV on, as it was


def test_the_kickstart_preset_is_the_measured_command_line():
    measured = [
        "+experiment=driver",
        "variant=kickstart",
        "model=attention",
        "model.obs_norm=true",
        "ppo.total_frames=300000",
        "variant.agent.warmup_frames=100000",
        "variant.agent.kl_decay_frames=200000",
    ]
    assert plain(compose_cfg("+experiment=driver_kickstart")) == plain(compose_cfg(*measured))
    early = plain(compose_cfg("+experiment=driver_kickstart_early"))
    held = ["variant.agent.kl_coeff=50", "variant.agent.kl_decay_frames=null", "variant.agent.teacher.change_ttc=20"]
    assert early == plain(compose_cfg(*measured, *held))
    assert early["variant"]["agent"]["kl_decay_frames"] is None
    wide = ["model.embed_sizes=[128,128]", "model.heads=4", "model.hidden_sizes=[128,128]"]
    dagger = plain(compose_cfg("+experiment=driver_kickstart_dagger"))
    assert dagger == plain(compose_cfg(*measured, *held, *wide, "variant.agent.aggregate=300000"))
    assert dagger["variant"]["agent"]["aggregate"] == dagger["ppo"]["total_frames"]  # every state it visits


def test_the_scratch_preset_is_the_measured_command_line_and_has_no_teacher():
    measured = [
        "+experiment=driver",
        "model=attention",
        "model.obs_norm=true",
        "model.closing=true",
        "ppo.gamma=0.95",
        "ppo.total_frames=600000",
        "ppo.lr_schedule=cosine",
    ]
    scratch = plain(compose_cfg("+experiment=driver_scratch"))
    assert scratch == plain(compose_cfg(*measured))
    variant = scratch["variant"]  # plain PPO throughout, and no transform (no shield) in front of the env
    assert variant["agent"] == {"_target_": "safedrive.agents.ppo.PPOAgent"} and variant["transforms"] == {}
    assert scratch["ppo"]["lr_final"] == 0.0


def test_the_charged_preset_is_driver_scratch_with_the_measured_charge():
    measured = ["+experiment=driver_scratch", "env.charge_lane_changes=true", "env.config.lane_change_reward=-0.2"]
    charged = plain(compose_cfg("+experiment=driver_scratch_charged"))
    assert charged == plain(compose_cfg(*measured))
    assert changed("+experiment=driver_scratch_charged").keys() - changed("+experiment=driver_scratch").keys() == {
        "env.charge_lane_changes",
        "env.config.lane_change_reward",
    }
    assert charged["variant"]["transforms"] == {}  # no shield, no teacher: the charge is in the env


def test_the_swerve_preset_is_the_headline_command_line():
    measured = [
        "+experiment=driver_kickstart_dagger",
        "env.charge_lane_changes=true",
        "env.config.lane_change_reward=-0.2",
        "ppo.total_frames=600000",
        "ppo.lr_schedule=cosine",
        "variant.agent.kl_hold_frames=200000",
        "variant.agent.kl_decay_frames=100000",
        "variant.agent.kl_floor=5",
        "variant.agent.teacher.last_ttc=1.5",
        "checkpoint.keep_frames=[400000]",
    ]
    swerve = plain(compose_cfg("+experiment=driver_kickstart_swerve"))
    assert swerve == plain(compose_cfg(*measured))
    dagger = flat(plain(compose_cfg("+experiment=driver_kickstart_dagger")))
    differs = {key for key, value in flat(swerve).items() if dagger.get(key) != value}
    assert differs == {
        "env.charge_lane_changes",
        "env.config.lane_change_reward",
        "ppo.total_frames",
        "ppo.lr_schedule",
        "variant.agent.kl_hold_frames",
        "variant.agent.kl_decay_frames",
        "variant.agent.kl_floor",
        "variant.agent.teacher.last_ttc",
        "checkpoint.keep_frames",
    }


def test_the_safe_driver_preset_is_the_swerve_recipe_stopped_at_400k_with_the_refit_commands_pass():
    """The one-run recipe: ``driver_kickstart_swerve``'s schedule, stopped where its driver was evaluated (400k
    frames, the decay at its floor), and the pass ``safedrive.refit`` gives by default as its last phase."""
    from dataclasses import asdict

    from safedrive.agents.refit import RefitSettings

    recipe = plain(compose_cfg("+experiment=safe_driver"))
    swerve = flat(plain(compose_cfg("+experiment=driver_kickstart_swerve")))
    differs = {key: value for key, value in flat(recipe).items() if swerve.get(key) != value}
    refit = {f"variant.agent.refit.{key}": value for key, value in asdict(RefitSettings()).items()}
    assert differs == {"ppo.total_frames": 400000, "ppo.lr_frames": 600000, **refit}
    assert swerve["ppo.total_frames"] == 600000 and swerve["checkpoint.keep_frames"] == [400000]
    warm, hold, decay = (recipe["variant"]["agent"][k] for k in ("warmup_frames", "kl_hold_frames", "kl_decay_frames"))
    assert warm + hold + decay == 400000  # the teacher term reaches its floor on the last frame
