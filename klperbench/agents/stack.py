"""K actor-critics of the same shapes trained as one: every parameter of every member's modules is a
view of one stacked (K, ...) tensor (W^T stacked, or W for a narrow layer: `stack_parameter`), so
one batched matmul evaluates the K networks and one Adam step updates the K members. Adam is
elementwise, so one Adam over stacked tensors is K Adams with the same hyperparameters; a solo run is
a stack of one (K = 1), through the same code.

    stack = Stack(agents, optimizers={"critic": (["critic1", "critic2"], lr, weight_decay), ...})
    stack.net("critic1")(obs, action)    (K, n, m), (K, n, l) -> (K, n)      one torch.baddbmm per layer
    stack.noise((K, b, l), std)          member k's draw from member k's own generator
    stack.optimizers["critic"].step()    all K members' critics

The members' own modules stay usable one at a time (evaluation, acting, state_dict): their parameters
share memory with the stack, so a stack update is visible in every member and a member's
load_state_dict writes into the stack. Each member's optimizer state is exported in the layout a
per-member torch Adam over that member's parameters has (`optimizer_state`), so checkpoints do not
depend on which members trained together.
"""

from __future__ import annotations

import copy
from contextlib import nullcontext

import torch
from torch import nn

from klperbench import private_apis
from klperbench.agents.adam import Adam

PRECISIONS = ("fp32", "bf16", "fp64")


def stacked_mlp(kinds: list[type], params: list[torch.Tensor], x: torch.Tensor, fp32_head: bool = True) -> torch.Tensor:
    """The Linear/ReLU/Tanh layers of an nn.Sequential, with weights as W^T (K, in, out) (a view where
    W is stored, `StackedModule.oriented`) and biases (K, out): x (K, n, in) -> (K, n, out); member
    k's slice is member k's network (x_k W_k^T + b_k per layer).

    Under bf16 autocast (precision=bf16) the last Linear runs in the weights' precision: a Q value
    rounded to bf16 (8 significant bits: a spacing of 1 at Q = 150) drowns the per-step reward that
    TD learning regresses on, and TD3 on Hopper-v5 then collapses to a saturated policy at once
    (docs/ensembles.md); the hidden layers, where the matmul time is, stay in bf16. `fp32_head=False`
    leaves the last Linear to autocast too (bf16 output), for passes that only rank candidates
    (`StackedModule.ranking`)."""
    i, last = 0, len(params) - 2  # params are the Linears' (weight, bias) pairs: the last one's weight
    ours = False  # whether x is a matmul's output made here, which an activation may overwrite
    for kind in kinds:
        if kind is nn.Linear:
            weight, bias = params[i], params[i + 1]
            if i == last and fp32_head and x.dtype != weight.dtype:
                with torch.autocast(device_type=x.device.type, enabled=False):
                    x = stacked_linear(x.to(weight.dtype), weight, bias)
            else:
                x = stacked_linear(x, weight, bias)
            i, ours = i + 2, True
        elif kind in (nn.ReLU, nn.Tanh):
            # In place on the matmul's output (whose backward does not need it; ReLU's and Tanh's use
            # their own output, so a second activation in a row may not overwrite it): a new (K, n, 256)
            # tensor per activation was a pass over fresh memory, several times slower than in place
            # (benchmarks/README.md).
            if ours:
                x = torch.relu_(x) if kind is nn.ReLU else torch.tanh_(x)
            else:
                x = torch.relu(x) if kind is nn.ReLU else torch.tanh(x)
            ours = False
        else:
            raise TypeError(f"stacked_mlp has no batched form of layer {kind.__name__}")
    return x


