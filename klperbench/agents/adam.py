"""Adam (Kingma & Ba 2015, Algorithm 1) over a stack's parameters, with L2 weight decay as in
Lillicrap et al. (DDPG's critic): g <- g + wd * theta, then

    m <- b1 m + (1 - b1) g,    v <- b2 v + (1 - b2) g^2,    t <- t + 1
    theta <- theta - lr * (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)

It is torch.optim.Adam's arithmetic, and on CPU and CUDA the same single fused kernel that
torch.optim.Adam(fused=True) runs (`torch._fused_adam_`, through private_apis.py): the same numbers to the bit
(tests/agents/test_adam.py). What it leaves out is torch.optim's machinery for torch.compile. Every
torch.optim.Optimizer imports torch._dynamo on construction and on every step, to mark itself
untraceable. That import is a large part of each run's start-up (benchmarks/README.md, "Start-up"),
and nothing here is traced.

`state_dict()` has torch.optim.Adam's layout (state per parameter index: step, exp_avg, exp_avg_sq;
one param group with torch's keys), so checkpoints keep their format.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable

import torch

from klperbench import private_apis

FUSED_DEVICES = ("cpu", "cuda")  # where torch has the fused Adam kernel for float32 and float64


class Adam:
    """Adam over `params` (one param group), stepped by the fused kernel where the device has one."""

    def __init__(
        self,
        params: list[torch.Tensor],
        lr: float = 1e-3,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        weight_decay: float = 0.0,
        per_member: bool = False,
    ):
        params = list(params)
        # Stacked parameters (K, ...): step each member's slice as a tensor of its own. The fused kernel
        # computes a tensor's vector body and its last few elements (the tail past a multiple of the
        # SIMD width) with different roundings (fused multiply-adds in the body), so a member's Adam
        # state depended on where its elements fell in the stacked tensor, i.e. on K, the group's size.
        self.per_member = per_member
        if not params:
            raise ValueError("Adam got an empty parameter list")
        self.fused = all(p.device.type in FUSED_DEVICES and p.dtype in (torch.float32, torch.float64) for p in params)
        self.param_groups = [
            {
                "lr": lr,
                "betas": betas,
                "eps": eps,
                "weight_decay": weight_decay,
                "amsgrad": False,
                "maximize": False,
                "foreach": None,
                "capturable": False,
                "differentiable": False,
                "fused": self.fused,
                "decoupled_weight_decay": False,
                "params": params,
            }
        ]
        self.state: defaultdict[torch.Tensor, dict[str, torch.Tensor]] = defaultdict(dict)  # by parameter, as torch's
        self._post_hooks: list[Callable] = []

    @property
    def params(self) -> list[torch.Tensor]:
        return self.param_groups[0]["params"]

    def zero_grad(self, set_to_none: bool = True) -> None:
        for p in self.params:
            if set_to_none:
                p.grad = None
            elif p.grad is not None:
                p.grad.zero_()

    def register_step_post_hook(self, hook: Callable) -> None:
        """hook(optimizer, args, kwargs) after every step, as torch.optim calls it."""
        self._post_hooks.append(hook)

    @torch.no_grad()
    def step(self) -> None:
        group = self.param_groups[0]
        with_grad = [p for p in self.params if p.grad is not None]
        for p in with_grad:
            if not self.state.get(p):  # as torch.optim.Adam: state made at the first step (or loaded)
                self.state[p] = {
                    "step": torch.tensor(0.0, dtype=torch.float32, device=p.device),
                    "exp_avg": torch.zeros_like(p),
                    "exp_avg_sq": torch.zeros_like(p),
                }
        states = [self.state[p] for p in with_grad]
        (beta1, beta2), lr, eps, wd = group["betas"], group["lr"], group["eps"], group["weight_decay"]
        steps = [s["step"] for s in states]
        if self.fused and with_grad:
            private_apis.increment_(steps)
            tensors = [with_grad, [p.grad for p in with_grad], [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states]]
            if self.per_member and with_grad[0].shape[0] > 1:  # one member: its tensors are whole already
                tensors, steps = member_slices(tensors, steps)
            private_apis.fused_adam_(*tensors, steps, lr=lr, beta1=beta1, beta2=beta2, weight_decay=wd, eps=eps)
        else:
            for p, s in zip(with_grad, states):
                s["step"] += 1
                private_apis.public_adam_(p, p.grad, s["exp_avg"], s["exp_avg_sq"], float(s["step"]), lr, beta1, beta2, eps, wd)
        for hook in self._post_hooks:
            hook(self, (), {})

    def state_dict(self) -> dict:
        """torch.optim.Adam's layout: tensors by reference, parameters by index."""
        index = {id(p): i for i, p in enumerate(self.params)}
        groups = [
            {**{k: v for k, v in g.items() if k != "params"}, "params": [index[id(p)] for p in g["params"]]} for g in self.param_groups
        ]
        state = sorted((index[id(p)], dict(s)) for p, s in self.state.items() if s)
        return {"state": dict(state), "param_groups": groups}


# A member whose slice holds a multiple of this many elements starts and ends on a SIMD boundary in the
# stacked tensor (up to 16 float32 lanes, unrolled up to 4 times), so the kernel computes it as alone.
WHOLE_CHUNKS = 64


def member_slices(tensors: list[list[torch.Tensor]], steps: list[torch.Tensor]):
    """The fused kernel's tensor lists with each stacked (K, ...) tensor whose member slices would not
    start and end on a SIMD boundary (a bias of 3, a Q head's 1) split into its K slices (each member's
    step tensor repeated for them); the others stay whole, which costs the kernel nothing (splitting
    all of them made the Adam step much slower: benchmarks/group_independence_cost.py)."""
    params = tensors[0]
    split = [p.shape[0] > 1 and p[0].numel() % WHOLE_CHUNKS != 0 for p in params]
    out = [[piece for t, cut in zip(ts, split) for piece in (t.unbind(0) if cut else (t,))] for ts in tensors]
    return out, [step for p, step, cut in zip(params, steps, split) for _ in range(p.shape[0] if cut else 1)]
