"""Networks: CASNET shapes over mixed families (incl. a DOF never seen), padding never entering
an RNN, critics that depend on every real action, the action layout, baselines.

References are independent of the code under test: per-sample forward passes on tightly padded
inputs (the batched result must equal them), explicit Python loops for the layout, counts of
what actually enters the recurrent cells (forward hooks), torch.distributions for densities.
"""

from __future__ import annotations

import pytest
import torch
from torch.nn.utils.rnn import PackedSequence

from casnet_warp.nn import (
    ObsSpec,
    actions_to_links,
    links_to_actions,
    make_policy,
    make_q,
    make_value,
    nearest_robot,
)
from casnet_warp.nn.casnet import set_rnn_path
from casnet_warp.nn.distributions import (
    action_mask,
    gaussian_entropy,
    gaussian_log_prob,
)
from kinematics.cascade import CascadeObs

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def chain_obs(dofs, K=None, F=3, ext=2, seed=0, pad_value=0.0):
    """Depth-1 batch of chains with the given DOFs, padded to K links."""
    g = torch.Generator().manual_seed(seed)
    K = K or max(dofs)
    B = len(dofs)
    link = torch.randn(B, 1, K, F, generator=g)
    n = torch.tensor(dofs)[:, None]
    real = torch.arange(K)[None, None] < n[..., None]
    link = torch.where(real[..., None], link, torch.full((), pad_value))
    return CascadeObs(
        link,
        n,
        torch.zeros(B, 1, 0),
        torch.ones(B, dtype=torch.long),
        torch.randn(B, ext, generator=g),
        1,
    )


def legged_obs(legs, L=6, K=3, F=4, F_limb=2, ext=5, seed=0, pad_value=0.0):
    """Depth-2 batch; ``legs[b]`` lists the links of each leg of robot b."""
    g = torch.Generator().manual_seed(seed)
    B = len(legs)
    n_links = torch.zeros(B, L, dtype=torch.long)
    for b, ls in enumerate(legs):
        n_links[b, : len(ls)] = torch.tensor(ls)
    link = torch.randn(B, L, K, F, generator=g)
    real = torch.arange(K)[None, None] < n_links[..., None]
    link = torch.where(real[..., None], link, torch.full((), pad_value))
    limb = torch.randn(B, L, F_limb, generator=g)
    limb_real = torch.arange(L)[None] < torch.tensor([len(x) for x in legs])[:, None]
    limb = torch.where(limb_real[..., None], limb, torch.full((), pad_value))
    return CascadeObs(
        link,
        n_links,
        limb,
        torch.tensor([len(x) for x in legs]),
        torch.randn(B, ext, generator=g),
        2,
    )


def tight(obs: CascadeObs, b: int) -> CascadeObs:
    """Sample b alone, padded no more than it needs."""
    L = int(obs.n_limbs[b])
    K = int(obs.n_links[b].max())
    return CascadeObs(
        obs.link[b : b + 1, :L, :K].clone(),
        obs.n_links[b : b + 1, :L].clone(),
        obs.limb[b : b + 1, :L].clone(),
        obs.n_limbs[b : b + 1].clone(),
        obs.external[b : b + 1].clone(),
        obs.depth,
    )


LEGS = [[2, 2, 2, 2], [3, 3, 3, 3, 3, 3], [2, 3, 2, 3], [3, 2, 2, 3, 2, 2]]


# ---------------------------------------------------------------------------------------------
# Layout


def test_action_layout_matches_loop():
    g = torch.Generator().manual_seed(1)
    n_links = torch.tensor([[2, 3, 0], [1, 1, 1], [3, 0, 0]])
    B, L, K = 3, 3, 3
    x = torch.randn(B, L, K, generator=g)
    A = 7
    out = links_to_actions(x, n_links, A)
    ref = torch.zeros(B, A)
    for b in range(B):
        j = 0
        for l in range(L):
            for k in range(int(n_links[b, l])):
                ref[b, j] = x[b, l, k]
                j += 1
    torch.testing.assert_close(out, ref, rtol=0, atol=0)
    back = actions_to_links(out, n_links, K)
    real = torch.arange(K)[None, None] < n_links[..., None]
    torch.testing.assert_close(back, torch.where(real, x, torch.zeros(())), rtol=0, atol=0)
    with pytest.raises(ValueError, match="actuators"):
        links_to_actions(x, n_links, 4)


