"""The benchmarks' bad input: a wrong name in an option ends the script before it measures anything,
with one line naming the option, the problem and the valid choices, a non-zero exit, no traceback and
nothing written. (What the benchmarks measure is in the README and the closing notes, not here.)"""

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.stats
import torch
from conftest import ROOT, STRATEGIES, fake_cpu

CASES = [  # script and its arguments, the exit status, what the one line starts with and names
    (
        ["interleaved_speed.py", "--arms", "uniform,klpr", "--steps", "200"],
        1,
        f"--arms klpr: unknown buffer 'klpr': did you mean buffer=klper? valid choices: {', '.join(STRATEGIES)}",
    ),
    (
        ["interleaved_speed.py", "--arms", "uniform,klper:buffer.n_candidates=0", "--steps", "200", "--processes"],
        1,
        "--arms klper:buffer.n_candidates=0: buffer.n_candidates must be >= 1, got 0",
    ),
    (
        ["interleaved_speed.py", "--members", "0"],
        2,
        "interleaved_speed.py: error: --members must be >= 1 (the members of each arm's group), got 0",
    ),
    (["solo_speed.py", "--env", "hoper"], 1, "--env: unknown env 'hoper': did you mean env=hopper? valid choices:"),
    (
        ["checkpoint_cost.py", "--strategies", "uniform,pr"],
        1,
        "--strategies pr: unknown buffer 'pr': did you mean buffer=per? valid choices:",
    ),
    (["ensemble_speed.py", "--env", "hoper", "--steps", "200"], 1, "--env: unknown env 'hoper': did you mean env=hopper?"),
    (["ensemble_speed.py", "--seeds", "0"], 2, "ensemble_speed.py: error: --seeds must be >= 1, got 0"),
    (["startup.py", "--repeats", "0"], 2, "startup.py: error: --repeats must be >= 1, got 0"),
    (["startup.py", "--jobs", "0"], 2, "startup.py: error: --jobs must be >= 1, got 0"),
    (["bootstrap_speed.py", "--reps", "1"], 2, "bootstrap_speed.py: error: --rounds must be >= 1 and --reps >= 2, got 3 and 1"),
    (["compile_update.py", "--members", "0"], 2, "compile_update.py: error: --members and --repeats must be >= 1"),
    (["private_api_cost.py", "--rounds", "0"], 2, "private_api_cost.py: error: --members and --rounds must be >= 1"),
    (["update_parity_sb3.py", "--updates", "0"], 2, "update_parity_sb3.py: error: --updates and --batch must be >= 1, got 0 and 256"),
    (["klper_bf16_agreement.py", "--env", "walker"], 1, "--env: unknown env 'walker': did you mean env=walker2d?"),
    # these run the klperbench command line: its own message, and its exit status
    (
        ["bf16_parity.py", "--env", "hoper", "--steps", "100", "--start", "50"],
        2,
        "klperbench: error: unknown env 'hoper': did you mean env=hopper?",
    ),
]


# As typed, a process each: one refusal by argparse and one by the registry, and bf16_parity.py, which
# runs the klperbench command line. The others run the same script in process (`runpy`, as
# `python script.py` runs it), with the same assertions: their refusals come before anything is imported
# that the test's process does not already hold.
AS_TYPED = {"interleaved_speed.py --members", "solo_speed.py --env", "bf16_parity.py --env"}


def _as_typed(argv) -> bool:
    return " ".join(argv[:2]) in AS_TYPED


