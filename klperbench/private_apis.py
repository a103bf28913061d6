"""The private torch and Hydra APIs klperbench uses, each in one place with the public form it falls
back to where a release removes or renames it (tests/test_private_apis.py fails loudly when one is
gone, so the fallback is never taken unnoticed, and checks that each fallback gives the same result).

- `torch._fused_adam_`, `torch._foreach_add_`: torch.optim.Adam(fused=True)'s kernel without
  torch.optim, whose every Optimizer imports torch._dynamo (seconds of a run's start). Fallback:
  Adam in public tensor ops (`public_adam_`, torch.optim.Adam's single-tensor order).
- `torch._foreach_lerp_`: one call for all of a network's tensors in the soft update. Fallback:
  `Tensor.lerp_` per tensor (the same numbers).
- `torch._C._set_deterministic_algorithms`: spares the import of torch._inductor that
  `torch.use_deterministic_algorithms` does (seconds). Fallback: `torch.use_deterministic_algorithms`.
- `torch.ops.mkldnn._linear_pointwise`: Linear + activation as one oneDNN call in KLPER's bf16
  scoring pass. Fallback: None, and the pass runs unfused under autocast.
- `hydra._internal...BasicLauncher` (its class path only): recognising Hydra's default launcher in
  a multirun. Fallback: none needed; the comparison fails and the ensemble hint is not given.
- `GlobalHydra.instance().hydra` and its `config_loader` (`HydraSession`): the preflight composes every
  job of a sweep as the launcher will (`load_sweep_config`), the master config in multirun mode, and
  reads a group's presets unresolved. Hydra's public compose API composes one config in run mode only.
  No fallback: without them the command line cannot check a sweep before it starts, so the test fails
  loudly and `hydra_session` raises naming the Hydra version.

- `hydra.core.config_store.ConfigStore` given a `__deepcopy__` that returns the store itself
  (`share_config_store`): Hydra deep-copies its config repository at every composition, and the
  repository holds the ConfigStore, so each composition copied every stored schema, strategy, agent and
  task preset (`klperbench --help` composes once per group option). ConfigStore.load copies the node it
  returns, so nothing used the copies; Hydra's own main branch stopped holding the store for this reason.
  Fallback: none needed; without the method each composition copies the store again.
- `hydra._internal.hydra.Hydra.get_mode` (`known_mode`): Hydra's main composes the whole config a first
  time only to read `hydra.mode`; the preflight has composed that config already and hands its value
  over. Fallback: where Hydra has no such method, Hydra composes it itself (slower, the same result).

What each costs is measured by benchmarks/private_api_cost.py (benchmarks/README.md). Hydra's
sweep expansion is klperbench's own over Hydra's public override parser (`sweep_jobs`, checked
against Hydra's BasicSweeper by the test), and the patterns over Hydra's error text live in
composition_errors.py, each tried against the text Hydra raises by tests/test_private_apis.py.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import math
import sys
from collections import OrderedDict

import torch

BASIC_LAUNCHER = "hydra._internal.core_plugins.basic_launcher.BasicLauncher"  # Hydra's default launcher for -m


def has_fused_adam() -> bool:
    return hasattr(torch, "_fused_adam_") and hasattr(torch, "_foreach_add_")


def fused_adam_(params, grads, exp_avgs, exp_avg_sqs, steps, *, lr, beta1, beta2, weight_decay, eps) -> None:
    """One Adam step (steps already incremented) over these tensor lists: torch's fused kernel, or
    `public_adam_` where this torch has none."""
    if has_fused_adam():
        torch._fused_adam_(
            params, grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False, lr=lr, beta1=beta1, beta2=beta2,
            weight_decay=weight_decay, eps=eps, maximize=False,
        )  # fmt: skip
        return
    for p, g, m, v, t in zip(params, grads, exp_avgs, exp_avg_sqs, steps):
        public_adam_(p, g, m, v, float(t), lr, beta1, beta2, eps, weight_decay)


def increment_(steps: list[torch.Tensor]) -> None:
    if hasattr(torch, "_foreach_add_"):
        torch._foreach_add_(steps, 1)
    else:
        for t in steps:
            t += 1


def public_adam_(p, g, m, v, step: float, lr: float, beta1: float, beta2: float, eps: float, wd: float) -> None:
    """Kingma & Ba's Algorithm 1 with L2 decay in public tensor ops, in torch.optim.Adam's
    (single-tensor, non-fused) order: g <- g + wd theta; m, v updated; theta -= lr m_hat / (sqrt(v_hat) + eps)."""
    if wd:
        g = g.add(p, alpha=wd)
    m.lerp_(g, 1 - beta1)
    v.mul_(beta2).addcmul_(g, g.conj(), value=1 - beta2)
    bias1, bias2 = 1 - beta1**step, 1 - beta2**step
    denom = (v.sqrt() / math.sqrt(bias2)).add_(eps)
    p.addcdiv_(m, denom, value=-lr / bias1)


def lerp_(target: list[torch.Tensor], source: list[torch.Tensor], weight: float) -> None:
    """target <- target + weight (source - target), tensor by tensor."""
    if hasattr(torch, "_foreach_lerp_"):
        torch._foreach_lerp_(target, source, weight)
    else:
        for t, s in zip(target, source):
            t.lerp_(s, weight)


DETERMINISTIC_SETTER = "_set_deterministic_algorithms"  # in torch._C


def set_deterministic(mode: bool) -> None:
    """torch.use_deterministic_algorithms(mode, warn_only=True) without its import of torch._inductor,
    which loads all of torch._dynamo (seconds of every run's start; benchmarks/README.md) to set Inductor's
    own flag. Nothing here compiles with Inductor; where something already imported it, its flag is
    set as torch would."""
    setter = getattr(torch._C, DETERMINISTIC_SETTER, None)
    if setter is None:  # a torch without the private setter: the public call, import and all
        torch.use_deterministic_algorithms(mode, warn_only=True)
        return
    setter(mode, warn_only=True)
    if "torch._inductor.config" in sys.modules:
        sys.modules["torch._inductor.config"].deterministic = mode


@functools.cache
def linear_pointwise():
    """oneDNN's linear with a fused activation, torch.ops.mkldnn._linear_pointwise (the kernel
    torch.compile emits for Linear + ReLU on CPUs; no autograd), or None where this torch lacks it or
    this CPU's oneDNN has no bf16 kernels: without AVX-512 (an AVX2-only AMD EPYC, measured) it cannot
    create the bf16 primitive at all, and the ranking pass runs unfused under autocast instead."""
    try:
        if not (torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported()):
            return None
        return torch.ops.mkldnn._linear_pointwise
    except (AttributeError, RuntimeError):
        return None


def sweep_jobs(overrides) -> list[list[str]]:
    """The overrides of each job of a multirun, from Hydra's parsed overrides (public Override
    methods only), in the order Hydra's basic sweeper makes them: each key once, in the order it was
    first given, a later value of a key replacing an earlier one; the cartesian product over keys,
    the last key varying fastest. A range or interval sweep is refused as Hydra refuses it."""
    final: OrderedDict[str, list[str]] = OrderedDict()
    for override in overrides:
        key = override.get_key_element()
        if not override.is_sweep_override():
            final[key] = [f"{key}={override.get_value_element_as_str()}"]
        elif override.is_discrete_sweep():
            final[key] = [f"{key}={value}" for value in override.sweep_string_iterator()]
        else:
            from hydra.errors import HydraException

            raise HydraException(f"BasicSweeper does not support sweep type : {override.value_type.name}")
    return [list(job) for job in itertools.product(*final.values())]


class HydraSession:
    """Hydra's own instance inside `initialize_config_module` (GlobalHydra.instance().hydra), with the
    few calls the preflight makes of it and of its config loader; `compose_config` keeps Hydra's own
    signature, which composition_errors.py calls too."""

    def __init__(self, hydra):
        self._hydra, self._loader = hydra, hydra.config_loader

    def compose_config(self, *args, **kwargs):
        return self._hydra.compose_config(*args, **kwargs)

    def load_sweep_config(self, master, job: list[str]):
        """One job of a sweep, composed from the master config and the job's overrides, as a launcher does."""
        return self._loader.load_sweep_config(master, list(job))

    def parse_overrides(self, arguments: list[str]) -> list:
        from hydra.core.override_parser.overrides_parser import OverridesParser

        return OverridesParser.create(config_loader=self._loader).parse_overrides(arguments)

    def preset(self, group: str, name: str) -> dict | None:
        """conf/<group>/<name>.yaml as written (interpolations unresolved); None if there is none."""
        from omegaconf import OmegaConf

        found = self._loader.repository.load_config(f"{group}/{name}")
        return None if found is None else OmegaConf.to_container(found.config, resolve=False)

    def group_options(self, group: str) -> list[str]:
        return list(self._loader.get_group_options(group))