def stacked_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """x_k W_k^T + b_k for every member k: x (K, n, in), weight W^T (K, in, out) (a view of the
    stored W where the layer is narrow, `stack_parameter`), bias (K, out) -> (K, n, out).

    A one-output layer (a critic's Q head) is a product and a sum over `in`, for any K: the batched
    matmul with one output column took several times as long, forward and backward (benchmarks/README.md),
    and MKL computes that column for one member (K = 1) in another order than for several, so a member's
    Q values, and its whole run, depended on its group's size. The product and sum give member k the
    same bits whatever K (tests/agents/test_stack.py), at a small cost per head in a solo run. A pass under autocast (a one-action
    actor's bf16 ranking pass) keeps the matmul, which accumulates in fp32 where the product would
    round every term to bf16."""
    if weight.shape[-1] == 1 and not torch.is_autocast_enabled(x.device.type):
        return (x * weight.transpose(-1, -2)).sum(-1, keepdim=True) + bias.unsqueeze(-2)
    return torch.baddbmm(bias.unsqueeze(-2), x, weight)


ACTIVATIONS = {nn.ReLU: "relu", nn.Tanh: "tanh"}  # the layers oneDNN fuses into the Linear before them


def linear_pointwise():
    """oneDNN's fused linear + activation, or None (private_apis.linear_pointwise)."""
    return private_apis.linear_pointwise()


def fused_layers(kinds: list[type]) -> list[str] | None:
    """The activation fused into each Linear of an nn.Sequential's layer kinds ("none" where another
    Linear or the end follows), or None if it has a layer that cannot be fused."""
    out = []
    for i, kind in enumerate(kinds):
        if kind is nn.Linear:
            out.append(ACTIVATIONS.get(kinds[i + 1], "none") if i + 1 < len(kinds) else "none")
        elif kind not in ACTIVATIONS or i == 0 or kinds[i - 1] is not nn.Linear:
            return None
    return out


def fused_ranking_mlp(
    activations: list[str], params: list[torch.Tensor], x: torch.Tensor, members: list[int] | None = None
) -> torch.Tensor:
    """`stacked_mlp` with fp32_head=False under bf16 autocast, without gradients (KLPER's scoring
    pass on a CPU): per member, each Linear and its activation as one oneDNN call in bf16. A ReLU is
    applied to the float32 accumulator before its one rounding to bf16, so the values equal autocast's
    baddbmm then relu exactly; a Tanh is rounded once instead of twice (autocast rounds its input to
    bf16 first), so actions differ from the unfused pass by at most one bf16 ulp (in a minority of
    them at a random initialisation). What it saves is the activations' own passes over the (n, 256) hidden
    states, which cost as much as the bf16 matmul (benchmarks/README.md). `members`: the stacked members
    x's slices belong to (default: all, in order), so a pass over some members copies no weights."""
    op, x = linear_pointwise(), x.to(torch.bfloat16)
    out = []
    for i, k in enumerate(range(x.shape[0]) if members is None else members):
        h = x[i]
        for j, activation in enumerate(activations):
            weight, bias = params[2 * j][k].t(), params[2 * j + 1][k]  # W (out, in), from the (K, in, out) view
            h = op(h, weight.to(torch.bfloat16), bias.to(torch.bfloat16), activation, [], "")
        out.append(h)
    return torch.stack(out)


def fusable(x: torch.Tensor) -> bool:
    """Whether a ranking pass on x runs as `fused_ranking_mlp`: a CPU tensor under bf16 autocast,
    no gradients, and this torch has oneDNN's fused linear."""
    return x.device.type == "cpu" and bf16_without_grad(x) and linear_pointwise() is not None


def bf16_without_grad(x: torch.Tensor) -> bool:
    """Whether a pass on x runs under bf16 autocast with gradients off (the update's targets, KLPER's
    scoring pass): the passes that can use a module's cached bf16 weights (`StackedModule.bf16_params`)."""
    kind = x.device.type
    return not torch.is_grad_enabled() and torch.is_autocast_enabled(kind) and torch.get_autocast_dtype(kind) == torch.bfloat16