def _run_script(script: str, args: list[str], cwd: Path, monkeypatch, capsys) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of `python benchmarks/<script> ARGS`, in a process of its own where
    AS_TYPED names it, else in this one."""
    path = ROOT / "benchmarks" / script
    if _as_typed([script, *args]):
        p = subprocess.run([sys.executable, str(path), *args], cwd=cwd, capture_output=True, text=True, timeout=300)
        return p.returncode, p.stdout, p.stderr
    import runpy

    monkeypatch.chdir(cwd)
    monkeypatch.setattr(sys, "argv", [str(path), *args])
    monkeypatch.setattr(sys, "path", [str(path.parent), *sys.path])  # as python puts the script's folder first
    code = 0
    try:
        runpy.run_path(str(path), run_name="__main__")
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        if isinstance(e.code, str):
            print(e.code, file=sys.stderr)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("argv, status, message", CASES, ids=[" ".join(c[0][:3]) for c in CASES])
def test_bad_option_is_one_line_and_a_nonzero_exit(argv, status, message, tmp_path, monkeypatch, capsys):
    script, *args = argv
    if script == "bf16_parity.py":
        args += ["--out", str(tmp_path / "out")]
    code, stdout, stderr = _run_script(script, args, tmp_path, monkeypatch, capsys)
    assert code == status, stderr
    assert "Traceback" not in stderr, stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith(message), stderr
    if "unknown" in last:
        assert "valid choices: " in last and ("uniform" in last or "hopper" in last)  # they are listed
    assert "steps/s" not in stdout and "agreement" not in stdout  # nothing measured
    assert not (tmp_path / "out").exists() and not list(tmp_path.glob("outputs"))


def test_the_as_typed_cases_are_cases():
    assert AS_TYPED <= {" ".join(c[0][:2]) for c in CASES}


def test_preflight_registers_the_strategies_itself(tmp_path):
    """check_command in a fresh process, with nothing registered before it: the registry's buffer and
    agent choices are known (it once said "unknown buffer 'klper': valid choices: " with none)."""
    code = (
        "from klperbench.cli.preflight import check_command\n"
        "from klperbench.errors import ConfigError\n"
        "print(check_command(['buffer=klper', 'agent=ddpg']))\n"
        "try:\n    check_command(['buffer=klpr'])\nexcept ConfigError as e:\n    print(e)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    first, second = p.stdout.strip().splitlines()
    assert first == "1"
    assert second.startswith(f"unknown buffer 'klpr': did you mean buffer=klper? valid choices: {', '.join(STRATEGIES)}")


@pytest.mark.parametrize(
    "flags, cap, kernels",
    [
        ("avx512_bf16 amx_tile amx_bf16", None, "AMX"),
        ("avx512_bf16 amx_tile amx_bf16", "AVX512_CORE_BF16", "avx512_bf16, no AMX"),
        ("avx512_bf16", None, "avx512_bf16, no AMX"),
        ("avx2 fma", None, "none, no bf16 instructions"),
    ],
)
def test_the_cpu_line_names_the_bf16_kernels(monkeypatch, flags, cap, kernels):
    """Every benchmark's CPU line says what bf16 matmuls run on: bf16's gain depends on AMX (docs/speed.md)."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import machine

    fake_cpu(monkeypatch, flags, cap)
    assert machine.cpu_model() == f"{machine.cpu_name()} (bf16 matmuls: {kernels})"


@pytest.mark.parametrize(
    "cpuinfo, name",
    [
        (
            "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 26\nmodel\t\t: 2\nmodel name\t: AMD EPYC\n\n"
            "processor\t: 1\nvendor_id\t: AuthenticAMD\ncpu family\t: 25\nmodel\t\t: 17\nmodel name\t: other\n",
            "AMD EPYC (family 26 model 2)",
        ),  # the first processor's fields, not the last ones seen
        ("processor\t: 0\nmodel name\t: ARMv8 Processor rev 1 (v8l)\nBogoMIPS\t: 50.00\n", "ARMv8 Processor rev 1 (v8l)"),
    ],
)
def test_the_cpu_name_tells_apart_cores_named_alike(monkeypatch, cpuinfo, name):
    """'AMD EPYC' alone is Zen 3, 4 or 5 (family 25 or 26), whose bf16 speeds differ: the name carries
    the x86 family and model where /proc/cpuinfo has them (status.json, every benchmark's CPU line)."""
    from klperbench import hardware

    monkeypatch.setattr(hardware, "cpu_flags", lambda: cpuinfo)
    assert hardware.cpu_name() == name


