"""The strategy plugin of docs/writing_a_strategy.md, built from that page verbatim, installed and trained with.

Each fenced block whose first line is `# my-replay/<path>` is written to <path>; nothing else is
added, so a page that leaves out something a stranger needs fails here.
"""

import json

import pytest
from conftest import ROOT, TINY, install_page_plugin, klperbench_cli, page_plugin_files

# one pytest-xdist worker for the module, so the plugin is installed once (module fixture)
pytestmark = pytest.mark.xdist_group("readme_plugin")


def readme_files() -> dict[str, str]:
    return page_plugin_files(ROOT / "docs" / "writing_a_strategy.md", "my-replay")


def test_readme_has_the_whole_plugin():
    assert set(readme_files()) == {"pyproject.toml", "my_replay/__init__.py"}


@pytest.fixture(scope="module")
def readme_plugin(tmp_path_factory):
    return install_page_plugin(tmp_path_factory, readme_files(), "my-replay")


@pytest.mark.slow
def test_readme_plugin_is_listed_and_trains(readme_plugin, tmp_path):
    help_text = klperbench_cli(["--help"], cwd=tmp_path, env=readme_plugin).stdout
    (line,) = [ln for ln in help_text.splitlines() if ln.strip().startswith("oldest ")]
    assert "Uniform replay over the oldest part of the storage." in line and "my-replay 0.1.0" in line
    r = klperbench_cli(["buffer=oldest", "buffer.fraction=0.25", *TINY], cwd=tmp_path, env=readme_plugin)
    assert r.returncode == 0, r.stderr[-3000:]
    (run,) = tmp_path.glob("outputs/runs/*")
    status = json.loads((run / "status.json").read_text())
    assert status["status"] == "finished" and status["env_step"] == 600


@pytest.mark.slow
def test_readme_plugin_samples_relabelled_rows_under_her(readme_plugin, tmp_path):
    """A strategy written before relabelling existed (it returns indices) trains on a goal task with HER."""
    fetch = ["env=fetch-reach-sparse", "relabel=her", "train.total_steps=400", "train.start_steps=200", "train.eval_every=400"]
    r = klperbench_cli(["buffer=oldest", *fetch, "agent.batch_size=32", "log.progress=none"], cwd=tmp_path, env=readme_plugin)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "keep their stored goals" not in r.stderr + r.stdout


@pytest.mark.parametrize(
    "args,message",
    [
        (["buffer.fraction=0"], "buffer.fraction must be in (0, 1], got 0.0"),
        (["buffer.fraction=1.5"], "buffer.fraction must be in (0, 1], got 1.5"),
        (["buffer.fractoin=0.3"], "unknown key buffer.fractoin: did you mean buffer.fraction?"),
        (["buffer.fraction=abc"], "buffer.fraction=abc: Value 'abc' of type 'str' could not be converted to Float"),
    ],
)
def test_readme_plugin_rejects_bad_parameters(readme_plugin, tmp_path, args, message):
    r = klperbench_cli(["buffer=oldest", *args, *TINY], cwd=tmp_path, env=readme_plugin)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip() == f"klperbench: error: {message}" or message in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "outputs").exists()