def test_action_layout_with_features_nan_padding_and_gradients_matches_loop():
    """The cached gather layout: trailing feature dims, NaN in every padded slot (never read,
    zero gradient), repeated calls (cache hits) and a second layout of the same shape."""
    g = torch.Generator().manual_seed(2)
    B, L, K, F, A = 5, 3, 3, 2, 8
    for n_links in (torch.tensor([[2, 3, 0], [1, 1, 1], [3, 0, 0], [3, 3, 2], [1, 2, 0]]),
                    torch.tensor([[3, 3, 2], [2, 2, 2], [1, 0, 0], [1, 1, 0], [2, 0, 0]])):
        real = torch.arange(K)[None, None] < n_links[..., None]
        x = torch.randn(B, L, K, F, generator=g)
        x = torch.where(real[..., None], x, torch.full((), float("nan"))).requires_grad_(True)
        ref = torch.zeros(B, A, F)
        for b in range(B):
            j = 0
            for l in range(L):
                for k in range(int(n_links[b, l])):
                    ref[b, j] = x[b, l, k].detach()
                    j += 1
        for _ in range(2):
            out = links_to_actions(x, n_links, A)
            torch.testing.assert_close(out, ref, rtol=0, atol=0)
        out.sum().backward()
        torch.testing.assert_close(x.grad, real[..., None].expand(B, L, K, F).float())
        a = out.detach().clone()
        a[a == 0] = float("nan")  # padded actuators are never read either
        a.requires_grad_(True)
        back = actions_to_links(a, n_links, K)
        torch.testing.assert_close(back, torch.where(real[..., None], x.detach(), 0.0),
                                   rtol=0, atol=0)
        back.sum().backward()
        n_act = n_links.sum(1)
        assert torch.equal(a.grad[..., 0] != 0, torch.arange(A)[None] < n_act[:, None])
    # a layout first built under inference mode serves autograd later
    n_links = torch.tensor([[1, 2, 2], [3, 1, 0], [2, 2, 2], [1, 0, 0], [3, 3, 1]])
    with torch.inference_mode():
        links_to_actions(torch.randn(B, L, K, F), n_links, A)
    x = torch.randn(B, L, K, F, requires_grad=True)
    links_to_actions(x, n_links, A).sum().backward()
    assert x.grad is not None


# ---------------------------------------------------------------------------------------------
# Shapes and batch independence


