"""What each private torch API in klperbench/private_apis.py saves over its public fallback.

    python benchmarks/private_api_cost.py [--members 8] [--rounds 7]

Arms alternated round by round, medians printed, one thread, the CPU named first:
- Adam: one step over a TD3 stack's critic parameters (K members, Hopper's shapes, 256-256),
  torch._fused_adam_ against public_adam_ tensor by tensor;
- the soft update of those parameters: torch._foreach_lerp_ against Tensor.lerp_ per tensor;
- deterministic mode in a fresh interpreter (`import torch` then the call): the private setter against
  torch.use_deterministic_algorithms, which imports torch._inductor;
- oneDNN's fused Linear + ReLU (bf16) against autocast's baddbmm then relu, where the CPU has bf16;
- Hydra: one composition of a run's config with the ConfigStore shared (`share_config_store`) against
  copied; `klperbench --help` in a fresh interpreter, shared against copied (it composes once per
  group option); and the composition Hydra's main makes only to read `hydra.mode`, which `known_mode`
  spares every command (its whole cost is what is saved).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from machine import cpu_model  # noqa: E402

from klperbench import private_apis  # noqa: E402


def critic_params(k: int) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    shapes = [(k, 14, 256), (k, 256), (k, 256, 256), (k, 256), (k, 1, 256), (k, 1)] * 2  # twin critics, W^T stacked
    return [torch.randn(s, generator=g) for s in shapes]


def timed(fn, n: int) -> float:
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n * 1e3


def adam_arms(k: int):
    params = critic_params(k)
    grads = [torch.randn_like(p) for p in params]
    m, v = [torch.zeros_like(p) for p in params], [torch.zeros_like(p) for p in params]
    steps = [torch.tensor(1.0) for _ in params]
    hyper = dict(lr=3e-4, beta1=0.9, beta2=0.999, weight_decay=0.0, eps=1e-8)

    def fused():
        private_apis.fused_adam_(params, grads, m, v, steps, **hyper)

    def public():
        for p, g, a, b in zip(params, grads, m, v):
            private_apis.public_adam_(p, g, a, b, 1.0, 3e-4, 0.9, 0.999, 1e-8, 0.0)

    return fused, public


def lerp_arms(k: int):
    target, source = critic_params(k), critic_params(k)

    def foreach():
        torch._foreach_lerp_(target, source, 0.005)

    def per_tensor():
        for t, s in zip(target, source):
            t.lerp_(s, 0.005)

    return foreach, per_tensor


def deterministic_seconds(call: str) -> float:
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", f"import torch; {call}"], check=True)
    return time.perf_counter() - t


def fused_linear_arms():
    x, w, b = torch.randn(256, 256).bfloat16(), torch.randn(256, 256).bfloat16(), torch.randn(256).bfloat16()
    op = private_apis.linear_pointwise()
    wt, xf, bf = w.float().t().unsqueeze(0), x.float().unsqueeze(0), b.float()

    def fused():
        op(x, w, b, "relu", [], "")

    def unfused():
        with torch.autocast("cpu", dtype=torch.bfloat16):
            torch.relu(torch.baddbmm(bf.unsqueeze(0).unsqueeze(0), xf, wt))

    return fused, unfused


def hydra_arms():
    """(shared, copied): one composition of a run's config, the ConfigStore shared or copied."""
    from hydra import compose, initialize_config_module
    from hydra.core.config_store import ConfigStore

    from klperbench import registry

    registry.register_configs()
    private_apis.share_config_store()
    shared_copy = ConfigStore.__deepcopy__
    context = initialize_config_module("klperbench.conf", version_base="1.3")
    context.__enter__()  # held for the benchmark's life: both arms compose in one Hydra instance

    def with_copy(share: bool):
        def arm():
            if share:
                ConfigStore.__deepcopy__ = shared_copy
            else:
                del ConfigStore.__deepcopy__
            try:
                compose("config", ["buffer=per", "env=hopper"])
            finally:
                ConfigStore.__deepcopy__ = shared_copy

        return arm

    return with_copy(True), with_copy(False)


def mode_composition_ms(rounds: int) -> float:
    """What Hydra's main spends composing the config to read hydra.mode (Hydra.get_mode), median ms."""
    from hydra.core.global_hydra import GlobalHydra

    hydra = GlobalHydra.instance().hydra
    return statistics.median(
        timed(lambda: hydra.get_mode(config_name="config", overrides=["buffer=per", "env=hopper"]), 3) for _ in range(rounds)
    )


HELP = (
    "import sys; from klperbench import private_apis; {patch}; "
    "from klperbench.cli.main import main; sys.argv = ['klperbench', '--help']; main()"
)


def help_seconds(shared: bool) -> float:
    patch = "pass" if shared else "private_apis.share_config_store = lambda: None"
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", HELP.format(patch=patch)], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t


def compare(name: str, arms: tuple, rounds: int, n: int) -> None:
    times: list[list[float]] = [[], []]
    for fn in arms:
        fn()
    for _ in range(rounds):
        for i, fn in enumerate(arms):
            times[i].append(timed(fn, n))
    private, public = (statistics.median(t) for t in times)
    print(f"| {name} | {private:.3f} ms | {public:.3f} ms | {public / private:.2f}x |", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--members", type=int, default=8)
    p.add_argument("--rounds", type=int, default=7)
    args = p.parse_args()
    if args.members < 1 or args.rounds < 1:
        p.error("--members and --rounds must be >= 1")
    torch.set_num_threads(1)
    print(f"CPU: {cpu_model()}; torch {torch.__version__}; one thread; {args.rounds} rounds alternated, medians")
    print("| what | private API | public fallback | fallback / private |")
    print("|---|---|---|---|")
    compare(f"Adam step, TD3 critics, K = {args.members}", adam_arms(args.members), args.rounds, 20)
    compare(f"soft update, TD3 critics, K = {args.members}", lerp_arms(args.members), args.rounds, 50)
    calls = ("torch._C._set_deterministic_algorithms(True, warn_only=True)", "torch.use_deterministic_algorithms(True, warn_only=True)")
    seconds: list[list[float]] = [[], []]
    for _ in range(min(args.rounds, 5)):
        for i, call in enumerate(calls):
            seconds[i].append(deterministic_seconds(call))
    a, b = (statistics.median(s) for s in seconds)
    print(f"| import torch + deterministic mode (fresh interpreter) | {a:.2f} s | {b:.2f} s | +{b - a:.2f} s |")
    if private_apis.linear_pointwise() is not None:
        compare("Linear 256x256 + ReLU, bf16, 256 states", fused_linear_arms(), args.rounds, 200)
    else:
        print("oneDNN's fused bf16 linear: not measured (this CPU's oneDNN has no bf16 kernels; the pass runs unfused)")
    compare("Hydra: one composition of a run's config, the ConfigStore shared / copied", hydra_arms(), args.rounds, 5)
    spared = mode_composition_ms(args.rounds)
    print(f"| Hydra's main: the composition it makes to read hydra.mode | 0 (known_mode) | {spared:.1f} ms | saved per command |")
    seconds = [[], []]
    for _ in range(min(args.rounds, 5)):
        for i, shared in enumerate((True, False)):
            seconds[i].append(help_seconds(shared))
    a, b = (statistics.median(s) for s in seconds)
    print(f"| `klperbench --help` (fresh interpreter), the ConfigStore shared / copied | {a:.2f} s | {b:.2f} s | +{b - a:.2f} s |")


if __name__ == "__main__":
    main()
