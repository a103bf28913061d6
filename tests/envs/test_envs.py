"""Every offered task: made, seeded, stepped, with the documented spaces and time-limit semantics."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import TINY, console_script, klperbench_cli
from omegaconf import OmegaConf

from klperbench.agents.base import ActionSpec, Actor
from klperbench.cli.tasks import presets
from klperbench.envs.builtin import DMCConfig
from klperbench.errors import ConfigError
from klperbench.families import make_env

NAMES = list(presets())
EXPECTED = {  # name: (family, obs size, action size, episode steps) as documented in the README
    "hopper": ("gymnasium", 11, 3, 1000),
    "walker2d": ("gymnasium", 17, 6, 1000),
    "halfcheetah": ("gymnasium", 17, 6, 1000),
    "inverted_pendulum": ("gymnasium", 4, 1, 1000),
    "reacher": ("gymnasium", 10, 2, 50),
    "lunarlander": ("gymnasium", 8, 2, 1000),
    "pendulum": ("gymnasium", 3, 1, 200),
    "cheetah-run": ("dmc", 17, 6, 1000),
    "walker-walk": ("dmc", 24, 6, 1000),
    "walker-run": ("dmc", 24, 6, 1000),
    "hopper-stand": ("dmc", 15, 4, 1000),
    "hopper-hop": ("dmc", 15, 4, 1000),
    "finger-spin": ("dmc", 9, 2, 1000),
    "reacher-easy": ("dmc", 6, 2, 1000),
    "reacher-hard": ("dmc", 6, 2, 1000),
    "cartpole-swingup": ("dmc", 5, 1, 1000),
    "ball_in_cup-catch": ("dmc", 8, 2, 1000),
    "quadruped-run": ("dmc", 78, 12, 1000),
    "humanoid-walk": ("dmc", 67, 21, 1000),
    "fetch-reach": ("robotics", 13, 4, 50),
    "fetch-push": ("robotics", 28, 4, 50),
    "point-maze": ("robotics", 6, 2, 300),
    "ant-maze": ("robotics", 107, 8, 700),
    "fetch-reach-sparse": ("robotics", 13, 4, 50),
    "fetch-push-sparse": ("robotics", 28, 4, 50),
    "fetch-slide-sparse": ("robotics", 28, 4, 50),
    "fetch-pick-and-place-sparse": ("robotics", 28, 4, 50),
    "point-maze-sparse": ("robotics", 6, 2, 300),
    "ant-maze-sparse": ("robotics", 107, 8, 700),
    "adroit-door": ("robotics", 39, 28, 200),
    "adroit-hammer": ("robotics", 46, 26, 200),
    "adroit-pen": ("robotics", 45, 24, 200),
    "adroit-relocate": ("robotics", 39, 30, 200),
}


def test_every_config_is_documented():
    assert sorted(NAMES) == sorted(EXPECTED)


def env_cfg(compose, name, *overrides):
    return compose([f"env={name}", *overrides]).env


@pytest.mark.parametrize("name", NAMES)
def test_task_makes_seeds_and_steps(compose, name):
    family, obs_dim, act_dim, steps = EXPECTED[name]
    cfg = env_cfg(compose, name)
    assert cfg.family == family
    from klperbench.cli.compose import env_configs

    with env_configs() as env_config:  # klperbench-tasks' composition of the env group alone: the same node
        alone = env_config(name)
        assert OmegaConf.to_container(alone) == OmegaConf.to_container(cfg) and OmegaConf.get_type(alone) is OmegaConf.get_type(cfg)
    env = make_env(cfg, seed=0)
    assert env.observation_space.shape == (obs_dim,) and env.observation_space.dtype == np.float32
    assert isinstance(env.action_space, gym.spaces.Box) and env.action_space.shape == (act_dim,)
    first, _ = env.reset(seed=123)
    assert first.dtype == np.float32 and first.shape == (obs_dim,) and np.isfinite(first).all()
    # the same seed gives the same first observation, in a separately made env too
    again, _ = make_env(cfg, seed=0).reset(seed=123)
    np.testing.assert_array_equal(first, again)
    # random actions and agent actions
    spec = ActionSpec(torch.as_tensor(env.action_space.low), torch.as_tensor(env.action_space.high))
    actor = Actor(obs_dim, act_dim, [32], spec)
    obs = first
    for i in range(10):
        if i % 2:
            action = env.action_space.sample()
        else:
            action = actor(torch.as_tensor(obs)).detach().numpy()
        assert env.action_space.contains(action.astype(np.float32))
        obs, reward, terminated, truncated, info = env.step(action)
        assert obs.dtype == np.float32 and obs.shape == (obs_dim,)
        assert np.isfinite(float(reward)) and isinstance(terminated, bool) and isinstance(truncated, bool)
        if terminated or truncated:
            obs, _ = env.reset()
    if family == "robotics":
        assert "is_success" in info
    env.close()


@pytest.mark.parametrize("name", NAMES)
def test_time_limit_arrives_as_truncation(compose, name):
    family, _, _, steps = EXPECTED[name]
    # dm-control: the suite's own 1000-step limit; the others: their limit, shortened to keep CI fast
    limit = steps if family == "dmc" else 7
    overrides = [] if family == "dmc" else ["env.max_episode_steps=7"]
    env = make_env(env_cfg(compose, name, *overrides), seed=1)
    env.reset(seed=1)
    # zero actions (a task's do-nothing) rarely end an episode early; where one ends it, skip
    zero = np.clip(np.zeros(env.action_space.shape, np.float32), env.action_space.low, env.action_space.high)
    for n in range(1, limit + 1):
        _, _, terminated, truncated, _ = env.step(zero)
        if terminated:
            pytest.skip(f"{name} terminated at step {n} before its time limit")
        if n < limit:
            assert not truncated, f"{name} truncated early at step {n}"
    assert truncated and not terminated


def test_dmc_action_repeat_and_generic_task(compose):
    cfg = env_cfg(compose, "dmc", "env.domain=fish", "env.task=swim", "env.action_repeat=4")
    assert cfg.name == "fish-swim"
    env = make_env(cfg, seed=0)
    env.reset(seed=0)
    n = 0
    while True:
        n += 1
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            break
    assert n == 250 and truncated  # 1000 physics-control steps in blocks of 4


def test_dmc_observation_is_the_spec_order_concatenated():
    from dm_control import suite

    env = make_env(DMCConfig(name="w", domain="walker", task="walk"), seed=0)
    obs, _ = env.reset(seed=5)
    raw = suite.load("walker", "walk", task_kwargs={"random": 5}).reset().observation
    assert env.unwrapped.observation_keys() == list(raw.keys()) == ["orientations", "height", "velocity"]
    np.testing.assert_allclose(obs, np.concatenate([np.ravel(raw[k]) for k in raw]).astype(np.float32))


def test_fetch_needs_and_gets_the_joint_type_fix(compose):
    import mujoco
    from gymnasium_robotics.utils import mujoco_utils

    env = make_env(env_cfg(compose, "fetch-reach"), seed=0)
    env.reset(seed=0)  # works with the fix applied by make_env
    patched = mujoco_utils.mujoco
    try:
        mujoco_utils.mujoco = mujoco  # the library as shipped
        with pytest.raises(AssertionError):
            env.reset(seed=0)
    finally:
        mujoco_utils.mujoco = patched


@pytest.mark.parametrize(
    "overrides,message",
    [
        (["env=dmc", "env.domain=cheetha", "env.task=run"], "env.domain='cheetha' is not a dm-control suite domain; near matches: cheetah"),
        (["env=dmc", "env.domain=walker", "env.task=jog"], "env.task='jog' is not a task of domain 'walker'"),
        (["env=robotics", "env.id=FetchRechDense-v4"], "near matches: FetchReachDense-v4"),
        (["env=gymnasium", "env.id=Walker2d-v9"], "near matches: Walker2d-v5, Walker2d-v4"),
        (["env=gymnasium", "env.id=Hoper-v5"], "near matches: Hopper-v5, Hopper-v4, "),  # not -v3/-v2: they need mujoco-py
    ],
)
def test_unknown_tasks_list_near_matches(compose, overrides, message):
    with pytest.raises(ConfigError, match=None) as err:
        make_env(compose(overrides).env, seed=0)
    assert message in str(err.value)


@pytest.mark.parametrize(
    "overrides,message",
    [
        (
            ["env=inverted_pendulum", "env.action_repeat=2"],
            "unknown key env.action_repeat: did you mean env.family=dmc (it has action_repeat)? "
            "env has name, family, max_episode_steps, start_steps, id, kwargs",
        ),
        (
            ["env=walker-walk", "env.obs_keys=[observation]"],
            "unknown key env.obs_keys: did you mean env.family=robotics (it has obs_keys)?",
        ),
        (["env=hopper", "env.family=nope"], "unknown env.family 'nope'; valid choices: dmc, gymnasium, robotics"),
        (["env=walker-walk", "env.action_repeat=0"], "env.action_repeat must be >= 1, got 0"),
    ],
)
def test_a_key_or_value_the_family_does_not_have_is_refused_by_the_command_line(overrides, message):
    """Each family declares its own keys (envs/builtin.py): another family's key is named with the
    family that has it, an unknown family with the valid ones, a value out of range by the family."""
    from klperbench.cli.preflight import check_command

    with pytest.raises(ConfigError) as err:
        check_command(overrides)
    assert message in str(err.value), str(err.value)


def test_task_listing_command(tmp_path):

    r = console_script("klperbench-tasks", [], tmp_path)
    assert r.returncode == 0, r.stderr
    lines = {line.split()[0]: line.split() for line in r.stdout.splitlines() if line and line.split()[0] in EXPECTED}
    assert sorted(lines) == sorted(EXPECTED)
    for name, (family, obs, act, steps) in EXPECTED.items():
        assert lines[name][1] == family and lines[name][3:6] == [str(obs), str(act), str(steps)]
    goals = {name: line[6] for name, line in lines.items()}
    assert goals["fetch-reach-sparse"] == goals["fetch-push-sparse"] == goals["fetch-reach"] == "3-d"
    assert goals["point-maze-sparse"] == goals["ant-maze-sparse"] == "2-d"
    assert goals["hopper"] == goals["adroit-door"] == goals["cheetah-run"] == "-"
    r = console_script("klperbench-tasks", ["--goals"], tmp_path)
    listed = [line.split()[0] for line in r.stdout.splitlines() if line and line.split()[0] in EXPECTED]
    assert r.returncode == 0 and listed == sorted(n for n, g in goals.items() if g != "-"), r.stdout


@pytest.mark.slow
def test_multirun_across_families(tmp_path):
    from klperbench.recording.read import read_recording
    from klperbench.recording.table import read_eval_table

    tiny = [a for a in TINY if not a.startswith("env=")]
    r = klperbench_cli(
        [
            "-m",
            "env=inverted_pendulum,cartpole-swingup,fetch-reach",
            *tiny,
            "train.total_steps=400",
            "train.eval_every=400",
            "train.eval_episodes=1",
        ],
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    dirs = sorted(p.parent for p in tmp_path.glob("outputs/multirun/*/*/status.json"))
    assert [d.name.split("_seed")[0].split("_", 3)[-1] for d in dirs] == ["inverted_pendulum", "cartpole-swingup", "fetch-reach"]
    assert "[absl]" not in r.stdout + r.stderr  # dm_control's INFO lines on import, silenced in envs/dmc.py
    for d in dirs:
        assert '"finished"' in (d / "status.json").read_text()
        assert "[absl]" not in (d / "klperbench.log").read_text()
        rec = read_recording(d / "recording.rrd")
        table = read_eval_table(d / "eval.csv")
        assert rec.scalars["eval/return"][1].tolist() == [row["return_mean"] for row in table]
        assert "kl/trained_batch" in rec.scalars
        if "fetch" in d.name:  # success rate beside the return, where the task reports it
            assert rec.scalars["eval/success_rate"][1].tolist() == [row["success_rate"] for row in table]
            assert "train/episode_success" in rec.scalars
        else:
            assert "eval/success_rate" not in rec.scalars and table[0]["success_rate"] is None


@pytest.mark.parametrize("name", ["point-maze", "ant-maze"])
def test_a_maze_leaves_no_model_file_in_the_temp_dir(compose, name, tmp_path, monkeypatch):
    """gymnasium-robotics writes each maze's generated model to the temp dir and never deletes it;
    make_env deletes it once MuJoCo has read it, and the env still resets and steps."""
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    env = make_env(env_cfg(compose, name), seed=0)
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    env.reset(seed=1)
    _, reward, *_ = env.step(env.action_space.sample())
    assert np.isfinite(reward)


def conf_env_presets() -> dict[str, dict]:
    import yaml
    from conftest import ROOT

    return {p.stem: yaml.safe_load(p.read_text()) for p in sorted((ROOT / "conf" / "env").glob("*.yaml"))}


def test_a_named_preset_made_to_train_another_task_is_caught_with_the_presets_that_name_it():
    from klperbench.envs.naming import renamed_task

    presets = conf_env_presets()
    hopper = dict(presets["hopper"])
    assert renamed_task(hopper, "hopper", presets) is None  # the preset as it is
    assert renamed_task({**hopper, "id": "Hopper-v4", "name": "hopper-v4"}, "hopper", presets) is None  # renamed with it
    assert renamed_task({"name": "Ant-v5", "family": "gymnasium", "id": "Ant-v5"}, "gymnasium", presets) is None  # named by its id
    assert renamed_task({**hopper, "kwargs": {"ctrl_cost_weight": 0.0}}, "hopper", presets) is None  # the same task, other settings
    assert renamed_task({**hopper, "id": "Hopper-v4"}, "hopper", presets) == (
        "env.id=Hopper-v4 changes the task of env=hopper (id Hopper-v5), but its runs would still be named 'hopper' and "
        "averaged with hopper's in reports; use env=gymnasium env.id=Hopper-v4 (named by the task itself), or name the task: "
        "env.name=NAME"
    )
    walk = dict(presets["walker-walk"])
    said = renamed_task({**walk, "domain": "cheetah", "task": "run"}, "walker-walk", presets)
    assert said.startswith("env.domain=cheetah env.task=run changes the task of env=walker-walk (domain walker, task walk)")
    assert said.endswith(
        "use env=cheetah-run, env=dmc env.domain=cheetah env.task=run (named by the task itself), or name the task: env.name=NAME"
    )
    said = renamed_task({**presets["fetch-reach"], "id": "FetchPushDense-v4"}, "fetch-reach", presets)
    assert "use env=fetch-push, env=robotics env.id=FetchPushDense-v4 (named by the task itself)" in said


def test_task_exists_in_each_family_without_making_it():
    from klperbench.families import task_exists

    assert task_exists({"family": "gymnasium", "id": "Walker2d-v5"}) and not task_exists({"family": "gymnasium", "id": "Hoper-v5"})
    assert task_exists({"family": "dmc", "domain": "walker", "task": "run"})
    assert not task_exists({"family": "dmc", "domain": "walker", "task": "fly"})
    assert task_exists({"family": "robotics", "id": "FetchPushDense-v4"}) and not task_exists({"family": "robotics", "id": None})
