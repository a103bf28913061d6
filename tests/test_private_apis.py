"""The private torch and Hydra APIs klperbench relies on (klperbench/private_apis.py): each is still
there in the installed release (a failure here names the one a new release changed, before its
fallback is taken silently), each fallback gives the same result as the private form, and the
patterns over Hydra's error text still match what Hydra raises."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from klperbench import private_apis

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "owner,name",
    [
        (torch, "_fused_adam_"),
        (torch, "_foreach_add_"),
        (torch, "_foreach_lerp_"),
        (torch._C, "_set_deterministic_algorithms"),
        (torch.ops.mkldnn, "_linear_pointwise"),
        (torch.ops.mkldnn, "_is_mkldnn_bf16_supported"),
    ],
)
def test_the_private_torch_api_is_still_there(owner, name):
    assert hasattr(owner, name), (
        f"torch {torch.__version__} has no {name}: klperbench now takes its public fallback (private_apis.py); "
        "measure its cost (benchmarks/private_api_cost.py) and update private_apis.py and this test"
    )


def test_hydras_basic_launcher_is_where_its_class_path_says():
    from hydra.utils import get_class

    cls = get_class(private_apis.BASIC_LAUNCHER)
    assert cls.__name__ == "BasicLauncher"


def _adam_tensors(seed: int):
    g = torch.Generator().manual_seed(seed)
    shapes = [(3, 256, 256), (3, 256), (3, 1, 256), (3, 1)]  # whole SIMD chunks and tails
    return [[torch.randn(s, generator=g) for s in shapes] for _ in range(4)]


def test_the_public_adam_follows_the_fused_kernel():
    """public_adam_ (the fallback) against torch._fused_adam_ over 20 steps with L2 decay: the same
    algorithm, rounded differently (the kernel's fused multiply-adds), so equal to float32 rounding."""
    hyper = dict(lr=1e-3, beta1=0.9, beta2=0.999, weight_decay=0.01, eps=1e-8)
    fused, public = _adam_tensors(0), _adam_tensors(0)
    for p in fused[3] + public[3]:
        p.abs_()  # exp_avg_sq >= 0
    steps_f, steps_p = [torch.tensor(0.0) for _ in fused[0]], [torch.tensor(0.0) for _ in public[0]]
    for step in range(20):
        grads = [torch.randn(p.shape, generator=torch.Generator().manual_seed(step)) for p in fused[0]]
        private_apis.increment_(steps_f)
        private_apis.fused_adam_(fused[0], grads, fused[2], fused[3], steps_f, **hyper)
        for p, g, m, v, t in zip(public[0], grads, public[2], public[3], steps_p):
            t += 1
            private_apis.public_adam_(
                p, g, m, v, float(t), hyper["lr"], hyper["beta1"], hyper["beta2"], hyper["eps"], hyper["weight_decay"]
            )
    for a, b in zip(fused[0] + fused[2] + fused[3], public[0] + public[2] + public[3]):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    assert all(float(t) == 20.0 for t in steps_f)


def test_without_the_fused_kernel_adam_takes_the_public_form(monkeypatch):
    hyper = dict(lr=1e-3, beta1=0.9, beta2=0.999, weight_decay=0.0, eps=1e-8)
    a, b = _adam_tensors(1), _adam_tensors(1)
    for p in a[3] + b[3]:
        p.abs_()
    steps = [torch.tensor(3.0) for _ in a[0]]
    monkeypatch.setattr(private_apis, "has_fused_adam", lambda: False)
    private_apis.fused_adam_(a[0], a[1], a[2], a[3], steps, **hyper)
    for p, g, m, v in zip(*b):
        private_apis.public_adam_(p, g, m, v, 3.0, hyper["lr"], hyper["beta1"], hyper["beta2"], hyper["eps"], 0.0)
    for x, y in zip(a[0] + a[2] + a[3], b[0] + b[2] + b[3]):
        assert torch.equal(x, y)


def test_the_soft_updates_fallback_gives_the_same_bits(monkeypatch):
    g = torch.Generator().manual_seed(2)
    target = [torch.randn(5, 256, 256, generator=g), torch.randn(5, 3, generator=g)]
    source = [torch.randn_like(t) for t in target]
    fast = [t.clone() for t in target]
    private_apis.lerp_(fast, source, 0.005)
    monkeypatch.delattr(torch, "_foreach_lerp_")
    slow = [t.clone() for t in target]
    private_apis.lerp_(slow, source, 0.005)
    assert all(torch.equal(x, y) for x, y in zip(fast, slow)) and not torch.equal(fast[0], target[0])


@pytest.mark.parametrize("private", [True, False], ids=["private setter", "public fallback"])
def test_deterministic_mode_is_set_either_way(monkeypatch, private):
    before = (torch.are_deterministic_algorithms_enabled(), torch.is_deterministic_algorithms_warn_only_enabled())
    if not private:
        monkeypatch.setattr(private_apis, "DETERMINISTIC_SETTER", "_a_setter_a_later_torch_renamed")
    try:
        for mode in (True, False):
            private_apis.set_deterministic(mode)
            assert torch.are_deterministic_algorithms_enabled() is mode
            assert torch.is_deterministic_algorithms_warn_only_enabled() or not mode
    finally:
        torch.use_deterministic_algorithms(before[0], warn_only=before[1])


@pytest.mark.parametrize(
    "arguments",
    [
        ["buffer=klper,per,uniform", "env=walker2d", "seed=range(0,5)"],
        ["seed=0,1", "buffer=per", "seed=3,4", "agent.tau=0.01,0.005"],  # a repeated key keeps its first place
        ["train.total_steps=1000"],
        ["+hydra.x=1", "env=hopper,walker2d", "~log.kl_sigma"],
    ],
)
def test_the_sweep_expansion_is_hydras_basic_sweepers(arguments):
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    overrides = OverridesParser.create().parse_overrides(arguments)
    (theirs,) = BasicSweeper.split_arguments(overrides, None)
    assert private_apis.sweep_jobs(overrides) == theirs


def test_a_range_interval_sweep_is_refused_as_hydra_refuses_it():
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    overrides = OverridesParser.create().parse_overrides(["agent.tau=interval(0,1)"])
    with pytest.raises(HydraException, match="does not support sweep type"):
        private_apis.sweep_jobs(overrides)


@pytest.mark.parametrize(
    "override,pattern,group",
    [
        ("buffer.foo=1", "_CANNOT_OVERRIDE", "buffer.foo"),
        ("train.total_steps=abc", "_MERGING", "train.total_steps=abc"),
        ("seed=range(0,3)", "_NEEDS_MULTIRUN", "seed"),
    ],
)
def test_the_patterns_over_hydras_error_text_match_what_hydra_raises(override, pattern, group):
    """composition_errors.py reads these out of Hydra's messages; where a Hydra release rewords one,
    this fails (the command line would fall back to Hydra's own lines, with no near match)."""
    from hydra import initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.types import RunMode

    from klperbench import registry
    from klperbench.cli import composition_errors

    registry.register_configs()
    with initialize_config_module("klperbench.conf", version_base="1.3"):
        with pytest.raises(Exception) as e:
            GlobalHydra.instance().hydra.compose_config("config", [override], run_mode=RunMode.RUN)
    regex = getattr(composition_errors, pattern)
    m = regex.search(str(e.value).splitlines()[0].strip())
    assert m is not None and m.group(1) == group, f"Hydra now says {str(e.value)!r}; {pattern} ({regex.pattern}) no longer matches"


def test_the_hydra_session_still_composes_sweeps_and_reads_presets():
    """private_apis.HydraSession: every call the preflight makes of Hydra's own instance, each against
    what Hydra's public compose API or the files give, so a Hydra release that moves one fails here."""
    from hydra import compose, initialize_config_module
    from hydra.types import RunMode
    from omegaconf import OmegaConf

    from klperbench import registry

    registry.register_configs()
    private_apis.clear_hydra()
    with initialize_config_module("klperbench.conf", version_base="1.3"):
        hydra = private_apis.hydra_session()
        master = hydra.compose_config("config", ["env=pendulum", "seed=0,1"], run_mode=RunMode.MULTIRUN, from_shell=True)
        job = hydra.load_sweep_config(master, ["env=pendulum", "seed=1"])
        assert job.seed == 1 and job.env.id == "Pendulum-v1" and job.hydra.job.override_dirname == ""
        public = compose("config", ["env=pendulum", "seed=1"])
        assert OmegaConf.to_container(job.buffer, resolve=True) == OmegaConf.to_container(public.buffer, resolve=True)
        assert [str(o.key_or_group) for o in hydra.parse_overrides(["seed=0,1", "buffer=per"])] == ["seed", "buffer"]
        assert "pendulum" in hydra.group_options("env") and "hopper" in hydra.group_options("env")
        on_disk = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "env" / "pendulum.yaml"), resolve=False)
        assert on_disk.pop("defaults") == ["/env_family/gymnasium@_here_", "_self_"]  # Hydra keeps a file's defaults list apart
        assert hydra.preset("env", "pendulum") == on_disk and hydra.preset("env", "no_such_task") is None
    private_apis.clear_hydra()