def autocast(precision: str, device: torch.device):
    """bf16 autocast where `precision` is bf16 (forward passes only: master weights and Adam stay fp32);
    a no-op context for fp32 and fp64."""
    if precision == "bf16":
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return nullcontext()


NARROW = 16  # a Linear with fewer outputs than this is stored as W (stack_parameter)


def stack_parameter(per_member: list[torch.Tensor]) -> tuple[torch.Tensor, bool]:
    """The members' tensors stacked on a new leading axis as a leaf that requires grad, and whether
    it holds them transposed: a weight W (out, in) is stacked as W^T, (K, in, out) contiguous.
    `stacked_mlp` multiplies by W^T, so the bf16 cast of W^T is a plain copy, and the gradient that
    the matmul's backward produces for it is contiguous and becomes .grad as it is (stacking W, its
    transpose would be copied on every update: a transposing copy several times slower than a
    bf16 matmul of the same size). Member k's W is the view stacked[k].t().

    A narrow layer (out < NARROW: an actor's action head) is stacked as W, (K, out, in), as nn.Linear
    stores it, and multiplied through the transposed view (`StackedModule.oriented`): with W^T stored,
    the batched matmul with 3-8 output columns ran several times slower forward (benchmarks/README.md),
    from 16 outputs up the two layouts are level. Its gradient's
    transposing copy is as small as the layer."""
    if per_member[0].dim() != 2 or per_member[0].shape[0] < NARROW:  # a bias, or a narrow layer's W
        return torch.stack(per_member).requires_grad_(True), False
    return torch.stack([p.t() for p in per_member]).requires_grad_(True), True


def member_slice(stacked: torch.Tensor, k: int, transposed: bool) -> torch.Tensor:
    """Member k's tensor (a view) in its own layout, from a stacked parameter or its Adam state."""
    return stacked[k].t() if transposed else stacked[k]