@pytest.mark.parametrize("pass_only, members", [(True, 1), (False, 1), (True, 2)])
def test_the_pass_only_arm_trains_on_the_first_candidate_of_klpers_pass(monkeypatch, tmp_path, pass_only, members):
    """interleaved_speed's bound arm (klper_pass_only): KLPER's N candidates are drawn and scored by the
    actor pass as in a klper run, then candidate 0 trains, unscored; a klper arm trains on the argmin.
    With --members 2 the arm is one group of seeds 0 and 1, and every member's KLPER is the bound's."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import argparse

    import interleaved_speed as il

    from klperbench.agents.td3 import TD3
    from klperbench.cli.compose import compose
    from klperbench.replay.klper import KLPER

    args = argparse.Namespace(env="pendulum", start=64, steps=12, threads=1, precision="fp32", members=members)
    overrides, bound = il.arm_overrides("klper_pass_only:buffer.n_candidates=4" if pass_only else "klper", args)
    assert bound is pass_only and all("buffer=klper" in o for o in overrides)
    assert [o[-1] for o in overrides] == [f"seed={k}" for k in range(members)]
    trainer = il.trainer_for([compose(o) for o in overrides], tmp_path / "run", bound)
    assert [r.member.seed for r in trainer.runs] == list(range(members))
    proposals, trained, passes = {}, {}, []
    propose, feedback, actor = KLPER.propose, KLPER.update, TD3.act_stack
    monkeypatch.setattr(KLPER, "propose", lambda s, *a: proposals.setdefault(id(s), []).append(propose(s, *a)) or proposals[id(s)][-1])
    monkeypatch.setattr(KLPER, "update", lambda s, idx, td: trained.setdefault(id(s), []).append(idx.clone()) or feedback(s, idx, td))
    monkeypatch.setattr(TD3, "act_stack", staticmethod(lambda st, obs, m=None: passes.append(obs.shape) or actor(st, obs, m)))
    il.train_arm(trainer)
    n = 4 if pass_only else 8
    assert len(passes) == 12 and all(shape == (members, n * 256, 3) for shape in passes)  # one pass, all N x b states
    assert sorted(proposals) == sorted(trained) == sorted(id(r.member.strategy) for r in trainer.runs)
    for key, drawn in proposals.items():
        assert len(trained[key]) == len(drawn) == 12
        first = [torch.equal(t, p.payload["idx"][:256]) for t, p in zip(trained[key], drawn)]
        assert all(first) if pass_only else not all(first)


@pytest.mark.parametrize("agent, k", [("td3", 1), ("sac", 3)])
def test_the_same_shapes_peak_replays_every_matmul_of_the_update(monkeypatch, agent, k):
    """update_peak's same-shapes peak: the matmuls recorded from a cycle of updates (TD3's actor steps
    every second one) are those FlopCounterMode counts over such a cycle (the same FLOPs, forward and
    backward), and the replay makes each again with its recorded shapes, strides and dtypes (a
    transposed operand stays transposed), on fresh tensors."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import update_peak as up
    from torch.utils._python_dispatch import TorchDispatchMode
    from torch.utils.flop_counter import FlopCounterMode

    cls, st, b = up.stack_of(agent, k, "fp32")
    data = up.batch(k, b)
    cycle = lambda: [cls.update_stack(st, data, None) for _ in range(up.CYCLE)]  # noqa: E731  (TD3's critic and actor steps)
    with FlopCounterMode(display=False) as counter:
        cycle()
    calls = up.record_matmuls(cycle)
    assert {f.overloadpacket.__name__ for f, _, _ in calls} <= set(up.MATMULS) and len(calls) > 10
    assert any(a[2] != torch.empty(a[1]).stride() for _, args, _ in calls for a in args if isinstance(a, tuple) and a[:1] == ("tensor",))

    seen = []

    class Watch(TorchDispatchMode):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            if func.overloadpacket.__name__ in up.MATMULS:
                seen.append((func, [(tuple(a.shape), a.stride(), a.dtype) for a in args if isinstance(a, torch.Tensor)]))
            return func(*args, **(kwargs or {}))

    replay = up.replay_of(calls)
    with FlopCounterMode(display=False) as again, Watch():
        replay()
    assert again.get_total_flops() == counter.get_total_flops() > 0
    assert seen == [(f, [a[1:] for a in args if isinstance(a, tuple) and a[:1] == ("tensor",)]) for f, args, _ in calls]


