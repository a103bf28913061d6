"""klperbench's Adam (agents/adam.py) against torch.optim.Adam and against Algorithm 1 of Kingma & Ba
computed by hand; and the start-up it exists for: a run that never imports torch._dynamo."""

import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import TINY

from klperbench.agents.adam import Adam


def _pair(dtype, weight_decay, **torch_options):
    """The same parameters (a stacked weight and a bias) for both optimizers."""
    g = torch.Generator().manual_seed(0)
    ours = [torch.randn(3, 4, 5, generator=g, dtype=dtype).requires_grad_(), torch.randn(3, 5, generator=g, dtype=dtype).requires_grad_()]
    theirs = [p.detach().clone().requires_grad_() for p in ours]
    return (
        ours,
        theirs,
        Adam(ours, lr=3e-3, weight_decay=weight_decay),
        torch.optim.Adam(theirs, lr=3e-3, weight_decay=weight_decay, **torch_options),
    )


def _steps(ours, theirs, opt, ref, n=5):
    g = torch.Generator().manual_seed(1)
    for _ in range(n):
        for a, b in zip(ours, theirs):
            a.grad = torch.randn(a.shape, generator=g, dtype=a.dtype)
            b.grad = a.grad.clone()
        opt.step()
        ref.step()


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("weight_decay", [0.0, 1e-2])
def test_fused_step_is_torch_fused_adam_to_the_bit(dtype, weight_decay):
    ours, theirs, opt, ref = _pair(dtype, weight_decay, fused=True)
    assert opt.fused
    _steps(ours, theirs, opt, ref)
    for a, b in zip(ours, theirs):
        assert torch.equal(a, b)
    mine, torchs = opt.state_dict(), ref.state_dict()
    assert mine["param_groups"] == torchs["param_groups"]  # the checkpoint layout, keys and all
    assert mine["state"].keys() == torchs["state"].keys()
    for i in torchs["state"]:
        assert mine["state"][i].keys() == torchs["state"][i].keys()
        for key, value in torchs["state"][i].items():
            assert mine["state"][i][key].dtype == value.dtype and torch.equal(mine["state"][i][key], value), key


def test_unfused_step_is_torch_single_tensor_adam():
    ours, theirs, opt, ref = _pair(torch.float64, 1e-2, foreach=False)
    opt.fused = False  # the path of a device without the fused kernel
    _steps(ours, theirs, opt, ref)
    for a, b in zip(ours, theirs):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-15)


def test_three_steps_follow_algorithm_1_by_hand():
    lr, b1, b2, eps, wd = 0.01, 0.9, 0.999, 1e-8, 0.1
    theta = np.array([0.5, -2.0, 3.0])
    grads = [np.array([1.0, 0.0, -4.0]), np.array([0.5, 2.0, -1.0]), np.array([-3.0, 1.0, 0.0])]
    p = torch.tensor(theta, requires_grad=True)
    opt = Adam([p], lr=lr, weight_decay=wd)
    m, v = np.zeros(3), np.zeros(3)
    for t, grad in enumerate(grads, start=1):
        p.grad = torch.tensor(grad)
        opt.step()
        grad = grad + wd * theta
        m, v = b1 * m + (1 - b1) * grad, b2 * v + (1 - b2) * grad**2
        theta = theta - lr * (m / (1 - b1**t)) / (np.sqrt(v / (1 - b2**t)) + eps)
        np.testing.assert_allclose(p.detach().numpy(), theta, rtol=1e-13, atol=0)
    assert float(opt.state[p]["step"]) == 3.0