def test_a_hydra_without_its_instance_is_named():
    from unittest import mock

    with mock.patch("hydra.core.global_hydra.GlobalHydra.instance", return_value=object()):
        with pytest.raises(RuntimeError, match=r"hydra-core \S+ has no GlobalHydra.instance\(\).hydra.config_loader"):
            private_apis.hydra_session()


def test_compositions_share_the_config_store_and_compose_the_same_configs():
    """private_apis.share_config_store: Hydra's caching repository still deep-copies a delegate that holds
    the ConfigStore (the reason for the method; where a release stops holding it, this fails, and the
    method can go), the store's copy is the store itself once shared, and every config composes to the
    same text as with the copies."""
    import copy

    from hydra import compose, initialize_config_module
    from hydra._internal.core_plugins.structured_config_source import StructuredConfigSource
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    from klperbench import registry

    assert isinstance(getattr(StructuredConfigSource("klperbench", "structured://"), "store", None), ConfigStore), (
        "Hydra's StructuredConfigSource no longer holds the ConfigStore: compositions no longer copy it, "
        "so private_apis.share_config_store is not needed"
    )
    registry.register_configs()
    commands = [["buffer=per", "env=hopper"], ["agent=sac", "buffer=laber", "env=cheetah-run"], ["experiment=paper_td3"]]

    def composed() -> list[str]:
        private_apis.clear_hydra()
        with initialize_config_module("klperbench.conf", version_base="1.3"):
            return [OmegaConf.to_yaml(compose("config", c)) for c in commands]

    had = ConfigStore.__dict__.get("__deepcopy__")
    try:
        if had is not None:
            del ConfigStore.__deepcopy__
        store = ConfigStore.instance()
        assert copy.deepcopy(store) is not store
        copied = composed()
        private_apis.share_config_store()
        assert copy.deepcopy(store) is store and copy.deepcopy({"s": store})["s"] is store
        assert composed() == copied
    finally:
        if had is None:
            del ConfigStore.__deepcopy__
        else:
            ConfigStore.__deepcopy__ = had
        private_apis.clear_hydra()