def clear_hydra() -> None:
    """Forget a Hydra instance left initialised (a second compose in one process, the tests'), as
    Hydra's compose API docs do it: GlobalHydra lives in hydra.core, not in the `hydra` package's API."""
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()


def hydra_session() -> HydraSession:
    """The running Hydra instance (call inside `initialize_config_module`); a RuntimeError naming the
    Hydra release where it no longer has the attributes used here."""
    import hydra
    from hydra.core.global_hydra import GlobalHydra

    instance = getattr(GlobalHydra.instance(), "hydra", None)
    loader = getattr(instance, "config_loader", None)
    needed = ("load_sweep_config", "get_group_options", "repository")
    if instance is None or not hasattr(instance, "compose_config") or any(not hasattr(loader, n) for n in needed):
        raise RuntimeError(
            f"hydra-core {hydra.__version__} has no GlobalHydra.instance().hydra.config_loader with {', '.join(needed)}: "
            "klperbench's preflight needs them (private_apis.py); install the hydra-core pyproject.toml names"
        )
    return HydraSession(instance)


def share_config_store() -> None:
    """Compositions share Hydra's ConfigStore instead of each deep-copying it (module docstring);
    idempotent."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.__deepcopy__ = _same_store


def _same_store(store, memo):
    return store


@contextlib.contextmanager
def known_mode(mode):
    """Within this block Hydra's main takes `mode` (a config's `hydra.mode`: None, RunMode.RUN or
    RunMode.MULTIRUN, as the preflight composed it) instead of composing the config once more to read it."""
    try:
        from hydra._internal.hydra import Hydra
    except ImportError:
        yield
        return
    original = getattr(Hydra, "get_mode", None)
    if original is None:
        yield
        return
    Hydra.get_mode = lambda self, config_name, overrides: mode
    try:
        yield
    finally:
        Hydra.get_mode = original