def _final_return(run: Path) -> float:
    """The mean of the last 3 evaluation returns, read from eval.csv by hand."""
    with open(run / "eval.csv") as f:
        returns = [float(row["return_mean"]) for row in csv.DictReader(f)]
    return float(np.mean(returns[-3:]))


def _with_reps(bootstrap, reps: int):
    """`bootstrap` (a stats function with a `reps` keyword) always drawing `reps` resamples."""
    return lambda *args, **kwargs: bootstrap(*args, **{**kwargs, "reps": reps})


def test_parity_side_none_compares_kept_runs_and_trains_nothing(tmp_path, monkeypatch, capsys):
    """`parity_sb3.py --side none` on three kept TD3 runs a side (real HalfCheetah runs of docs/parity.md):
    typed with one seed too many, what is finished and no comparison; at the seeds there, the Welch
    difference of the final returns as scipy gives it. Nothing is trained and no file written."""
    kept = ROOT / "benchmarks" / "results" / "parity_td3" / "halfcheetah"
    for side, name in (("klperbench", "{s}_td3_uniform_halfcheetah_seed{s}"), ("sb3", "{s}_sb3_td3_uniform_halfcheetah_seed{s}")):
        for s in range(3):
            shutil.copytree(kept / side / name.format(s=s), tmp_path / side / name.format(s=s))
    before = sorted(str(f) for f in tmp_path.rglob("*"))
    argv = [str(ROOT / "benchmarks" / "parity_sb3.py"), "--side", "none", "--out", str(tmp_path)]
    short = subprocess.run([sys.executable, *argv, "--seeds", "4"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert short.returncode == 0, short.stderr
    assert "finished runs in" in short.stdout and "the comparison needs 4 a side" in short.stdout, short.stdout
    assert "TOST" not in short.stdout
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import parity_sb3

    from klperbench.report import stats

    for name in ("iqm_with_ci", "probability_of_improvement_with_ci"):  # fewer resamples: the Welch line is checked
        monkeypatch.setattr(stats, name, _with_reps(getattr(stats, name), 200))
    monkeypatch.setattr(sys, "argv", [*argv, "--seeds", "3"])
    parity_sb3.main()
    out = capsys.readouterr().out
    x = np.array([_final_return(d) for d in sorted((tmp_path / "klperbench").glob("*_seed*"))])
    y = np.array([_final_return(d) for d in sorted((tmp_path / "sb3").glob("*_seed*"))])
    vx, vy = x.var(ddof=1) / 3, y.var(ddof=1) / 3
    df = (vx + vy) ** 2 / (vx**2 / 2 + vy**2 / 2)
    d, half = x.mean() - y.mean(), scipy.stats.t.ppf(0.975, df) * np.sqrt(vx + vy)
    assert f"difference of means klperbench - SB3: {d:.1f} [{d - half:.1f}, {d + half:.1f}]" in out, out
    assert "TOST at 5%, margin +-10%" in out
    assert sorted(str(f) for f in tmp_path.rglob("*")) == before  # nothing trained, nothing written


def test_the_kept_like_for_like_td3_sample_is_equivalent_within_10_percent_as_published():
    """docs/parity.md's TD3 claim, recomputed by hand from the kept runs (17 klperbench runs, 17 SB3 runs
    with a uniform warm-up): the Welch difference and interval as scipy gives them, and a TOST written out
    here (two one-sided Welch t-tests at +-10% of SB3's mean) rejecting at 5%, with the numbers the
    documents print."""
    kept = ROOT / "benchmarks" / "results" / "parity_td3" / "halfcheetah_uniform_warmup"
    seed = lambda d: int(d.name.rsplit("_seed", 1)[1])  # noqa: E731
    x = np.array([_final_return(d) for d in sorted((kept / "klperbench").glob("*_seed*"), key=seed)])
    y = np.array([_final_return(d) for d in sorted((kept / "sb3").glob("*_seed*"), key=seed)])
    assert x.size == y.size == 17
    assert all(json.loads((d / "status.json").read_text())["sb3_warmup"] == "uniform" for d in (kept / "sb3").glob("*_seed*"))
    vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    se, df = np.sqrt(vx + vy), (vx + vy) ** 2 / (vx**2 / (x.size - 1) + vy**2 / (y.size - 1))
    d, margin = x.mean() - y.mean(), 0.1 * y.mean()
    half = scipy.stats.t.ppf(0.975, df) * se
    p = max(scipy.stats.t.sf((d + margin) / se, df), scipy.stats.t.cdf((d - margin) / se, df))
    assert (round(d, 1), round(d - half, 1), round(d + half, 1), round(p, 3)) == (-163.7, -473.4, 146.0, 0.007)
    for doc in ("docs/parity.md", "README.md", "benchmarks/results/parity_td3/halfcheetah_uniform_warmup/comparison.txt"):
        text = (ROOT / doc).read_text()
        assert "-2.9% [-8.5%, +2.6%]" in text and "0.007" in text, doc


@pytest.mark.parametrize("metric,evals", [("success", slice(-3, None)), ("success_auc", slice(None))])
def test_parity_on_success_rates_of_the_kept_her_runs(tmp_path, monkeypatch, capsys, metric, evals):
    """`parity_sb3.py --relabel her --metric success|success_auc --side none` on the kept FetchReach TD3
    runs: the difference of the final (last 3) or the mean (every evaluation) success rates as scipy's
    Welch interval gives it, in points; SAC's final rates, all 1, get no test (a ceiling)."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import parity_sb3

    from klperbench.report import stats

    for name in ("iqm_with_ci", "probability_of_improvement_with_ci"):
        monkeypatch.setattr(stats, name, _with_reps(getattr(stats, name), 200))
    kept = ROOT / "benchmarks" / "results" / "parity_her" / "fetchreach_td3"
    base = [str(ROOT / "benchmarks" / "parity_sb3.py"), "--relabel", "her", "--side", "none", "--seeds", "5", "--metric", metric]
    monkeypatch.setattr(sys, "argv", [*base, "--out", str(kept)])
    parity_sb3.main()
    out = capsys.readouterr().out

    def rate(run: Path) -> float:
        with open(run / "eval.csv") as f:
            return float(np.mean([float(row["success_rate"]) for row in csv.DictReader(f)][evals]))

    x, y = (np.array([rate(d) for d in (kept / side).glob("*_seed*")]) for side in ("klperbench", "sb3"))
    lo, hi = scipy.stats.ttest_ind(x, y, equal_var=False).confidence_interval(0.95)
    assert f"difference of means klperbench - SB3: {x.mean() - y.mean():.2f} [{lo:.2f}, {hi:.2f}]" in out, out
    assert "margin +-10% of the success rate's range [0, 1], i.e. points (+-0.10)" in out
    if metric == "success":
        monkeypatch.setattr(sys, "argv", [*base, "--agent", "sac", "--out", str(kept.with_name("fetchreach_sac"))])
        parity_sb3.main()
        assert "every run scored 1.000: no spread, so no test applies" in capsys.readouterr().out


def test_kl_phases_tables_the_chosen_candidate_against_the_median(monkeypatch, tmp_path):
    """kl_phases.run_phases on a recording with known KLPER diagnostics (read_recording replaced): per
    window, the chosen/median ratio and difference of the off-policy measure, the ages, the warm-up
    fractions, and the most fewer warm-up rows explain, (chosen - median warm-up) * (4/3) / s^2."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import kl_phases

    from klperbench.recording import read

    at = np.arange(0, 100, 10)  # two windows: steps 0-40 and 50-90
    series = {
        "klper/offpolicy/selected": at * 0.0 + np.where(at < 50, 9.0, 6.0),
        "klper/offpolicy/median": at * 0.0 + 10.0,
        "klper/warmup/selected": np.where(at < 50, 0.5, 0.2),
        "klper/warmup/median": at * 0.0 + 0.5,
        "klper/age/selected": at * 1.0,
        "klper/age/median": at * 2.0,
    }
    recording = read.Recording("klperbench", "test", scalars={k: (at, v) for k, v in series.items()})
    monkeypatch.setattr(read, "read_recording", lambda path: recording)
    out = kl_phases.run_phases(tmp_path, [0, 50, 100], exploration_std=0.1)
    assert out["chosen / median candidate"] == pytest.approx([0.9, 0.6])
    assert out["chosen - median candidate: off-policy measure"] == pytest.approx([-1.0, -4.0])
    assert out["of which fewer warm-up rows explain at most"] == pytest.approx([0.0, -0.3 * (4 / 3) / 0.01])
    assert out["age, chosen candidate (env steps)"] == pytest.approx([20.0, 70.0])
    assert out["age, median candidate (env steps)"] == pytest.approx([40.0, 140.0])
    assert out["warm-up fraction, chosen candidate"] == pytest.approx([0.5, 0.2])
    assert "of which fewer warm-up rows explain at most" not in kl_phases.run_phases(tmp_path, [0, 50, 100], None)


def test_the_behaviour_fingerprint_names_every_run_and_series_that_differ(capsys):
    """benchmarks/behaviour_fingerprint.py --compare: the proof a refactor kept every recorded number."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import behaviour_fingerprint as fp

    before = {"td3/per": {"eval.csv": "a", "loss/critic": "b"}, "td3/uniform": {"eval.csv": "c"}}
    assert fp.compare(before, before) == 0
    capsys.readouterr()
    after = {"td3/per": {"eval.csv": "a", "loss/critic": "B"}, "sac/uniform": {"eval.csv": "c"}}
    assert fp.compare(before, after) == 1
    said = capsys.readouterr().out.splitlines()
    assert said == [
        "sac/uniform: only in after",
        "td3/per: DIFFERS in loss/critic (2 series)",
        "td3/uniform: only in before",
        "0 of 3 runs identical",
    ]
    assert fp.digest([1.0, 2.0]) == fp.digest(np.array([1, 2])) != fp.digest([2.0, 1.0])


@pytest.mark.parametrize("warmup,at_bounds", [("uniform", (0.0, 0.0)), ("noisy", (0.02, 0.08))])
def test_sb3s_warmup_actions_are_uniform_unless_its_noise_is_kept(warmup, at_bounds):
    """benchmarks/sb3_agents.py: SB3's real TD3 loop, 2,000 random warm-up steps of Pendulum-v1 (no
    update): under warmup="uniform" the stored actions are U(-1, 1) in its normalised units, none at
    the box's edge and their spread 1/3 (a KS test against the uniform law); under "noisy", SB3's own,
    its N(0, 0.1^2) noise added and clipped puts about 4% of them at +-1."""
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from sb3_agents import sb3_model

    env = gym.make("Pendulum-v1")
    model = sb3_model("td3", env, start=2000, buffer_size=5000, seed=0, warmup=warmup)
    model.learn(total_timesteps=2000)
    a = model.replay_buffer.actions[:2000].ravel()  # SB3 stores the scaled actions, in [-1, 1]
    edge = float(np.mean(np.abs(a) >= 1.0))
    assert at_bounds[0] <= edge <= at_bounds[1], edge
    if warmup == "uniform":
        assert scipy.stats.kstest(a, scipy.stats.uniform(loc=-1, scale=2).cdf).pvalue > 0.01


def test_sb3_agents_refuse_an_unknown_warmup():
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from sb3_agents import sb3_model

    with pytest.raises(ValueError, match="warmup 'nosy': choose one of uniform, noisy"):
        sb3_model("td3", gym.make("Pendulum-v1"), start=10, buffer_size=100, seed=0, warmup="nosy")