@pytest.mark.parametrize("rnn,bidir", [("gru", False), ("lstm", False), ("gru", True)])
def test_casnet_depth1_mixed_and_unseen_dof(rnn, bidir):
    torch.manual_seed(0)
    train = chain_obs([1, 2, 3, 4, 5, 6])
    spec = ObsSpec.from_obs(train)
    pi = make_policy(
        "casnet",
        spec,
        rnn=rnn,
        bidirectional=bidir,
        encoder_hidden=16,
        meta_hidden=(32,),
        decoder_hidden=16,
        mean_gain=1.0,
    )
    v = make_value("casnet", spec, rnn=rnn, bidirectional=bidir, encoder_hidden=16)
    test = chain_obs([1, 2, 3, 4, 5, 6, 7], seed=3)  # 7 DOF: never in the spec
    mean, log_std = pi(test, num_actions=7)
    assert mean.shape == (7, 7) and log_std.shape == (7, 7)
    assert v(test).shape == (7,)
    mask = action_mask(test.n_actuators(), 7)
    assert bool((mean[~mask] == 0).all()) and bool((mean[mask] != 0).all())
    # batched result == each robot alone, tightly padded (padding and batch-mates irrelevant)
    for b in range(7):
        m1, _ = pi(tight(test, b), num_actions=b + 1)
        torch.testing.assert_close(mean[b, : b + 1], m1[0], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(v(test)[b], v(tight(test, b))[0], rtol=1e-5, atol=1e-6)


def test_casnet_depth2_mixed_legs():
    torch.manual_seed(0)
    obs = legged_obs(LEGS)
    spec = ObsSpec.from_obs(obs)
    assert spec.max_actuators == 18
    pi = make_policy(
        "casnet",
        spec,
        encoder_hidden=(8, 16),
        meta_hidden=(32,),
        decoder_hidden=(8, 16),
        mean_gain=1.0,
    )
    mean, log_std, rep = pi(obs, return_repr=True)
    assert mean.shape == (4, 18) and log_std.shape == (4, 18)
    assert rep["robot"].shape == (4, 16)
    assert rep["link_hidden"].shape == (4, 6, 3, 8)
    assert rep["limb_hidden"].shape == (4, 6, 16)
    n_act = obs.n_actuators()
    assert n_act.tolist() == [8, 18, 10, 14]
    for b in range(4):
        assert bool((mean[b, n_act[b] :] == 0).all())
        m1, _ = pi(tight(obs, b), num_actions=int(n_act[b]))
        torch.testing.assert_close(mean[b, : n_act[b]], m1[0], rtol=1e-5, atol=1e-6)
    # action j of robot b is decoded from link k of limb l, j = sum(n_links[b, :l]) + k
    head = pi.action_head(rep["link_decoded"]).squeeze(-1)
    for b, legs in enumerate(LEGS):
        j = 0
        for l, nl in enumerate(legs):
            for k in range(nl):
                torch.testing.assert_close(mean[b, j], head[b, l, k])
                j += 1
    assert make_value("casnet", spec, encoder_hidden=8)(obs).shape == (4,)
    assert make_q("casnet", spec, encoder_hidden=8)(obs, torch.randn(4, 18)).shape == (4,)


def test_represent_differs_between_robots():
    torch.manual_seed(0)
    obs = chain_obs([2, 3, 4])
    pi = make_policy("casnet", ObsSpec.from_obs(obs))
    rep = pi.represent(obs)
    assert rep["robot"].shape == (3, 64) and rep["link_hidden"].shape == (3, 1, 4, 64)
    assert torch.cdist(rep["robot"], rep["robot"])[~torch.eye(3, dtype=torch.bool)].min() > 0


def test_bad_input_errors():
    obs = chain_obs([2, 3])
    pi = make_policy("casnet", ObsSpec.from_obs(obs))
    bad = CascadeObs(obs.link, obs.n_links, obs.limb, obs.n_limbs, torch.zeros(2, 5), 1)
    with pytest.raises(ValueError, match="F_ext"):
        pi(bad)
    bad = CascadeObs(obs.link, obs.n_links + 5, obs.limb, obs.n_limbs, obs.external, 1)
    with pytest.raises(ValueError, match="n_links"):
        pi(bad)
    with pytest.raises(ValueError, match="decoder_hidden"):
        make_policy("casnet", ObsSpec.from_obs(legged_obs(LEGS)), decoder_hidden=(8, 8, 8))
    with pytest.raises(ValueError, match="unknown network"):
        make_policy("transformer", ObsSpec.from_obs(obs))


# ---------------------------------------------------------------------------------------------
# No padding enters an RNN


class _Handle:
    def __init__(self, undo):
        self.remove = undo


def _record_packed(module):
    """Record what every RNN cell of ``module`` is fed: forward pre-hooks on the torch RNNs
    (reference path: the input must be packed data) and wrappers around the recurrences of
    the packed GRU (``fastrnn._gru_forward``) and of the ensemble GRU (``fastrnn._ens_forward``),
    which receive the gathered steps."""
    from casnet_warp.nn import fastrnn

    fed = []

    def hook(mod, args):
        x = args[0]
        assert isinstance(x, PackedSequence), "an RNN was fed a padded tensor, not packed data"
        fed.append(x.data.shape[0])

    handles = [
        m.register_forward_pre_hook(hook)
        for m in module.modules()
        if isinstance(m, torch.nn.RNNBase)
    ]
    inner = fastrnn._gru_forward

    def recurrence(xp, *args, **kwargs):
        fed.append(xp.shape[0])
        return inner(xp, *args, **kwargs)

    fastrnn._gru_forward = recurrence
    inner_ens = fastrnn._ens_forward

    def ensemble(xp, *args, **kwargs):
        fed.append(xp.shape[1])
        return inner_ens(xp, *args, **kwargs)

    fastrnn._ens_forward = ensemble

    def undo():
        fastrnn._gru_forward = inner
        fastrnn._ens_forward = inner_ens

    return fed, handles + [_Handle(undo)]


@pytest.mark.parametrize("depth", [1, 2])
@pytest.mark.parametrize("rnn,path", [("gru", "ensemble"), ("gru", "packed"), ("lstm", "ensemble")])
def test_padding_never_enters_rnn(depth, rnn, path):
    torch.manual_seed(0)
    if depth == 1:
        mk = lambda v: chain_obs([1, 3, 5, 2], K=7, pad_value=v)  # noqa: E731
    else:
        mk = lambda v: legged_obs(LEGS, pad_value=v)  # noqa: E731
    clean = mk(0.0)
    spec = ObsSpec.from_obs(clean)
    nets = [
        make_policy("casnet", spec, rnn=rnn, encoder_hidden=8, decoder_hidden=8, mean_gain=1.0),
        make_value("casnet", spec, rnn=rnn, encoder_hidden=8),
        make_q("casnet", spec, rnn=rnn, encoder_hidden=8),
    ]
    for net in nets:
        set_rnn_path(net, path)
    A = spec.max_actuators
    act = torch.randn(clean.batch_size, A)
    n_act = clean.n_actuators()
    pad_act = torch.where(action_mask(n_act, A), act, torch.full((), float("nan")))

    def run(net, obs, a):
        if net is nets[0]:
            return net(obs)[0]
        return net(obs, a) if net is nets[2] else net(obs)

    n_real_links = int(clean.n_links.sum())
    n_real_limbs = int(clean.n_limbs.sum())
    for poison in (float("nan"), 1e30, -float("inf")):
        dirty = mk(poison)
        for net in nets:
            fed, handles = _record_packed(net)
            out_dirty = run(net, dirty, pad_act)
            for h in handles:
                h.remove()
            out_clean = run(net, clean, act)
            assert torch.isfinite(out_dirty).all()
            torch.testing.assert_close(out_dirty, out_clean, rtol=0, atol=0)
            # every packed element is a real link (level 1) or a real limb (level 2)
            assert all(n in (n_real_links, n_real_limbs) for n in fed)
            assert n_real_links in fed and (depth == 1 or n_real_limbs in fed)

    # gradients with respect to padded inputs are exactly zero, real ones are not
    link = clean.link.clone().requires_grad_(True)
    limb = clean.limb.clone().requires_grad_(True)
    obs = CascadeObs(link, clean.n_links, limb, clean.n_limbs, clean.external, clean.depth)
    for net in nets:
        link.grad = None
        limb.grad = None
        run(net, obs, act).pow(2).sum().backward()
        K = link.shape[2]
        real = torch.arange(K)[None, None] < clean.n_links[..., None]
        assert bool((link.grad[~real] == 0).all())
        assert bool((link.grad[real].abs().sum(-1) > 0).all())
        if depth == 2:
            limb_real = torch.arange(limb.shape[1])[None] < clean.n_limbs[:, None]
            assert bool((limb.grad[~limb_real] == 0).all())
            assert bool((limb.grad[limb_real].abs().sum(-1) > 0).all())


# ---------------------------------------------------------------------------------------------
# Critics depend on the action


@pytest.mark.parametrize("arch", ["casnet", "hcp_e", "hcp_i", "expert"])
@pytest.mark.parametrize("depth", [1, 2])
def test_q_depends_on_each_real_action(arch, depth):
    torch.manual_seed(0)
    obs = chain_obs([1, 4, 2, 6]) if depth == 1 else legged_obs(LEGS)
    spec = ObsSpec.from_obs(obs, robot_names=[f"r{i}" for i in range(obs.batch_size)])
    q = make_q(arch, spec)
    robot = torch.arange(obs.batch_size)
    a = (torch.rand(obs.batch_size, spec.max_actuators) * 2 - 1).requires_grad_(True)
    q(obs, a, robot).sum().backward()
    mask = action_mask(obs.n_actuators(), spec.max_actuators)
    assert bool((a.grad[~mask] == 0).all()), "padded actions must not influence Q"
    assert bool((a.grad[mask] != 0).all()), "every real actuator's action must influence Q"


# ---------------------------------------------------------------------------------------------
# Distributions


def test_masked_gaussian_log_prob_and_entropy():
    g = torch.Generator().manual_seed(0)
    mean = torch.randn(3, 5, generator=g)
    log_std = torch.randn(3, 5, generator=g) * 0.3
    a = torch.randn(3, 5, generator=g)
    n = torch.tensor([1, 3, 5])
    mask = action_mask(n, 5)
    a_pad = torch.where(mask, a, torch.full((), float("nan")))
    lp = gaussian_log_prob(mean, log_std, a_pad, mask)
    ent = gaussian_entropy(log_std, mask)
    for b in range(3):
        d = torch.distributions.Normal(mean[b, : n[b]], log_std[b, : n[b]].exp())
        torch.testing.assert_close(lp[b], d.log_prob(a[b, : n[b]]).sum())
        torch.testing.assert_close(ent[b], d.entropy().sum())


# ---------------------------------------------------------------------------------------------
# Baselines


def test_baselines_interface_and_limits():
    torch.manual_seed(0)
    obs = chain_obs([1, 2, 3], K=3)
    names = ["a", "b", "c"]
    spec = ObsSpec.from_obs(obs, robot_names=names)
    robot = torch.tensor([0, 1, 2])
    for arch in ("expert", "hcp_e", "hcp_i"):
        pi = make_policy(arch, spec, mean_gain=1.0)
        mean, log_std = pi(obs, robot)
        assert mean.shape == (3, 3) and log_std.shape == (3, 3)
        mask = action_mask(obs.n_actuators(), 3)
        assert bool((mean[~mask] == 0).all()) and bool((mean[mask] != 0).all())
        assert make_value(arch, spec)(obs, robot).shape == (3,)
        big = chain_obs([4], K=4)
        with pytest.raises(ValueError, match="at most 3"):
            pi(big, torch.tensor([0]))
        if arch != "hcp_e":
            with pytest.raises(ValueError, match="robot id"):
                pi(obs)
            with pytest.raises(ValueError, match="unknown"):
                pi(obs, torch.tensor([0, 1, 5]))


def test_expert_nets_are_independent():
    torch.manual_seed(0)
    obs = chain_obs([2, 2, 3], K=3)
    spec = ObsSpec.from_obs(obs, robot_names=["a", "b", "c"])
    pi = make_policy("expert", spec, mean_gain=1.0)
    robot = torch.tensor([0, 1, 2])
    before, _ = pi(obs, robot)
    with torch.no_grad():
        for p in pi.backbone.nets[1].parameters():
            p.add_(1.0)
    after, _ = pi(obs, robot)
    torch.testing.assert_close(after[[0, 2]], before[[0, 2]], rtol=0, atol=0)
    assert not torch.allclose(after[1], before[1])


def test_hcp_i_test_robot_gets_nearest_embedding():
    torch.manual_seed(0)
    obs = chain_obs([2, 3], K=3)
    spec = ObsSpec.from_obs(obs, robot_names=["a", "b"])
    pi = make_policy("hcp_i", spec, mean_gain=1.0)
    dist = torch.tensor([[0.9, 0.1], [0.2, 0.5]])  # new robot 0 is nearest "b", 1 nearest "a"
    like = nearest_robot(dist, ["a", "b"])
    assert like == ["b", "a"]
    pi.add_robots(["new0", "new1"], like)
    assert pi.robot_names == ["a", "b", "new0", "new1"]
    emb = pi.backbone.embedding.weight
    torch.testing.assert_close(emb[2], emb[1], rtol=0, atol=0)
    torch.testing.assert_close(emb[3], emb[0], rtol=0, atol=0)
    # the new robot acts exactly like its source robot on the same observation
    m_src, _ = pi(obs, torch.tensor([1, 1]))
    m_new, _ = pi(obs, torch.tensor([2, 2]))
    torch.testing.assert_close(m_new, m_src, rtol=0, atol=0)
    with pytest.raises(ValueError, match="unknown"):
        pi.add_robots(["x"], ["zzz"])
