"""The agent plugin of docs/writing_an_agent.md, built from that page verbatim, installed and trained
with: solo, in fp64, with KLPER, as ensemble members (the one-by-one path of member.OneByOne); what it
does not declare refused before anything is written; a broken agent plugin named with its method.

Each fenced block whose first line is `# my-agent/<path>` is written to <path>; nothing else is added,
so a page that leaves out something a stranger needs fails here.
"""

import json

import pytest
from conftest import AGENTS, ROOT, TINY, install_page_plugin, klperbench_cli, page_plugin_files, recorded_series

# one pytest-xdist worker for the module, so the plugin is installed once (module fixture)
pytestmark = pytest.mark.xdist_group("agent_plugin")

PAGE = ROOT / "docs" / "writing_an_agent.md"


def page_files() -> dict[str, str]:
    return page_plugin_files(PAGE, "my-agent")


def test_the_page_has_the_whole_plugin_and_examples_holds_the_same():
    files = page_files()
    assert set(files) == {"pyproject.toml", "my_agent/__init__.py"}
    example = ROOT / "examples" / "my-agent"
    assert sorted(str(p.relative_to(example)) for p in example.rglob("*") if p.is_file() and "__pycache__" not in p.parts) == sorted(files)
    for path, body in files.items():
        assert (example / path).read_text() == body, path


@pytest.fixture(scope="module")
def agent_plugin(tmp_path_factory):
    return install_page_plugin(tmp_path_factory, page_files(), "my-agent")


def finished(run_dir) -> dict:
    status = json.loads((run_dir / "status.json").read_text())
    assert status["status"] == "finished", status
    return status


@pytest.mark.slow
def test_the_agent_plugin_is_listed_and_trains_solo_and_in_fp64(agent_plugin, tmp_path):
    help_text = klperbench_cli(["--help"], cwd=tmp_path, env=agent_plugin).stdout
    (line,) = [ln for ln in help_text.splitlines() if ln.strip().startswith("plain_ddpg ")]
    assert "DDPG in plain PyTorch" in line and "my-agent 0.1.0" in line
    for i, extra in enumerate([[], ["precision=fp64"]]):
        r = klperbench_cli(["agent=plain_ddpg", "buffer=per", *TINY, f"hydra.run.dir=run{i}", *extra], cwd=tmp_path, env=agent_plugin)
        assert r.returncode == 0, r.stderr[-3000:]
        assert finished(tmp_path / f"run{i}")["env_step"] == 600
    from klperbench.recording.read import read_recording

    scalars = read_recording(tmp_path / "run0" / "recording.rrd").scalars
    assert {"loss/critic", "loss/actor", "kl/trained_batch", "offpolicy/trained_batch"} <= set(scalars)


@pytest.mark.slow
def test_agent_plugin_members_train_one_by_one_in_an_ensemble_with_klper(agent_plugin, tmp_path):
    """Two seeds under the ensemble launcher: one group, its members acted for, ranked and updated
    one after the other; KLPER with the N and sigma the user set (the plugin declares none)."""
    r = klperbench_cli(
        [
            "-m",
            "agent=plain_ddpg",
            "buffer=klper",
            "buffer.n_candidates=3",
            "buffer.sigma=0.1",
            "seed=0,1",
            "hydra/launcher=ensemble",
            "hydra.launcher.max_members=2",
            *TINY,
        ],
        cwd=tmp_path,
        env=agent_plugin,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    runs = sorted(p.parent for p in tmp_path.glob("outputs/multirun/*/*/status.json"))
    assert len(runs) == 2 and all(finished(run)["members_together"] == 2 for run in runs)
    assert "training 2 runs together (plain_ddpg declares no stacked update: one member after the other)" in r.stderr


@pytest.mark.parametrize(
    "args,message",
    [
        (
            ["precision=bf16"],
            "precision=bf16: agent 'plain_ddpg' (my-agent 0.1.0) trains in fp32, fp64 only (its class attribute precisions)",
        ),
        (["scoring_precision=bf16"], "scoring_precision=bf16: agent 'plain_ddpg' (my-agent 0.1.0) trains in fp32, fp64 only"),
        (
            ["buffer=klper"],
            "agent 'plain_ddpg' declares no KLPER default for n_candidates (its class attribute klper_defaults): "
            "set buffer.n_candidates and buffer.sigma",
        ),
        (["buffer=klper", "buffer.n_candidates=4"], "agent 'plain_ddpg' declares no KLPER default for sigma"),
        (
            ["agent.policy_noise=0.2"],
            "unknown key agent.policy_noise: did you mean agent.expl_noise? agent has name, "
            "batch_size, start_steps, gamma, tau, hidden, actor_lr, critic_lr, expl_noise",
        ),
        (["agent.expl_noise=-1"], "agent.expl_noise must be >= 0, got -1.0"),
        (
            ["buffer=laber"],
            "buffer=laber scores candidates by the critics' TD errors, which agent 'plain_ddpg' (my-agent 0.1.0) "
            "does not give (its method td_errors)",
        ),
        (
            ["buffer=lap"],
            "buffer=lap trains the critics on its own loss, which agent 'plain_ddpg' (my-agent 0.1.0) does not take "
            "(its class attribute custom_losses, and update's per_sample argument)",
        ),
    ],
)
def test_what_the_agent_plugin_does_not_declare_is_refused(agent_plugin, tmp_path, args, message):
    r = klperbench_cli(["agent=plain_ddpg", *TINY, *args], cwd=tmp_path, env=agent_plugin)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip() == f"klperbench: error: {message}" or message in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "outputs").exists()


