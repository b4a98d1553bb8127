"""Equations of Section IV (Eq. 2-6) against their definitions, and the parameter-averaging equivalence."""

from __future__ import annotations

from functools import partial

import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_sacha.common.layers import GraphConvolution, normalized_adjacency, observation_graph
from sb3_sacha.sacha import losses


def random_case(batch: int = 7, seed: int = 0) -> tuple[th.Tensor, th.Tensor]:
    gen = th.Generator().manual_seed(seed)
    return th.randn(batch, 5, generator=gen), th.randn(batch, 5, generator=gen)


def test_counterfactual_baseline_marginalises_the_own_action() -> None:
    logits, q = random_case()
    probs = F.softmax(logits, dim=-1)
    expected = th.stack([sum(probs[i, a] * q[i, a] for a in range(5)) for i in range(len(q))])
    th.testing.assert_close(losses.counterfactual_baseline(q, probs), expected)


def test_td_target_and_soft_value() -> None:
    logits, q_next = random_case()
    log_probs = F.log_softmax(logits, dim=-1)
    alpha, gamma = 0.3, 0.9
    value = losses.soft_state_value(q_next, log_probs.exp(), log_probs, alpha)
    manual = th.stack([sum(log_probs[i, a].exp() * (q_next[i, a] - alpha * log_probs[i, a]) for a in range(5))
                       for i in range(len(q_next))])
    th.testing.assert_close(value, manual)
    rewards, dones = th.arange(7.0), th.tensor([0, 1, 0, 0, 1, 0, 0.0])
    th.testing.assert_close(losses.td_target(rewards, dones, gamma, value), rewards + gamma * (1 - dones) * value)


def test_critic_loss_averages_over_the_agents_of_each_experience() -> None:
    q_taken = th.tensor([[1.0, 2.0, 3.0]])
    target = th.zeros(3)
    # experience e1 has 1 agent (row 0), e2 has 2 agents (rows 1, 2): E_e sum_i delta^2 / M(e) = (1 + (4 + 9) / 2) / 2
    counts = th.tensor([1.0, 2.0, 2.0])
    weights = (1 / counts) / (1 / counts).mean()
    eq4 = (1.0 / 1 + (4.0 + 9.0) / 2) / 2
    th.testing.assert_close(losses.critic_loss(q_taken, target, weights), th.tensor(0.5 * eq4))


def test_counterfactual_and_expected_actor_losses_have_the_same_expected_gradient() -> None:
    logits0, q = random_case(seed=1)
    alpha, weights = 0.2, th.ones(7)

    def grad_of(loss_fn) -> th.Tensor:
        logits = logits0.clone().requires_grad_(True)
        loss_fn(logits).backward()
        return logits.grad

    expected = grad_of(lambda lg: losses.expected_actor_loss(q, F.log_softmax(lg, -1), alpha, weights))
    # E_{a ~ pi} of the score-function gradient, enumerated exactly over the 5 actions
    probs = F.softmax(logits0, dim=-1)
    score = th.zeros_like(logits0)
    for a in range(5):
        actions = th.full((7,), a, dtype=th.long)
        g = grad_of(lambda lg, acts=actions: losses.counterfactual_actor_loss(q, F.log_softmax(lg, -1), acts, alpha, weights))
        score += probs[:, a : a + 1] * g
    th.testing.assert_close(score, expected, rtol=1e-5, atol=1e-6)


def logits_grad(logits0: th.Tensor, loss_fn) -> th.Tensor:
    logits = logits0.clone().requires_grad_(True)
    loss_fn(logits).backward()
    return logits.grad


def test_several_draws_per_row_average_the_single_draw_estimates() -> None:
    logits0, q = random_case(seed=3)
    grad_of = partial(logits_grad, logits0)
    alpha, weights = 0.3, th.rand(7) + 0.5
    draws = th.randint(0, 5, (4, 7))
    several = grad_of(lambda lg: losses.counterfactual_actor_loss(q, F.log_softmax(lg, -1), draws, alpha, weights))
    singles = [grad_of(lambda lg, acts=acts: losses.counterfactual_actor_loss(q, F.log_softmax(lg, -1), acts, alpha, weights))
               for acts in draws]
    th.testing.assert_close(several, th.stack(singles).mean(dim=0), rtol=1e-5, atol=1e-7)


def test_many_draws_per_row_approach_the_expected_gradient() -> None:
    logits0, q = random_case(seed=4)
    grad_of = partial(logits_grad, logits0)
    alpha, weights = 0.2, th.ones(7)
    expected = grad_of(lambda lg: losses.expected_actor_loss(q, F.log_softmax(lg, -1), alpha, weights))
    generator = th.Generator().manual_seed(0)  # seeded: the test must not depend on the global RNG's state
    draws = th.multinomial(F.softmax(logits0, dim=-1), 80_000, replacement=True, generator=generator).T
    estimate = grad_of(lambda lg: losses.counterfactual_actor_loss(q, F.log_softmax(lg, -1), draws, alpha, weights))
    th.testing.assert_close(estimate, expected, rtol=0.0, atol=0.02 * float(expected.abs().max()))