class StackedModule:
    """One module of every member (each member's `critic1`, say), its parameters stacked and the
    members' own parameters made views of the stack. Calls the module's `stacked_forward`."""

    def __init__(self, modules: list[nn.Module]):
        self.template = modules[0]
        self.kinds = [type(layer) for layer in getattr(self.template, "net", ())]  # () for a module of parameters alone (SAC's log alpha)
        self.activations = fused_layers(self.kinds)  # for fused_ranking_mlp; None: not fusable
        self.params: list[torch.Tensor] = []
        self.transposed: list[bool] = []  # per parameter: stacked as W^T (stack_parameter)
        self.fp32_head = True  # the last Linear in the weights' precision under autocast (stacked_mlp)
        self.member_params = [p for m in modules for p in m.parameters()]
        self.casts: dict = {}  # bf16_params' cache, shared by this module's views
        self.steps = 0  # optimizer steps taken on these parameters (Stack counts them)
        self.members: list[int] | None = None  # a subset's members (`subset`)
        self.whole = self  # the module a view was made from
        for per_member in zip(*(list(m.parameters()) for m in modules)):
            stacked, transposed = stack_parameter([p.detach() for p in per_member])
            for k, p in enumerate(per_member):
                p.data = member_slice(stacked.data, k, transposed)  # the member's parameter now lives in the stack
            self.params.append(stacked)
            self.transposed.append(transposed)
        self.buffers = {
            name: torch.stack([dict(m.named_buffers())[name] for m in modules]).unsqueeze(-2) for name, _ in self.template.named_buffers()
        }  # (K, 1, ...): broadcast over the batch

    def __call__(self, *inputs: torch.Tensor) -> torch.Tensor:
        dtype = self.params[0].dtype  # float64 under precision=fp64; data arrive as float32
        return self.template.stacked_forward(self, *(x if x.dtype == dtype else x.to(dtype) for x in inputs))

    def subset(self, members: torch.Tensor) -> StackedModule:
        """The same module for some members only, for forward passes: each pass takes their slices of
        the parameters it uses (`pass_params`), so a bf16 pass copies no fp32 weights."""
        view = copy.copy(self)
        view.buffers = {k: v.index_select(0, members) for k, v in self.buffers.items()}
        view.members = members.tolist()
        return view

    def frozen(self) -> StackedModule:
        """The same networks with their parameters detached: a backward pass reaches the inputs only.
        The actor's loss -Q1(s, pi(s)) needs dQ1/da, not dQ1/dtheta (which the next critic step's
        zero_grad would discard), so this skips one weight-gradient matmul per critic layer."""
        view = copy.copy(self)
        view.params = [p.detach() for p in self.params]
        return view

    def ranking(self) -> StackedModule:
        """The same networks with the last Linear under autocast too (bf16 output under precision=bf16):
        for KLPER's scoring pass, whose candidates' ranking under a whole-bf16 actor almost always agrees
        with fp32 (benchmarks/klper_bf16_agreement.py measures how often, benchmarks/README.md). No training pass uses it."""
        view = copy.copy(self)
        view.fp32_head = False
        return view

    def bf16_params(self) -> list[torch.Tensor]:
        """The stacked parameters cast to bf16, cast again only when they have changed. Autocast casts a
        weight at every call outside one autocast region, and a target network's (no gradient) at every
        call, though the targets and the actor change every policy_delay-th update only: this cache is
        keyed on the version counters of the stacked tensors (bumped by the soft update) and of
        the members' own parameters (bumped by a member's load_state_dict, which writes through them).
        The fused Adam step bumps no version counter, so the key also holds the optimizer steps taken
        (`steps`, counted by the Stack's step hooks). The values are autocast's casts exactly (both round
        to nearest even). Views share the cache."""
        whole = self.whole
        key = (whole.steps, *(p._version for p in whole.params), *(p._version for p in whole.member_params))
        if whole.casts.get("key") != key:
            whole.casts.update(key=key, params=[p.detach().to(torch.bfloat16) for p in whole.params])
        return whole.casts["params"]

    def pass_params(self, x: torch.Tensor) -> list[torch.Tensor]:
        """The parameters a forward pass on x uses: the cached bf16 casts for a bf16 pass without
        gradients (the last Linear's kept in fp32 where `fp32_head`), else the parameters themselves;
        a subset's slices of them (copies, without gradients); each weight as W^T (K, in, out) (`oriented`)."""
        params = self.params
        if params[0].dtype == torch.float32 and bf16_without_grad(x):
            cast = self.bf16_params()
            params = [*cast[:-2], *params[-2:]] if self.fp32_head else cast
        if self.members is not None:
            index = torch.tensor(self.members, device=x.device)
            params = [p.detach().index_select(0, index) for p in params]
        return self.oriented(params)

    def oriented(self, params: list[torch.Tensor]) -> list[torch.Tensor]:
        """These stacked tensors with every weight as W^T (K, in, out): a narrow layer's stored W
        (`stack_parameter`) as its transposed view, which the matmul reads in place."""
        return [p if t or p.dim() != 3 else p.transpose(1, 2) for p, t in zip(params, self.transposed)]

    def mlp(self, x: torch.Tensor) -> torch.Tensor:
        if not self.fp32_head and self.activations is not None and fusable(x):
            return fused_ranking_mlp(self.activations, self.oriented(self.bf16_params()), x, self.members)
        return stacked_mlp(self.kinds, self.pass_params(x), x, self.fp32_head)