def test_an_agent_without_exploration_std_cannot_take_the_true_noise_reference():
    from omegaconf import OmegaConf

    from klperbench import capabilities
    from klperbench.agents.base import Agent
    from klperbench.cli.preflight import check_agent_supports
    from klperbench.errors import ConfigError
    from klperbench.registry import Entry

    class Bare(Agent):
        """No exploration_std."""

    own = type("Own", (Bare,), {"exploration_std": property(lambda s: 1)})
    assert not capabilities.of_agent(Bare).has("exploration_std") and capabilities.of_agent(own).has("exploration_std")
    cfg = OmegaConf.create(
        {"agent": {"name": "bare"}, "buffer": {"name": "klper_true_noise", "reference": "exploration_noise"}, "precision": "fp32"}
    )
    with pytest.raises(
        ConfigError, match="needs the agent's exploration_std, which agent 'bare' .* does not declare: use buffer.reference=isotropic"
    ):
        check_agent_supports(Entry("agents", "bare", "m:Bare", "bare 1.0", Bare), cfg)


PAIRINGS = [  # what plain_ddpg (examples/my-agent) does not offer, as the command line and the Python API refuse it
    (["buffer=lap"], "buffer=lap trains the critics on its own loss, which agent 'plain_ddpg' (my-agent 0.1.0) does not take"),
    (["buffer=laber"], "buffer=laber scores candidates by the critics' TD errors, which agent 'plain_ddpg' (my-agent 0.1.0) does not give"),
    (["buffer=uniform", "precision=bf16"], "precision=bf16: agent 'plain_ddpg' (my-agent 0.1.0) trains in fp32, fp64 only"),
    (["buffer=uniform", "buffer.n_step=3"], "buffer.n_step=3: agent 'plain_ddpg' (my-agent 0.1.0) does not declare n-step targets"),
]


@pytest.fixture(scope="module")
def api_refusals(agent_plugin, tmp_path_factory) -> dict[tuple, str]:
    """What compose, then Trainer, raises for each pairing: one new interpreter with the plugin on its path
    (a process such as a user's script) tries them all, a message (or what it trained) per pairing."""
    import json
    import os
    import subprocess
    import sys

    folder = tmp_path_factory.mktemp("api")
    script = (
        "import json, sys\n"
        "from klperbench.cli.compose import compose\n"
        "from klperbench.errors import ConfigError\n"
        "from klperbench.run.train import Trainer\n"
        "said = []\n"
        "for i, overrides in enumerate(json.loads(sys.argv[1])):\n"
        "    try:\n"
        "        Trainer(compose(overrides), f'{sys.argv[2]}/{i}')\n"
        "    except ConfigError as e:\n"
        "        said.append(str(e))\n"
        "    else:\n"
        "        said.append('the Python API trained what the command line refused')\n"
        "print(json.dumps(said))\n"
    )
    pairings = [["agent=plain_ddpg", *TINY, *args] for args, _ in PAIRINGS]
    api = subprocess.run(
        [sys.executable, "-c", script, json.dumps(pairings), str(folder)],
        env={**os.environ, **agent_plugin},
        capture_output=True,
        text=True,
    )
    assert api.returncode == 0, api.stderr[-2000:]
    return dict(zip([tuple(args) for args, _ in PAIRINGS], json.loads(api.stdout)))


@pytest.mark.parametrize("args,message", PAIRINGS, ids=[" ".join(a) for a, _ in PAIRINGS])
def test_compose_and_trainer_refuse_the_pairs_the_command_line_refuses(agent_plugin, api_refusals, tmp_path, args, message):
    """capabilities.check_pairing, from both doors: the command line's preflight and TrainingRun (compose, then
    Trainer), one message."""
    overrides = ["agent=plain_ddpg", *TINY, *args]
    r = klperbench_cli(overrides, cwd=tmp_path, env=agent_plugin)
    assert r.returncode == 2 and message in r.stderr, r.stderr[-2000:]
    said = r.stderr.strip().splitlines()[-1].removeprefix("klperbench: error: ")
    assert api_refusals[tuple(args)] == said