@pytest.mark.parametrize(
    "argv",
    [
        ["buffer=per", "env=pendulum"],
        ["-m", "buffer=per,uniform", "seed=0,1"],
        ["hydra.mode=MULTIRUN", "buffer=uniform", "seed=0,1,2"],
        ["hydra.mode=RUN", "buffer=uniform"],
    ],
)
def test_hydras_main_is_given_the_mode_hydra_would_compose(argv, tmp_path, monkeypatch):
    """private_apis.known_mode: the preflight's hydra.mode for a command equals what Hydra's own
    Hydra.get_mode composes for it (run, -m, hydra.mode= either way), and within the block get_mode
    returns it, restored after."""
    from hydra import initialize_config_module
    from hydra._internal.hydra import Hydra
    from hydra.core.global_hydra import GlobalHydra

    from klperbench.cli import preflight
    from klperbench.cli.main import prepare

    monkeypatch.chdir(tmp_path)
    prepare(argv)
    assert preflight.composed_mode is not None
    (mode,) = preflight.composed_mode
    overrides = [a for a in argv if a != "-m"]
    private_apis.clear_hydra()
    with initialize_config_module("klperbench.conf", version_base="1.3"):
        hydra = GlobalHydra.instance().hydra
        assert hydra.get_mode(config_name="config", overrides=overrides) == mode
        original = Hydra.get_mode
        with private_apis.known_mode("told"):
            assert hydra.get_mode(config_name="config", overrides=overrides) == "told"
        assert Hydra.get_mode is original
    private_apis.clear_hydra()
