"""The paper's network: actor and critic MLPs with 4 hidden layers of 64 units and tanh, a Gaussian policy.

Observations are normalized by running statistics kept as buffers of the module, so a checkpoint's state dict
alone (tensors only, loaded with ``weights_only=True``) reproduces the policy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.distributions import Normal

HIDDEN = (64, 64, 64, 64)


def _layer(n_in: int, n_out: int, std: float = np.sqrt(2)) -> nn.Linear:
    layer = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, 0.0)
    return layer


def _mlp(n_in: int, n_out: int, out_std: float) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in HIDDEN:
        layers += [_layer(n_in, width), nn.Tanh()]
        n_in = width
    layers.append(_layer(n_in, n_out, out_std))
    return nn.Sequential(*layers)


class RunningNorm(nn.Module):
    """Running mean/variance of observations (Welford, batched), clipped standardization."""

    def __init__(self, dim: int, clip: float = 10.0):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.tensor(1e-4))
        self.clip = clip

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        batch_mean, batch_var, n = x.mean(0), x.var(0, unbiased=False), x.shape[0]
        delta = batch_mean - self.mean
        total = self.count + n
        self.mean += delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta**2 * self.count * n / total) / total
        self.count = total

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / torch.sqrt(self.var + 1e-8)).clamp(-self.clip, self.clip)


class MLPActorCritic(nn.Module):
    """Separate actor and critic MLPs (4 x 64, tanh) with a state-independent log standard deviation."""

    def __init__(self, obs_dim: int, act_dim: int, init_log_std: float = -0.5):
        super().__init__()
        self.obs_norm = RunningNorm(obs_dim)
        self.critic = _mlp(obs_dim, 1, out_std=1.0)
        self.actor_mean = _mlp(obs_dim, act_dim, out_std=0.01)
        self.actor_logstd = nn.Parameter(torch.full((1, act_dim), float(init_log_std)))

    def get_value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.critic(self.obs_norm(obs))

    def get_action_and_value(self, obs: torch.Tensor, action: torch.Tensor | None = None):
        x = self.obs_norm(obs)
        mean = self.actor_mean(x)
        dist = Normal(mean, self.actor_logstd.expand_as(mean).exp())
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action).sum(1), dist.entropy().sum(1), self.critic(x)

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action (the mean), for evaluation."""
        return self.actor_mean(self.obs_norm(obs.float()))


def load_policy(path: str | Path) -> tuple[MLPActorCritic, dict]:
    """Load a checkpoint written by ``baselines/ppo.py`` (no code is unpickled: ``weights_only=True``)."""
    checkpoint = torch.load(Path(path), map_location="cpu", weights_only=True)
    config = checkpoint["config"]
    model = MLPActorCritic(int(config["obs_dim"]), int(config["act_dim"]))
    model.load_state_dict(checkpoint["model"])
    model.eval()
    return model, config
