"""The task-family plugin of docs/writing_a_family.md, built from that page verbatim, installed, listed
and trained through the command line; what it refuses refused before anything is written; a family
that lacks what a family declares listed broken, the others still there.

Each fenced block whose first line is `# my-family/<path>` is written to <path>; nothing else is added,
so a page that leaves out something a stranger needs fails here.
"""

import json

import pytest
from conftest import ROOT, console_script, install_page_plugin, klperbench_cli, page_plugin_files

pytestmark = pytest.mark.xdist_group("family_plugin")  # one worker: the plugin is installed once

PAGE = ROOT / "docs" / "writing_a_family.md"
SHORT = ["train.total_steps=600", "train.start_steps=200", "train.eval_every=300", "train.eval_episodes=2", "agent.batch_size=32"]
SHORT += ["agent.hidden=[32,32]", "log.progress=none", "threads=1"]


def page_files() -> dict[str, str]:
    return page_plugin_files(PAGE, "my-family")


def test_the_page_has_the_whole_plugin_and_examples_holds_the_same():
    files = page_files()
    assert set(files) == {"pyproject.toml", "my_family/__init__.py"}
    example = ROOT / "examples" / "my-family"
    assert sorted(str(p.relative_to(example)) for p in example.rglob("*") if p.is_file() and "__pycache__" not in p.parts) == sorted(files)
    for path, body in files.items():
        assert (example / path).read_text() == body, path


@pytest.fixture(scope="module")
def family_plugin(tmp_path_factory):
    return install_page_plugin(tmp_path_factory, page_files(), "my-family")


@pytest.mark.slow
def test_the_family_is_listed_with_its_tasks(family_plugin, tmp_path):
    help_text = klperbench_cli(["--help"], cwd=tmp_path, env=family_plugin).stdout
    (line,) = [ln for ln in help_text.splitlines() if ln.strip().startswith("pointmass ")]
    assert "Point masses that learn to stop at the origin" in line and "[my-family 0.1.0]" in line
    assert "pointmass-2d" in help_text.split("env: ")[1].splitlines()[0]  # its presets are env= options
    tasks = console_script("klperbench-tasks", [], env=family_plugin)
    assert tasks.returncode == 0, tasks.stderr[-2000:]
    rows = {ln.split()[0]: ln.split() for ln in tasks.stdout.splitlines() if ln.startswith("pointmass-")}
    # env=, family, task, obs, act, steps, goal, observation: measured by making each task
    assert rows["pointmass-2d"][:7] == ["pointmass-2d", "pointmass", "pointmass-2d", "4", "2", "200", "-"]
    assert rows["pointmass-5d"][:7] == ["pointmass-5d", "pointmass", "pointmass-5d", "10", "5", "200", "-"]
    assert "pointmass: env=pointmass-2d env.dims=<n> env.name=<a name of its own>" in tasks.stdout


@pytest.mark.slow
def test_the_family_trains_solo_and_in_a_sweep(family_plugin, tmp_path):
    r = klperbench_cli(["env=pointmass-2d", "buffer=klper", *SHORT, "hydra.run.dir=solo"], cwd=tmp_path, env=family_plugin)
    assert r.returncode == 0, r.stderr[-3000:]
    status = json.loads((tmp_path / "solo" / "status.json").read_text())
    assert status["status"] == "finished" and status["env_step"] == 600
    assert status["versions"]["plugin my-family"] == "0.1.0"  # its version is in the run's provenance
    rows = (tmp_path / "solo" / "eval.csv").read_text().splitlines()
    assert [row.split(",")[0] for row in rows[1:]] == ["0", "300", "600"]
    r = klperbench_cli(["-m", "env=pointmass-2d,pointmass-5d", "++env.friction=0.2", "seed=0,1", *SHORT], cwd=tmp_path, env=family_plugin)
    assert r.returncode == 0, r.stderr[-3000:]
    runs = sorted(tmp_path.glob("outputs/multirun/*/*/status.json"))
    assert len(runs) == 4 and all(json.loads(p.read_text())["status"] == "finished" for p in runs)
    assert sorted({p.parent.name.split("_")[3] for p in runs}) == ["pointmass-2d", "pointmass-5d"]  # 0_td3_klper_pointmass-2d_seed0


@pytest.mark.slow
@pytest.mark.parametrize(
    "overrides,said",
    [
        (["env=pointmass-2d", "env.dims=0"], "env.dims must be >= 1, got 0"),
        (["env=pointmass-2d", "env.friction=1.5"], "env.friction must be in [0, 1), got 1.5"),
        (["env=pointmass-2d", "env.id=Hopper-v5"], "unknown key env.id: did you mean env.family=gymnasium or env.family=robotics"),
        (["env=pointmass-2d", "env.dims=3"], "env.dims=3 changes the task of env=pointmass-2d (dims 2)"),
        (["env=hopper", "env.family=pointmas"], "unknown env.family 'pointmas'; valid choices: dmc, gymnasium, pointmass, robotics"),
    ],
)
def test_what_the_family_refuses_is_refused_before_anything_is_written(family_plugin, tmp_path, overrides, said):
    r = klperbench_cli([*overrides, *SHORT], cwd=tmp_path, env=family_plugin)
    assert r.returncode == 2 and said in r.stderr and r.stderr.count("\n") == 1, r.stderr[-2000:]
    assert not (tmp_path / "outputs").exists()


def test_a_family_that_lacks_what_a_family_declares_is_listed_broken():
    """Each named with what it lacks (the registry lists it broken; every other family stays)."""
    from dataclasses import make_dataclass

    from klperbench import registry
    from klperbench.envs.family import EnvConfig, TaskFamily

    make = classmethod(lambda cls, cfg, seed: None)
    task = classmethod(lambda cls, cfg: "x")
    cases = [
        ({"make": make}, "NoTask does not implement task"),
        ({"make": make, "task": task, "Config": make_dataclass("Flat", [("name", str, "x")])}, "NoTask.Config does not subclass"),
        ({"make": make, "task": task, "identity": ("level",)}, "NoTask.identity must be a tuple of its Config's fields, got ('level',)"),
        ({"make": make, "task": task, "presets": classmethod(lambda cls: {"p": {"level": 1}})}, "presets() gives env=p the key(s) level"),
    ]
    for attributes, said in cases:
        family = type("NoTask", (TaskFamily,), {**attributes, "__qualname__": "NoTask", "Config": attributes.get("Config", EnvConfig)})
        assert said in registry._check_interface("families", family), said
    assert registry._check_interface("families", dict) == "dict has no dataclass attribute `Config` for its parameters"
    assert "(the keys every family has: name, family, max_episode_steps, start_steps)" in registry._check_interface(
        "families", type("NoTask", (TaskFamily,), {**cases[1][0], "__qualname__": "NoTask"})
    )
