"""Third-party strategies through entry points: the shipped example plugin and broken plugins."""

import json
import subprocess
import sys

import pytest
from conftest import ROOT, TINY, console_script, klperbench_cli

# one pytest-xdist worker for the module: the example plugin is built once (module fixture), in its
# source tree, which two concurrent pip builds would share
pytestmark = pytest.mark.xdist_group("example_plugin")


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory):
    """examples/klperbench-recent installed with pip into its own directory (put on PYTHONPATH)."""
    site = tmp_path_factory.mktemp("site")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--target",
            str(site),
            str(ROOT / "examples" / "klperbench-recent"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    return site


@pytest.fixture
def broken_site(tmp_path):
    """A distribution 'broken-plugin 0.3' declaring one strategy that cannot import and one that is
    not a strategy."""
    dist = tmp_path / "broken_plugin-0.3.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 0.3\n")
    (dist / "entry_points.txt").write_text(
        "[klperbench.strategies]\nbroken = no_such_module_xyz:Strategy\nnotastrategy = json:JSONDecoder\n"
    )
    return tmp_path


@pytest.mark.slow
def test_example_plugin_trains_through_the_command_line(plugin_site, tmp_path):
    env = {"PYTHONPATH": str(plugin_site)}
    help_text = klperbench_cli(["--help"], cwd=tmp_path, env=env).stdout
    assert "recent" in help_text and "klperbench-recent 0.1.0" in help_text
    r = klperbench_cli(["-m", "buffer=recent,uniform", "buffer.window=100", *TINY, "train.total_steps=400"], cwd=tmp_path, env=env)
    # Hydra sets a key outside the sweep in the default buffer (klper) before the sweep picks each job's:
    # the line names the key, the strategy that has it, and the '++' form that sets it in each job's buffer
    # (the words of the arguments alone would not do: "window" is in them)
    last = r.stderr.strip().splitlines()[-1]
    assert r.returncode == 2 and last == (
        "klperbench: error: unknown key buffer.window: did you mean buffer=recent (it has window)? "
        "buffer has name, capacity, n_step, n_candidates, sigma, select, reference, action_units; under -m, buffer.window outside "
        "the sweep is set in the default buffer before the sweep picks each job's buffer: write ++buffer.window=100 to set "
        "it in each job's buffer"
    ), r.stderr[-2000:]
    # in that form, the job whose strategy has no window is refused, naming it and what uniform has
    r = klperbench_cli(["-m", "buffer=recent,uniform", "++buffer.window=100", *TINY, "train.total_steps=400"], cwd=tmp_path, env=env)
    last = r.stderr.strip().splitlines()[-1]
    assert r.returncode == 2 and last.startswith(
        "klperbench: error: sweep job 1 (buffer=uniform): unknown key buffer.window: did you mean buffer=recent (it has window)? "
        "buffer has name, capacity"
    ), r.stderr[-2000:]
    assert "n_candidates" not in last, last  # uniform's keys, not klper's
    assert not (tmp_path / "outputs").exists()  # refused before anything was written
    r = klperbench_cli(["-m", "buffer=recent", "buffer.window=100,250", *TINY, "train.total_steps=400"], cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    runs = sorted(tmp_path.glob("outputs/multirun/*/*/status.json"))
    assert len(runs) == 2
    assert all('"finished"' in p.read_text() for p in runs)
    # the plugin's version is part of each run's provenance (and so of every report over it)
    assert all(json.loads(p.read_text())["versions"]["plugin klperbench-recent"] == "0.1.0" for p in runs)
    from klperbench.recording.read import read_recording

    windows = sorted(read_recording(p.parent / "recording.rrd").scalars["recent/window"][1].max() for p in runs)
    assert windows == [100.0, 250.0]
    # the series the plugin declares is a figure of the report, with no name of it in klperbench
    (sweep,) = {p.parent.parent for p in runs}
    report = console_script("klperbench-report", [str(sweep), "--no-screenshot"], env={"PYTHONPATH": str(plugin_site)})
    assert report.returncode == 0, report.stderr[-2000:]
    figures = sorted(p.name for p in (sweep / "report").glob("*.png"))
    assert figures == [
        "curves_inverted_pendulum.png",
        "kl_inverted_pendulum.png",
        "offpolicy_inverted_pendulum.png",
        "recent_inverted_pendulum.png",
    ]
    assert "![recent_inverted_pendulum](recent_inverted_pendulum.png)" in (sweep / "report" / "index.md").read_text()
    # reported where the plugin is not installed: the figure is not drawn, and the notes say why
    report = console_script("klperbench-report", [str(sweep), "-o", str(tmp_path / "elsewhere"), "--no-screenshot"])
    assert report.returncode == 0, report.stderr[-2000:]
    assert not (tmp_path / "elsewhere" / "recent_inverted_pendulum.png").exists()
    assert (
        "buffer=recent is not installed here (or is broken), so its declared diagnostics are not drawn."
        in (tmp_path / "elsewhere" / "index.md").read_text()
    )


def test_the_example_plugin_ships_tests_that_pass_against_it_installed(plugin_site):
    """examples/klperbench-recent's README says it ships its own tests: they run, from its own
    directory (its own pytest configuration), against the package pip installed."""
    example = ROOT / "examples" / "klperbench-recent"
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(example)],
        cwd=example,
        env={**__import__("os").environ, "PYTHONPATH": str(plugin_site)},
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0 and "2 passed" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]