@pytest.fixture
def broken_agent_site(tmp_path):
    """A distribution 'half-agent 0.2' declaring an agent class without `update`."""
    pkg = tmp_path / "half_agent.py"
    pkg.write_text("from klperbench.agents.base import Agent\n\n\nclass Half(Agent):\n    update = None\n")
    dist = tmp_path / "half_agent-0.2.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: half-agent\nVersion: 0.2\n")
    (dist / "entry_points.txt").write_text("[klperbench.agents]\nhalf = half_agent:Half\n")
    return {"PYTHONPATH": str(tmp_path)}


def test_an_agent_plugin_missing_a_method_is_named_and_the_others_listed(broken_agent_site, tmp_path):
    help_text = klperbench_cli(["--help"], cwd=tmp_path, env=broken_agent_site).stdout
    (line,) = [ln for ln in help_text.splitlines() if ln.strip().startswith("half ")]
    assert "BROKEN: Half lacks the method(s) update" in line and "half-agent 0.2" in line
    assert all(f"  {name} " in help_text for name in AGENTS)
    r = klperbench_cli(["agent=half", *TINY], cwd=tmp_path, env=broken_agent_site)
    assert r.returncode == 2 and "agent 'half' from half-agent 0.2 (half_agent:Half) is broken: Half lacks the method(s) update" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "outputs").exists()


STACKED_PAGE_PACKAGE = "my-stacked-agent"


def stacked_files() -> dict[str, str]:
    return page_plugin_files(PAGE, STACKED_PAGE_PACKAGE)


def test_the_stacked_agent_section_has_its_whole_plugin_and_examples_holds_the_same():
    files = stacked_files()
    assert set(files) == {"pyproject.toml", "my_stacked_agent/__init__.py"}
    example = ROOT / "examples" / STACKED_PAGE_PACKAGE
    assert sorted(str(p.relative_to(example)) for p in example.rglob("*") if p.is_file() and "__pycache__" not in p.parts) == sorted(files)
    for path, body in files.items():
        assert (example / path).read_text() == body, path


@pytest.fixture(scope="module")
def stacked_plugin(tmp_path_factory):
    return install_page_plugin(tmp_path_factory, stacked_files(), STACKED_PAGE_PACKAGE)


def test_the_stacked_agent_offers_every_capability(stacked_plugin):
    """Its capability record, read from the class the page defines: the stacked path, and what the
    stacked base classes give (TD errors, per-sample losses, exploration std, n-step targets, fp64)."""
    import importlib.util
    from pathlib import Path

    from klperbench import capabilities

    where = Path(stacked_plugin["PYTHONPATH"]) / "my_stacked_agent" / "__init__.py"
    spec = importlib.util.spec_from_file_location("my_stacked_agent_page", where)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    record = capabilities.of_agent(module.DelayedDDPG)
    assert record.offers == set(capabilities.AGENT_CAPABILITIES) and record.precisions == ("fp32", "bf16", "fp64")


@pytest.mark.minutes
@pytest.mark.slow
def test_stacked_agent_members_train_in_one_batched_step_as_their_solo_runs(stacked_plugin, tmp_path):
    """Two strategies that lean on the stacked update (LaBER's TD errors, LAP's per-sample loss) x two
    seeds as one ensemble group: each member's eval.csv and recorded series equal its solo run's (the
    same sweep under hydra/launcher=basic: one job after another, each trained alone)."""

    args = ["agent=delayed_ddpg", "agent.policy_delay=2", *TINY]
    r = klperbench_cli(
        ["-m", "buffer=laber,lap", "seed=0,1", "hydra/launcher=ensemble", "hydra.launcher.max_members=4", *args],
        cwd=tmp_path,
        env=stacked_plugin,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    members = {p.parent.name.split("_", 1)[1]: p.parent for p in tmp_path.glob("outputs/multirun/*/*/status.json")}
    assert len(members) == 4 and all(finished(run)["members_together"] == 4 for run in members.values())
    assert all(
        "training 4 runs together (one stack of delayed_ddpg agents)" in (run / "klperbench.log").read_text() for run in members.values()
    )
    sweep = ["-m", "buffer=laber,lap", "seed=0,1", "hydra/launcher=basic", *args, f"hydra.sweep.dir={tmp_path / 'solo'}"]
    r = klperbench_cli(sweep, cwd=tmp_path, env=stacked_plugin)
    assert r.returncode == 0, r.stderr[-3000:]
    solos = {p.parent.name.split("_", 1)[1]: p.parent for p in (tmp_path / "solo").glob("*/status.json")}
    assert sorted(solos) == sorted(members) and all(finished(run)["members_together"] == 1 for run in solos.values())
    for name, member in sorted(members.items()):
        assert (member / "eval.csv").read_text() == (solos[name] / "eval.csv").read_text(), name
        assert recorded_series(member) == recorded_series(solos[name]), name
    r = klperbench_cli(["agent=delayed_ddpg", "agent.policy_delay=0", *TINY], cwd=tmp_path, env=stacked_plugin)
    assert r.returncode == 2 and "agent.policy_delay must be >= 1, got 0" in r.stderr
