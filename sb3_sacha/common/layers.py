"""Building blocks of SACHA's networks (Section IV-C/D): slot encoder, masked slot attention, graph convolution."""

from __future__ import annotations

import torch as th
from torch import nn


class ResidualBlock(nn.Module):
    """Two 3x3 convolutions with a skip connection (the authors' encoder uses three of these at 128 channels).

    :param channels: input, inner and output channels.
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)

    def forward(self, x: th.Tensor) -> th.Tensor:
        return th.relu(x + self.conv2(th.relu(self.conv1(x))))


class SlotEncoder(nn.Module):
    """Convolutional encoder of one 3 x L x L slot map, applied to all K slots with shared weights.

    :param fov_size: L.
    :param channels: width of the convolutions.
    :param residual_blocks: residual blocks at full resolution after the first convolution.
    :param features_dim: size of each slot encoding.
    """

    def __init__(self, fov_size: int = 9, channels: int = 32, residual_blocks: int = 0, features_dim: int = 128) -> None:
        super().__init__()
        layers: list[nn.Module] = [nn.Conv2d(3, channels, 3, padding=1), nn.ReLU()]
        layers += [ResidualBlock(channels) for _ in range(residual_blocks)]
        # one stride-2 reduction keeps the 9 x 9 window's layout at a quarter of the flattened size
        layers += [nn.Conv2d(channels, channels, 3, stride=2, padding=1), nn.ReLU(), nn.Flatten()]
        self.cnn = nn.Sequential(*layers)
        reduced = (fov_size + 1) // 2
        self.linear = nn.Sequential(nn.Linear(channels * reduced * reduced, features_dim), nn.ReLU())
        self.features_dim = features_dim

    def forward(self, fov: th.Tensor) -> th.Tensor:
        """(B, K, 3, L, L) -> (B, K, features_dim)."""
        batch, slots = fov.shape[:2]
        flat = self.linear(self.cnn(fov.reshape(batch * slots, *fov.shape[2:])))
        return flat.reshape(batch, slots, -1)


class SlotAttention(nn.Module):
    """Multi-head attention over the K slot tokens with empty slots masked out; returns the sum of the outputs.

    Slot 0 (the agent itself) is always present, so every row attends to at least one token.

    :param embed_dim: size of the tokens.
    :param num_heads: attention heads.
    :param residual: add each token to its attention output and layer-normalise the sum (a transformer block's first
        half; not in the paper, docs/algorithm.md); ``False`` sums the attention outputs as the paper describes.
    """

    def __init__(self, embed_dim: int, num_heads: int = 2, residual: bool = True) -> None:
        super().__init__()
        self.attention = nn.MultiheadAttention(embed_dim, num_heads, batch_first=True)
        self.norm = nn.LayerNorm(embed_dim) if residual else None

    def forward(self, tokens: th.Tensor, slot_mask: th.Tensor) -> th.Tensor:
        """tokens (B, K, D), slot_mask (B, K) with 1 = present -> (B, D)."""
        present = slot_mask > 0.5
        attended, _ = self.attention(tokens, tokens, tokens, key_padding_mask=~present, need_weights=False)
        if self.norm is not None:
            attended = self.norm(attended + tokens)
        return (attended * present.unsqueeze(-1)).sum(dim=1)


def normalized_adjacency(adjacency: th.Tensor) -> th.Tensor:
    """Eq. 2's propagation matrix D~^-1/2 (A + I) D~^-1/2 of an (M, M) 0/1 adjacency matrix (no self loops)."""
    a_tilde = adjacency + th.eye(adjacency.shape[0], device=adjacency.device, dtype=adjacency.dtype)
    inv_sqrt_degree = a_tilde.sum(dim=1).rsqrt()
    return inv_sqrt_degree[:, None] * a_tilde * inv_sqrt_degree[None, :]


def observation_graph(position: th.Tensor, instance_start: th.Tensor, radius: int) -> th.Tensor:
    """(N, N) float adjacency of agents of one instance (same ``instance_start``) inside each other's field of view."""
    near = (position[:, None, :] - position[None, :, :]).abs().amax(dim=-1) <= radius
    graph = near & (instance_start[:, None] == instance_start[None, :])
    graph.fill_diagonal_(False)
    return graph.float()


class GraphConvolution(nn.Module):
    """Eq. 2: H^(l+1) = sigma(D~^-1/2 A~ D~^-1/2 H^(l) W^(l)), stacked ``num_layers`` times (SACHA(C): two).

    :param features_dim: size of the node features, in and out of every layer.
    :param num_layers: graph convolution layers.
    :param activation: sigma, the activation class of every layer.
    """

    def __init__(self, features_dim: int, num_layers: int = 2, activation: type[nn.Module] = nn.Sigmoid) -> None:
        super().__init__()
        self.weights = nn.ModuleList(nn.Linear(features_dim, features_dim, bias=False) for _ in range(num_layers))
        self.activation = activation()

    def forward(self, features: th.Tensor, adjacency: th.Tensor) -> th.Tensor:
        """features (N, D), adjacency (N, N) without self loops -> (N, D)."""
        propagation = normalized_adjacency(adjacency)
        for weight in self.weights:
            features = self.activation(propagation @ weight(features))
        return features
