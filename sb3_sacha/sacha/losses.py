"""SACHA's losses (Section IV-E): TD target (Eq. 3), critic loss (Eq. 4), actor losses (Eq. 5) and baseline (Eq. 6).

Shapes: ``B`` agent rows, 5 actions; Q tensors are (B, 5) — one value per own action of the agent-centred critic.
"""

from __future__ import annotations

import torch as th


def soft_state_value(q_next: th.Tensor, probs: th.Tensor, log_probs: th.Tensor, alpha: th.Tensor | float) -> th.Tensor:
    """Eq. 3's expectation E_{a'~pi}[Q(o', a') - alpha log pi(a'|o')], computed exactly over the 5 own actions."""
    return (probs * (q_next - alpha * log_probs)).sum(dim=-1)


def td_target(rewards: th.Tensor, dones: th.Tensor, gamma: float | th.Tensor, next_value: th.Tensor) -> th.Tensor:
    """Eq. 3: the regression target r~ + gamma (1 - done) V(o'), so that delta_i = Q_i(o_i, a_i) - target.

    With n-step returns ``rewards`` is the discounted sum over the m steps and ``gamma`` the per-sample gamma^m.
    """
    return rewards + gamma * (1.0 - dones) * next_value


def critic_loss(q_taken: th.Tensor, target: th.Tensor, weights: th.Tensor) -> th.Tensor:
    """Eq. 4: E_e sum_i delta_i^2 / M(e) — ``weights`` (B,) are 1/M(e) normalised to mean 1; q_taken (n_critics, B)."""
    delta = q_taken - target.unsqueeze(0)
    return 0.5 * (weights * delta.pow(2)).mean(dim=-1).sum()


def counterfactual_baseline(q_values: th.Tensor, probs: th.Tensor) -> th.Tensor:
    """Eq. 6: b(o, a_-i) = sum_a' pi(a'|o_i) Q_i(o_i, (a', a_-i)), with the neighbours' actions fixed."""
    return (probs * q_values).sum(dim=-1)


def counterfactual_actor_loss(
    q_values: th.Tensor, log_probs: th.Tensor, actions: th.Tensor, alpha: th.Tensor | float, weights: th.Tensor
) -> th.Tensor:
    """Eq. 5: score-function gradient with the multi-agent advantage Q_i(a_i) - b - alpha log pi(a_i), a_i ~ pi.

    ``actions`` holds one draw a_i per row, (B,), or S draws per row, (S, B): the estimate is then the mean over the
    draws (the same expectation of Eq. 5 with less variance). The advantage is a constant for the gradient;
    ``q_values`` must carry no gradient.
    """
    draws = actions.unsqueeze(0) if actions.dim() == 1 else actions  # (S, B)
    rows = draws.transpose(0, 1)  # (B, S)
    log_pi = log_probs.gather(-1, rows)
    baseline = counterfactual_baseline(q_values, log_probs.exp())
    advantage = q_values.gather(-1, rows) - baseline.unsqueeze(-1) - alpha * log_pi
    return -(weights.unsqueeze(-1) * log_pi * advantage.detach()).mean()


def expected_actor_loss(q_values: th.Tensor, log_probs: th.Tensor, alpha: th.Tensor | float, weights: th.Tensor) -> th.Tensor:
    """Discrete SAC's exact expectation sum_a pi(a)(alpha log pi(a) - Q(a)); its gradient is Eq. 5's in expectation."""
    probs = log_probs.exp()
    return (weights * (probs * (alpha * log_probs - q_values)).sum(dim=-1)).mean()


def forward_kl_actor_loss(
    q_values: th.Tensor, log_probs: th.Tensor, alpha: th.Tensor | float, weights: th.Tensor
) -> th.Tensor:
    """KL(softmax(Q/alpha) || pi) up to a constant: the same soft-greedy target, with gradient pi - softmax(Q/alpha).

    The reverse KL of ``expected_actor_loss`` scales the gradient of every action by its own probability, so an
    action the policy has nearly ruled out recovers slowly when the critic comes to prefer it; this one does not.
    """
    target = th.softmax(q_values.detach() / alpha, dim=-1)
    return -(weights * (target * log_probs).sum(dim=-1)).mean()


def entropy(log_probs: th.Tensor) -> th.Tensor:
    """(B,) entropy of each row's action distribution."""
    return -(log_probs.exp() * log_probs).sum(dim=-1)


def anchor_kl(anchor_log_probs: th.Tensor, log_probs: th.Tensor, weights: th.Tensor) -> th.Tensor:
    """KL(pi_anchor || pi) per row, weighted and averaged: keeps the actor near a frozen anchor policy (beyond the
    paper: the warm start's clone, ``anchor_coef``); ``anchor_log_probs`` must carry no gradient."""
    kl = (anchor_log_probs.exp() * (anchor_log_probs - log_probs)).sum(dim=-1)
    return (weights * kl).mean()
