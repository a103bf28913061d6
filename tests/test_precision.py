"""Precisions and the CPU: bf16 refused without bf16 instructions, warned about where it measured
slower (Intel without AMX), scoring_precision checked and the precision KLPER ranks candidates in."""

import pytest
import torch
from conftest import TINY, fake_cpu


def test_precision_bf16_refused_without_bf16_instructions(monkeypatch):
    from klperbench import checks, hardware
    from klperbench.errors import ConfigError

    monkeypatch.setattr(hardware, "cpu_has_bf16", lambda: False)
    monkeypatch.setattr(hardware, "cpu_name", lambda: "AMD EPYC (family 25 model 1)")
    with pytest.raises(
        ConfigError,
        match=r"precision=bf16 needs a CPU with bf16 instructions \(avx512_bf16 or AMX\), "
        r"which this one \(AMD EPYC \(family 25 model 1\)\) lacks",
    ):
        checks.check_precision("bf16", torch.device("cpu"))
    checks.check_precision("bf16", torch.device("cuda"))  # GPUs: no CPU check
    with pytest.raises(ConfigError, match="choose one of fp32, bf16, fp64"):
        checks.check_precision("fp16", torch.device("cpu"))


def test_scoring_precision_is_checked(monkeypatch):
    from klperbench import checks, hardware
    from klperbench.errors import ConfigError

    checks.check_precision("fp32", torch.device("cpu"), None)
    with pytest.raises(ConfigError, match=r"scoring_precision='fp16'; choose one of fp32, bf16 \(or leave it unset"):
        checks.check_precision("fp32", torch.device("cpu"), "fp16")
    with pytest.raises(ConfigError, match="scoring_precision=fp32 with precision=fp64: fp64 is the verification mode"):
        checks.check_precision("fp64", torch.device("cpu"), "fp32")
    monkeypatch.setattr(hardware, "cpu_has_bf16", lambda: False)
    with pytest.raises(ConfigError, match="scoring_precision=bf16 needs a CPU with bf16 instructions .* leave it unset"):
        checks.check_precision("fp32", torch.device("cpu"), "bf16")
    checks.check_precision("fp32", torch.device("cpu"), "fp32")


@pytest.mark.parametrize(
    "vendor, flags, cap, warned",
    [
        ("GenuineIntel", "avx512f avx512_bf16", None, True),  # Cooper Lake: no AMX
        ("GenuineIntel", "avx512f avx512_bf16 amx_tile amx_bf16", None, False),  # Sapphire Rapids and later
        ("GenuineIntel", "avx512f avx512_bf16 amx_tile amx_bf16", "AVX512_CORE_BF16", True),  # oneDNN capped below AMX
        ("GenuineIntel", "avx512f avx512_bf16 amx_tile amx_bf16", "avx512_core_amx", False),
        ("GenuineIntel", "avx512f avx512_bf16 amx_tile amx_bf16", "DEFAULT", False),
        ("AuthenticAMD", "avx512f avx512_bf16", None, False),  # Zen 4, Zen 5: measured faster
        ("AuthenticAMD", "avx512f avx512_bf16", "AVX512_CORE_BF16", False),
        ("AuthenticAMD", "avx512f avx512_bf16", "AVX2", True),  # oneDNN capped below bf16
    ],
)
def test_bf16_without_amx_is_warned_about(monkeypatch, vendor, flags, cap, warned):
    """bf16 where oneDNN has no AMX (the CPU lacks it, or ONEDNN_MAX_CPU_ISA caps it) and the CPU is not an
    AMD one running avx512_bf16 (measured faster there): a warning that names what was asked, the measured
    slowdown and the benchmark to run; nothing for fp32 or a GPU."""
    from klperbench import hardware

    fake_cpu(monkeypatch, flags, cap, vendor)
    cpu = torch.device("cpu")
    assert hardware.cpu_has_bf16()
    message = hardware.bf16_speed_warning("bf16", None, cpu)
    assert (message is not None) == warned
    if warned:
        assert message.startswith("precision=bf16 on a CPU without AMX") and "benchmarks/interleaved_speed.py" in message
        assert hardware.bf16_speed_warning("fp32", "bf16", cpu).startswith("scoring_precision=bf16 on a CPU without AMX")
        assert hardware.bf16_speed_warning("bf16", "bf16", cpu).startswith("precision=bf16 and scoring_precision=bf16")
    assert hardware.bf16_speed_warning("fp32", None, cpu) is None
    assert hardware.bf16_speed_warning("fp32", "fp32", cpu) is None
    assert hardware.bf16_speed_warning("bf16", "bf16", torch.device("cuda")) is None


def test_a_run_logs_the_bf16_warning(compose, tmp_path, monkeypatch, caplog):
    """The warning reaches the run's log (a warning, once per group), where a user starting a sweep sees it."""
    import logging

    from klperbench.run.train import Trainer

    fake_cpu(monkeypatch, "avx512f avx512_bf16", None)  # Cooper Lake, whatever this CPU is (the check reads cpuinfo)
    jobs = [(compose([*TINY, f"seed={s}", "buffer=klper", "scoring_precision=bf16"]), tmp_path / f"r{s}") for s in range(2)]
    with caplog.at_level(logging.WARNING, logger="klperbench"):
        Trainer.group(jobs)
    warnings = [r for r in caplog.records if "without AMX" in r.getMessage()]
    assert len(warnings) == 1 and warnings[0].levelno == logging.WARNING
    assert warnings[0].getMessage().startswith("scoring_precision=bf16 on a CPU without AMX")


@pytest.mark.parametrize(
    "precision,scoring,ranks_in", [("fp32", None, "fp32"), ("fp32", "bf16", "bf16"), ("bf16", None, "bf16"), ("bf16", "fp32", "fp32")]
)
def test_scoring_precision_is_the_precision_candidates_are_ranked_in(compose, tmp_path, monkeypatch, precision, scoring, ranks_in):
    """The loop's scoring pass (rl.policy_actions) and a strategy's ctx.policy run the actor in the
    scoring precision (scoring_precision, else precision); the update keeps `precision`."""
    from klperbench import hardware, rl
    from klperbench.agents.base import full
    from klperbench.member import Group
    from klperbench.run.train import Trainer

    if not hardware.cpu_has_bf16():  # bf16 is refused on this CPU (tested above); what is tested here is the routing
        fake_cpu(monkeypatch, "avx512f avx512_bf16 amx_tile amx_bf16", None)  # so bf16 runs emulated, and unfused
    args = [*TINY, "buffer=klper", f"precision={precision}"] + ([f"scoring_precision={scoring}"] if scoring else [])
    run = Trainer(compose(args), tmp_path).runs[0]
    group = Group([run.member], run.run_cfg.precision)
    agent = run.member.agent
    states = torch.randn(256, run.member.obs_dim) * 2
    with torch.no_grad():
        ranked = rl.policy_actions(group, {0: states})[0]
        through_ctx = run.member.context(0).policy(states)
        exact = agent.act(states)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            bf16 = full(agent.act(states))
    assert group.stack.precision == precision and ranked.dtype == through_ctx.dtype == torch.float32
    if ranks_in == "fp32":
        torch.testing.assert_close(ranked, exact, rtol=1e-6, atol=1e-6)
        assert torch.equal(through_ctx, exact)
    else:
        assert not torch.allclose(ranked, exact, rtol=1e-5, atol=1e-5)  # bf16 rounding shows
        torch.testing.assert_close(ranked, bf16, rtol=2e-2, atol=3e-2)  # 8 significant bits, action scale 3
        assert torch.equal(through_ctx, bf16)