def test_the_baseline_does_not_bias_the_policy_gradient() -> None:
    logits0, q = random_case(seed=2)
    probs = F.softmax(logits0, dim=-1)
    shifted = q + th.randn(7, 1)  # a per-row constant, like any function of the other agents' actions
    grads = []
    for values in (q, shifted):
        total = th.zeros_like(logits0)
        for a in range(5):
            logits = logits0.clone().requires_grad_(True)
            losses.counterfactual_actor_loss(values, F.log_softmax(logits, -1), th.full((7,), a), 0.0, th.ones(7)).backward()
            total += probs[:, a : a + 1] * logits.grad
        grads.append(total)
    th.testing.assert_close(grads[0], grads[1], rtol=1e-5, atol=1e-6)


def test_forward_kl_actor_loss_pulls_the_policy_to_the_boltzmann_policy_of_the_critic() -> None:
    logits0, q = random_case(seed=3)
    alpha, weights = 0.25, th.linspace(0.5, 1.5, 7)
    logits = logits0.clone().requires_grad_(True)
    losses.forward_kl_actor_loss(q, F.log_softmax(logits, -1), alpha, weights).backward()
    boltzmann = F.softmax(q / alpha, dim=-1)
    # d/dlogits of -sum_a p*(a) log pi(a) is pi - p*, per row weighted, averaged over rows
    th.testing.assert_close(logits.grad, weights[:, None] * (F.softmax(logits0, -1) - boltzmann) / 7)
    # the same fixed point as the reverse KL (discrete SAC): at pi = softmax(Q / alpha) both gradients vanish
    for loss_fn in (losses.forward_kl_actor_loss, losses.expected_actor_loss):
        at_target = (q / alpha).clone().requires_grad_(True)
        loss_fn(q, F.log_softmax(at_target, -1), alpha, weights).backward()
        th.testing.assert_close(at_target.grad, th.zeros_like(q), atol=1e-6, rtol=0)
    # unlike the reverse KL, an action the policy has nearly ruled out still gets a full-size push when Q favours it
    ruled_out = th.tensor([[8.0, 0.0, 0.0, 0.0, 0.0]], requires_grad=True)
    favoured = th.tensor([[0.0, 1.0, 0.0, 0.0, 0.0]])
    grads = []
    for loss_fn in (losses.forward_kl_actor_loss, losses.expected_actor_loss):
        ruled_out.grad = None
        loss_fn(favoured, F.log_softmax(ruled_out, -1), 0.1, th.ones(1)).backward()
        grads.append(-ruled_out.grad[0, 1].item())
    assert grads[0] > 0.9 and 0.0 < grads[1] < 0.01


def test_gcn_normalisation_against_a_hand_computed_path_graph() -> None:
    adjacency = th.tensor([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=th.float32)
    # A~ = A + I has degrees 2, 3, 2
    s2, s3 = 2**-0.5, 3**-0.5
    expected = th.tensor([[s2 * s2, s2 * s3, 0], [s3 * s2, s3 * s3, s3 * s2], [0, s2 * s3, s2 * s2]])
    th.testing.assert_close(normalized_adjacency(adjacency), expected)


def test_gcn_layers_apply_eq2_with_sigmoid() -> None:
    th.manual_seed(0)
    gcn = GraphConvolution(4, num_layers=2)
    h0, adjacency = th.randn(3, 4), th.tensor([[0, 1, 0], [1, 0, 0], [0, 0, 0]], dtype=th.float32)
    p = normalized_adjacency(adjacency)
    h1 = th.sigmoid(p @ h0 @ gcn.weights[0].weight.T)
    th.testing.assert_close(gcn(h0, adjacency), th.sigmoid(p @ h1 @ gcn.weights[1].weight.T))


def test_observation_graph_links_agents_of_one_instance_inside_each_others_window() -> None:
    position = th.tensor([[0, 0], [4, 4], [5, 5], [0, 1]])
    instance_start = th.tensor([0, 0, 0, 3])
    graph = observation_graph(position, instance_start, radius=4)
    assert graph.tolist() == [[0, 1, 0, 0], [1, 0, 1, 0], [0, 1, 0, 0], [0, 0, 0, 0]]


def test_averaging_per_agent_updates_equals_one_step_on_the_mean_loss() -> None:
    """theta = sum_i theta_i / M with theta_i = theta - lr grad L_i (Sec. IV-E) equals SGD on mean_i L_i."""
    th.manual_seed(0)
    net = nn.Linear(4, 5)
    inputs, targets, lr = th.randn(6, 4), th.randn(6, 5), 0.1
    theta = [p.detach().clone() for p in net.parameters()]
    averaged = [th.zeros_like(p) for p in theta]
    for i in range(6):
        net.zero_grad()
        ((net(inputs[i : i + 1]) - targets[i : i + 1]) ** 2).sum().backward()
        for acc, p, p0 in zip(averaged, net.parameters(), theta):
            acc += (p0 - lr * p.grad) / 6
    net.zero_grad()
    ((net(inputs) - targets) ** 2).sum(dim=1).mean().backward()
    optimizer = th.optim.SGD(net.parameters(), lr=lr)
    optimizer.step()
    for p, expected in zip(net.parameters(), averaged):
        th.testing.assert_close(p.detach(), expected)