class Stack:
    """The stacked networks and optimizers of K agents of one class and config (see the module doc).

    optimizers: name -> (module names, lr, weight decay), e.g. TD3's critic optimizer over critic1 and
    critic2. Agents keep `stack` and `stack_index`; `total_updates` is shared (members update in lockstep).
    """

    def __init__(self, agents: list, optimizers: dict[str, tuple[list[str], float, float]], precision: str = "fp32"):
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        states = [a.state_dict() for a in agents] if hasattr(agents[0], "stack") else None
        self.agents, self.k = list(agents), len(agents)
        self.lead = agents[0]
        self.device = self.lead.device
        self.precision = precision
        self.modules = {name: StackedModule([a.modules_to_save[name] for a in agents]) for name in self.lead.modules_to_save}
        self.optimizer_modules = {name: modules for name, (modules, _, _) in optimizers.items()}
        self.transposed = {name: [t for m in modules for t in self.modules[m].transposed] for name, (modules, _, _) in optimizers.items()}
        self.optimizers = {
            # L2 as Lillicrap et al.; per member, so that a member's steps do not depend on K (adam.py)
            name: Adam([p for m in modules for p in self.modules[m].params], lr=lr, weight_decay=wd, per_member=True)
            for name, (modules, lr, wd) in optimizers.items()
        }
        for name, (modules, _, _) in optimizers.items():
            self.optimizers[name].register_step_post_hook(lambda *_, modules=modules: self.count_step(modules))
        self.total_updates = self.lead.total_updates
        for k, agent in enumerate(agents):
            agent.stack, agent.stack_index = self, k
        if states is not None:  # agents that trained before (another stack): carry their optimizer state over
            for agent, state in zip(agents, states):
                for name in self.optimizers:
                    self.load_optimizer_state(agent, name, state["optimizers"][name])

    def count_step(self, modules: list[str]) -> None:
        """An optimizer stepped these modules' parameters: their bf16 casts are out of date."""
        for name in modules:
            self.modules[name].steps += 1

    def net(self, name: str) -> StackedModule:
        return self.modules[name]

    def params(self, name: str) -> list[torch.Tensor]:
        return self.modules[name].params

    def autocast(self):
        """bf16 autocast for the update's forward passes under precision=bf16 (`autocast`)."""
        return autocast(self.precision, self.device)

    def noise(self, shape: tuple[int, ...], std: torch.Tensor) -> torch.Tensor:
        """Gaussian noise of shape (K, ...): member k's slice drawn from member k's generator, exactly
        the draw its solo run makes (torch.randn(shape[1:]))."""
        draws = [torch.randn(shape[1:], generator=a.generator, device=self.device) for a in self.agents]
        return (draws[0].unsqueeze(0) if self.k == 1 else torch.stack(draws)) * std

    def step_done(self) -> None:
        self.total_updates += 1
        for agent in self.agents:
            agent.total_updates = self.total_updates

    # -- one member's optimizer state, in a per-member Adam's layout -----------------------------------
    def optimizer_state(self, agent, name: str) -> dict:
        k, full, transposed = agent.stack_index, self.optimizers[name].state_dict(), self.transposed[name]
        state = {
            i: {
                key: (member_slice(v, k, transposed[i]).clone(memory_format=torch.contiguous_format) if v.dim() > 0 else v.clone())
                for key, v in s.items()
            }
            for i, s in full["state"].items()
        }
        return {"state": state, "param_groups": copy.deepcopy(full["param_groups"])}

    def load_optimizer_state(self, agent, name: str, member_state: dict) -> None:
        """Write one member's saved optimizer state (optimizer_state's layout) into its slice."""
        opt, k = self.optimizers[name], agent.stack_index
        params = [p for group in opt.param_groups for p in group["params"]]
        for i, saved in member_state["state"].items():
            p = params[int(i)]
            slot = opt.state[p]
            for key, v in saved.items():
                v = v.to(self.device)
                if v.dim() == 0:
                    slot[key] = v.clone()  # the step count: the same for every member of a lockstep stack
                else:
                    if key not in slot:
                        slot[key] = torch.zeros_like(p)
                    member_slice(slot[key], k, self.transposed[name][int(i)]).copy_(v)
        for group, saved_group in zip(opt.param_groups, member_state["param_groups"]):
            for key, value in saved_group.items():
                if key != "params":
                    group[key] = value
