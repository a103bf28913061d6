"""Small things a user reads in a first week: what --cfg job and --help print, a run directory's
config.yaml, the order a sweep's directories list in, a stopped sweep's summary."""

import json

from conftest import TINY, klperbench_cli


def test_cfg_job_prints_the_values_a_job_gets(tmp_path):
    p = klperbench_cli(["--cfg", "job", *TINY], tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "  n_candidates: 8\n  sigma: 0.2\n" in p.stdout and "${" not in p.stdout  # TD3's KLPER defaults, resolved
    assert not (tmp_path / "outputs").exists()


def test_help_gives_every_plugin_its_whole_first_sentence(tmp_path):
    text = klperbench_cli(["--help"], tmp_path).stdout
    assert "a tanh-squashed Gaussian policy and a learned temperature (Haarnoja et al., 2018)." in text


def test_a_discrete_task_names_every_agent_kind(tmp_path):
    p = klperbench_cli(["env=gymnasium", "env.id=CartPole-v1"], tmp_path)
    assert p.returncode == 2
    assert "klperbench's agents (TD3, DDPG, SAC and plugins) act in a continuous Box action space" in p.stderr


def test_sweep_directories_list_in_job_order(tmp_path, monkeypatch):
    """Zero-padded to the sweep's width (00 ... 10 for 11 jobs); a directory whose jobs were named
    unpadded (a sweep from before, resumed) keeps its names, so resume= finds them."""
    from omegaconf import OmegaConf

    from klperbench.cli.preflight import job_digits
    from klperbench.config import JOB_DIGITS, _job_number

    sweep = tmp_path / "sweep"
    master = OmegaConf.create({"hydra": {"sweep": {"dir": str(sweep)}}})
    assert (job_digits(master, 11), job_digits(master, 10), job_digits(master, 101)) == (2, 1, 3)
    (sweep / "1_td3_klper" / ".hydra").mkdir(parents=True)
    assert job_digits(master, 11) == 1
    (sweep / "1_td3_klper" / ".hydra").rmdir()
    (sweep / "01_td3_klper" / ".hydra").mkdir(parents=True)
    assert job_digits(master, 11) == 2
    monkeypatch.setenv(JOB_DIGITS, "2")
    assert [_job_number(n) for n in (0, 9, 10)] == ["00", "09", "10"]
    monkeypatch.delenv(JOB_DIGITS)
    assert _job_number(7) == "7"


def test_a_stopped_sweep_gives_the_resume_command_once(tmp_path):
    from klperbench.launch.sweep import summarize

    sweep = tmp_path / "sweep"
    for name in ("0_td3_klper_seed0", "1_td3_klper_seed1"):
        (sweep / name / ".hydra").mkdir(parents=True)
        error = "stopped by SIGTERM after env step 300 with a checkpoint there; to continue, run the same command again or: "
        error += f"klperbench resume={sweep}"
        (sweep / name / "status.json").write_text(json.dumps({"status": "preempted", "error": error}))
    text = summarize(sweep).text()
    assert "  0_td3_klper_seed0: preempted: stopped by SIGTERM after env step 300 with a checkpoint there\n" in text
    assert text.count(f"klperbench resume={sweep}\n") == 1 and text.count("klperbench resume=") == 2  # the sweep; one job alone