@pytest.mark.slow
def test_example_plugin_parameter_validation(plugin_site, tmp_path):
    r = klperbench_cli(["buffer=recent", "buffer.window=0", *TINY], cwd=tmp_path, env={"PYTHONPATH": str(plugin_site)})
    assert r.returncode == 2 and "buffer.window must be >= 1, got 0" in r.stderr


def test_broken_plugin_is_named_with_its_distribution(broken_site, tmp_path):
    env = {"PYTHONPATH": str(broken_site)}
    r = klperbench_cli(["buffer=broken", *TINY], cwd=tmp_path, env=env)
    assert r.returncode == 2
    assert "buffer 'broken' from broken-plugin 0.3 (no_such_module_xyz:Strategy) is broken" in r.stderr
    assert "No module named 'no_such_module_xyz'" in r.stderr
    assert "Traceback" not in r.stderr
    r = klperbench_cli(["buffer=notastrategy", *TINY], cwd=tmp_path, env=env)
    assert r.returncode == 2 and "JSONDecoder has no dataclass attribute `Config`" in r.stderr


@pytest.mark.slow
def test_other_strategies_keep_working_beside_a_broken_plugin(broken_site, tmp_path):
    r = klperbench_cli(["buffer=per", *TINY, "train.total_steps=300"], cwd=tmp_path, env={"PYTHONPATH": str(broken_site)})
    assert r.returncode == 0, r.stderr[-2000:]
    assert "warning: strategy plugin 'broken' from broken-plugin 0.3 is unusable" in r.stderr
    help_text = klperbench_cli(["--help"], cwd=tmp_path, env={"PYTHONPATH": str(broken_site)}).stdout
    assert "BROKEN: importing no_such_module_xyz:Strategy failed" in help_text


def test_registry_interface_checks():
    from klperbench import registry
    from klperbench.replay.base import Strategy

    class NoSample(Strategy):
        pass

    assert "does not implement `sample`" in registry._check_interface("strategies", NoSample)
    assert registry._check_interface("strategies", registry.get("strategies", "klper")) is None
    assert "not a class" in registry._check_interface("strategies", len)
    # a relabeller: the interface's methods, and the base class whose `relabels` the run reads
    from dataclasses import dataclass

    from klperbench.replay.relabel import RelabelConfig

    @dataclass
    class OwnConfig(RelabelConfig):
        name: str = "own"

    class NotARelabeller:
        Config = OwnConfig

        def relabel(self, indices):
            return indices

        def state_dict(self):
            return {}

        def load_state_dict(self, state):
            pass

    class NoRelabel(registry.Relabeller):
        Config = OwnConfig
        relabel = None

    assert "does not subclass klperbench.replay.relabel.Relabeller" in registry._check_interface("relabellers", NotARelabeller)
    assert "lacks the method(s) relabel" in registry._check_interface("relabellers", NoRelabel)
    assert registry._check_interface("relabellers", registry.get("relabellers", "her")) is None


@pytest.mark.parametrize("launcher", ["ensemble", "basic"])
def test_a_sweep_refuses_a_broken_plugin_up_front_as_a_solo_run_does(broken_site, tmp_path, launcher):
    """Found by the preflight, before any job is written, under every launcher: not hours later by its
    job, in a group whose other members it would have stopped."""
    sweep = tmp_path / "sweep"
    r = klperbench_cli(
        ["-m", "buffer=uniform,broken", *TINY, f"hydra/launcher={launcher}", f"hydra.sweep.dir={sweep}"],
        cwd=tmp_path,
        env={"PYTHONPATH": str(broken_site)},
    )
    assert r.returncode == 2 and not sweep.exists()
    assert r.stderr.strip().splitlines()[-1] == (
        "klperbench: error: sweep job 1 (buffer=broken): buffer 'broken' from broken-plugin 0.3 (no_such_module_xyz:Strategy) "
        "is broken: importing no_such_module_xyz:Strategy failed: ModuleNotFoundError: No module named 'no_such_module_xyz'"
    )


def test_register_configs_stores_once_per_discovery(monkeypatch):
    """The command line registers twice (its preflight, then its main): the second call stores nothing,
    and entries found anew (discover(refresh=True)) are stored again."""
    from hydra.core.config_store import ConfigStore

    from klperbench import registry

    registry.register_configs()
    stored = []
    original = ConfigStore.store
    monkeypatch.setattr(ConfigStore, "store", lambda self, *a, **k: stored.append(k.get("name")) or original(self, *a, **k))
    registry.register_configs()
    assert stored == []
    registry.discover(refresh=True)
    registry.register_configs()
    assert {"klper", "uniform", "td3", "ddpg", "klperbench_run"} <= set(stored)
    assert "select" in ConfigStore.instance().repo["buffer"]["klper.yaml"].node  # a KLPER config
