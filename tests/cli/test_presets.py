"""Experiment presets (conf/experiment) and their laptop form (budget=laptop)."""

import pytest
from conftest import klperbench_cli
from omegaconf import OmegaConf

from klperbench.families import has_goals

PAPER_TASKS = "hopper,walker2d,halfcheetah,inverted_pendulum,reacher,lunarlander"


def sweep_params(compose, *overrides):
    cfg = compose(list(overrides), return_hydra_config=True)
    return cfg, dict(cfg.hydra.sweeper.params)


@pytest.mark.parametrize("preset,agent,batch", [("paper_td3", "td3", 256), ("paper_ddpg", "ddpg", 64)])
def test_paper_grids(compose, preset, agent, batch):
    cfg, params = sweep_params(compose, f"experiment={preset}")
    assert params == {"env": PAPER_TASKS, "buffer": "klper,per,uniform,klper_random,klper_true_noise,klper_max", "seed": "range(0,5)"}
    assert (cfg.agent.name, cfg.agent.batch_size, cfg.train.total_steps, cfg.train.eval_every, cfg.train.eval_episodes) == (
        agent,
        batch,
        1_000_000,
        5000,
        5,
    )


def test_baselines_preset(compose):
    cfg, params = sweep_params(compose, "experiment=baselines_td3")
    assert params == {"env": PAPER_TASKS, "buffer": "uniform,per,lap,pal,laber,ere,cer,klper,klper_random", "seed": "range(0,5)"}
    assert (cfg.agent.name, cfg.train.total_steps, cfg.train.eval_every) == ("td3", 1_000_000, 5000)
    cfg, params = sweep_params(compose, "experiment=baselines_td3", "budget=laptop")
    assert (cfg.train.total_steps, params["seed"]) == (20000, "range(0,3)")
    for buffer in params["buffer"].split(","):  # every strategy of the grid composes and is a registered option
        assert compose(["experiment=baselines_td3", f"buffer={buffer}"]).buffer.name == buffer


def test_goals_preset(compose):
    cfg, params = sweep_params(compose, "experiment=goals_td3")
    assert params == {
        "env": "fetch-reach-sparse,fetch-push-sparse,point-maze-sparse,ant-maze-sparse",
        "buffer": "uniform,per,lap,klper",
        "seed": "range(0,5)",
    }
    assert (cfg.agent.name, cfg.relabel.name, cfg.relabel.goal_selection, cfg.relabel.fraction) == ("td3", "her", "future", 0.8)
    assert (cfg.train.total_steps, cfg.train.start_steps, cfg.train.eval_every, cfg.train.eval_episodes) == (1_000_000, 1000, 10_000, 10)
    for env in params["env"].split(","):  # every task of the grid is a goal task
        assert has_goals(OmegaConf.to_container(compose(["experiment=goals_td3", f"env={env}"]).env, resolve=True)), env
    cfg, params = sweep_params(compose, "experiment=goals_td3", "budget=laptop")
    assert (cfg.train.total_steps, params["seed"]) == (20000, "range(0,3)")


def test_laptop_budget_shrinks_any_preset(compose):
    cfg, params = sweep_params(compose, "experiment=paper_td3", "budget=laptop")
    assert (cfg.train.total_steps, cfg.train.start_steps, cfg.train.eval_every) == (20000, 1000, 2000)
    assert params["seed"] == "range(0,3)" and params["env"] == PAPER_TASKS


def test_ablation_presets(compose):
    cfg, params = sweep_params(compose, "experiment=ablation_n")
    assert cfg.buffer.name == "klper" and params["buffer.n_candidates"] == "1,2,4,8,16"
    cfg, params = sweep_params(compose, "experiment=ablation_sigma")
    options = params["klper_reference"].split(",")
    assert options == [
        "sigma_0.01",
        "sigma_0.04",
        "sigma_0.05",
        "sigma_0.1",
        "sigma_0.2",
        "sigma_0.5",
        "control_uniform",
        "control_klper_random",
    ]
    arms = {o: compose(["experiment=ablation_sigma", f"klper_reference={o}"]).buffer for o in options}
    assert [(b.name, b.get("reference"), b.get("sigma")) for b in arms.values()] == [
        ("klper", "isotropic", s) for s in (0.01, 0.04, 0.05, 0.1, 0.2, 0.5)
    ] + [("uniform", None, None), ("klper_random", "isotropic", 0.2)]
    # no two arms train the same runs (the true-noise reference was sigma_0.01's at action scale 1)
    assert len({str(dict(b)) for b in arms.values()}) == len(options)
    assert compose(["experiment=ablation_sigma", "klper_reference=true_noise"]).buffer.reference == "exploration_noise"
    cfg, params = sweep_params(compose, "experiment=study_td3")  # docs/study_td3: what it was run with
    assert params == {"env": "halfcheetah,hopper", "buffer": "uniform,per,klper,klper_random,klper_true_noise", "seed": "range(0,3)"}
    assert (cfg.agent.name, cfg.train.total_steps, cfg.train.start_steps, cfg.train.eval_every, cfg.train.eval_episodes) == (
        "td3",
        100_000,
        25_000,
        5000,
        5,
    )
    cfg, params = sweep_params(compose, "experiment=dmc")
    assert params["env"].split(",")[0] == "cheetah-run" and cfg.train.total_steps == 500_000


@pytest.mark.slow
def test_a_preset_runs_from_the_command_line(tmp_path):
    # the preset's grid, narrowed on the command line (command-line values win over the preset's)
    r = klperbench_cli(
        [
            "-m",
            "experiment=ablation_sigma",
            "budget=laptop",
            "env=inverted_pendulum",
            "seed=0",
            "klper_reference=sigma_0.05,control_uniform",
            "train.total_steps=300",
            "train.start_steps=100",
            "train.eval_every=300",
            "train.eval_episodes=1",
            "agent.batch_size=16",
            "buffer.capacity=1000",
            "log.progress=none",
        ],
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    runs = sorted(tmp_path.glob("outputs/multirun/ablation_sigma/*/*/status.json"))
    assert len(runs) == 2 and all('"finished"' in p.read_text() for p in runs)


def test_the_preregistered_claim_preset_is_the_docs_design(compose):
    """docs/preregistration.md: TD3, the paper's six tasks, KLPER against PER, LAP and uniform, 10 seeds,
    1M steps, evaluation every 5,000 steps over 10 episodes; and the power plan it cites."""
    import subprocess
    import sys
    from pathlib import Path

    cfg, params = sweep_params(compose, "experiment=claim_klper")
    assert params == {"env": PAPER_TASKS, "buffer": "klper,per,lap,uniform", "seed": "range(0,10)"}
    assert (cfg.agent.name, cfg.train.total_steps, cfg.train.eval_every, cfg.train.eval_episodes) == ("td3", 1_000_000, 5000, 10)
    root = Path(__file__).resolve().parents[2]
    r = subprocess.run([sys.executable, str(root / "benchmarks" / "power_plan.py")], capture_output=True, text=True, check=True)
    doc = (root / "docs" / "preregistration.md").read_text()
    for line in r.stdout.splitlines()[:12]:  # the plan printed in the doc is the script's, as it runs today
        assert line in doc, line
    assert "plan: 10 seeds per arm" in r.stdout and "240 runs" in r.stdout