def test_state_written_before_the_first_step_is_kept_and_continued():
    """As a checkpoint's state is loaded (Stack.load_optimizer_state writes opt.state[p]): the step
    continues from it, as torch's Adam continues after load_state_dict."""
    ours, theirs, opt, ref = _pair(torch.float64, 0.0, fused=True)
    _steps(ours, theirs, opt, ref, n=2)
    fresh = [p.detach().clone().requires_grad_() for p in theirs]
    resumed = Adam(fresh, lr=3e-3)
    for p, q in zip(fresh, theirs):
        resumed.state[p].update({k: v.clone() for k, v in ref.state[q].items()})
    _steps(fresh, theirs, resumed, ref, n=2)
    for a, b in zip(fresh, theirs):
        assert torch.equal(a, b)
    assert float(resumed.state[fresh[0]]["step"]) == 4.0


def test_zero_grad_hooks_and_parameters_without_gradient():
    a, b = torch.zeros(2, requires_grad=True), torch.zeros(2, requires_grad=True)
    opt, calls = Adam([a, b], lr=0.1), []
    opt.register_step_post_hook(lambda optimizer, args, kwargs: calls.append(optimizer))
    a.grad = torch.ones(2)
    opt.step()  # b has no gradient: untouched, no state, as in torch
    assert a.detach().tolist() == pytest.approx([-0.1, -0.1]) and b.detach().tolist() == [0.0, 0.0]
    assert b not in opt.state and list(opt.state_dict()["state"]) == [0] and calls == [opt]
    opt.zero_grad()
    assert a.grad is None
    with pytest.raises(ValueError, match="empty parameter list"):
        Adam([])


def test_a_run_never_imports_torch_dynamo():
    """torch.optim and torch.use_deterministic_algorithms would import torch._dynamo (2 s of start-up
    on a 2-core VM); a training run needs neither."""
    code = (
        "import sys, tempfile\nfrom klperbench.cli.compose import compose\nfrom klperbench.run.train import Trainer\n"
        f"Trainer(compose({[*TINY, 'train.total_steps=300', 'buffer=klper']!r}), tempfile.mkdtemp() + '/run').run()\n"
        "import torch\nassert torch.are_deterministic_algorithms_enabled() and torch.is_deterministic_algorithms_warn_only_enabled()\n"
        "print(sorted(m for m in sys.modules if m.startswith(('torch._dynamo', 'torch._inductor'))))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().splitlines()[-1] == "[]"


def test_a_members_slice_steps_as_it_would_alone_whatever_the_stack():
    """Issue 39: the fused kernel rounds a tensor's SIMD tail differently from its body, so one call over
    stacked (K, n) parameters gave member 0 other bits than its solo run (K = 1) for n = 3 or 17 within a
    few steps. per_member=True steps such slices as tensors of their own: member 0 equals its run alone."""
    import torch

    from klperbench.agents.adam import Adam

    for n in (3, 17, 48, 256):
        g = torch.Generator().manual_seed(n)
        alone = torch.randn(1, n, generator=g).requires_grad_()
        stacked = torch.cat([alone.detach(), torch.randn(4, n, generator=g)]).requires_grad_()
        solo_opt, stack_opt, plain_opt = Adam([alone], lr=1e-3), Adam([stacked], lr=1e-3, per_member=True), None
        plain = stacked.detach().clone().requires_grad_()
        plain_opt = Adam([plain], lr=1e-3)  # one call over the stack: what it was
        differed = False
        for _ in range(100):
            grad = torch.randn(5, n, generator=g) * 0.01
            alone.grad, stacked.grad, plain.grad = grad[:1].clone(), grad.clone(), grad.clone()
            solo_opt.step(), stack_opt.step(), plain_opt.step()
            assert torch.equal(stacked.detach()[0], alone.detach()[0]), n
            assert torch.equal(stack_opt.state[stacked]["exp_avg_sq"][0], solo_opt.state[alone]["exp_avg_sq"][0]), n
            differed |= not torch.equal(plain_opt.state[plain]["exp_avg_sq"][0], solo_opt.state[alone]["exp_avg_sq"][0])
        if n in (3, 17):
            assert differed, n  # the kernel's tail does round differently here: the test can fail
