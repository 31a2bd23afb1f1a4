"""GCMR's forward dynamics model: a probabilistic ensemble over the change of state.

The model state is the concatenation ``[observation, achieved_goal]``, so it predicts what both levels read
(the maze tasks keep x, y out of ``observation``; the achieved goal carries them). Actions are in SB3's
normalised [-1, 1] units, the units the low-level actor and the replay buffers use.

All members run in one batched matmul (``EnsembleLinear``); when predicting, each sample is routed to one
member drawn at random, so a prediction costs one member's forward pass rather than B of them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch as th
from torch import nn
from torch.nn import functional as F

MAX_LOGVAR = 0.5
MIN_LOGVAR = -10.0
"""Soft bounds of the predicted log-variance (the reference's fixed values)."""
MIN_RELATIVE_MSE = 0.01
"""A training round ends early once the held-out MSE is below this share of the targets' variance (the reference
stops below an absolute 0.01, which depends on the task's units: raw Fetch deltas start below it)."""


class EnsembleLinear(nn.Module):
    """``n_members`` independent linear layers applied to member-major input ``[n_members, batch, in]``."""

    def __init__(self, n_members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        weight = th.empty(n_members, in_features, out_features)
        nn.init.trunc_normal_(weight, std=1.0 / (2.0 * in_features**0.5))
        self.weight = nn.Parameter(weight)
        self.bias = nn.Parameter(th.zeros(n_members, 1, out_features))

    def forward(self, x: th.Tensor) -> th.Tensor:
        return th.baddbmm(self.bias, x, self.weight)


@dataclass
class DynamicsFit:
    """Outcome of one training round: mean training NLL of the last epoch, held-out MSE, epochs run."""

    nll: float
    holdout_mse: float
    epochs: int
    n_samples: int


def _forget_trained(module: DynamicsEnsemble, incompatible_keys: Any) -> None:
    """After a load, ``is_trained`` reads the loaded ``n_fits`` once."""
    module._trained = None


class DynamicsEnsemble(nn.Module):
    """B probabilistic members ``(s, a) -> N(mu, diag(sigma^2))`` over ``s' - s``, trained by Gaussian NLL.

    Inputs are standardised with statistics refit at every training round (kept as buffers, so they are
    saved with the weights); outputs are raw state changes, as in the reference.

    :param state_dim: Size of the model state ``[observation, achieved_goal]``.
    :param action_dim: Size of the (normalised) action.
    :param n_members: Ensemble size B.
    :param hidden_size: Width of the two hidden Swish layers.
    :param learning_rate: Adam learning rate.
    :param batch_size: Minibatch size per member.
    :param max_epochs: Upper bound of epochs per training round.
    :param holdout_fraction: Share of the round's samples held out for early stopping.
    :param eval_every: Epochs between held-out evaluations.
    :param patience: Stop after this many held-out evaluations without improvement.
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        n_members: int = 5,
        hidden_size: int = 256,
        learning_rate: float = 5e-3,
        batch_size: int = 512,
        max_epochs: int = 50,
        holdout_fraction: float = 0.2,
        eval_every: int = 5,
        patience: int = 4,
    ) -> None:
        super().__init__()
        for name, value in (("n_members", n_members), ("hidden_size", hidden_size), ("batch_size", batch_size), ("max_epochs", max_epochs), ("eval_every", eval_every), ("patience", patience)):
            if int(value) < 1:
                raise ValueError(f"dynamics_kwargs['{name}'] must be >= 1, got {value}.")
        if not 0.0 < holdout_fraction < 1.0:
            raise ValueError(f"dynamics_kwargs['holdout_fraction'] must be in (0, 1), got {holdout_fraction}.")
        self.state_dim, self.action_dim, self.n_members = state_dim, action_dim, n_members
        self.batch_size, self.max_epochs = batch_size, max_epochs
        self.holdout_fraction, self.eval_every, self.patience = holdout_fraction, eval_every, patience
        in_dim = state_dim + action_dim
        self.layers = nn.ModuleList(
            [
                EnsembleLinear(n_members, in_dim, hidden_size),
                EnsembleLinear(n_members, hidden_size, hidden_size),
                EnsembleLinear(n_members, hidden_size, 2 * state_dim),
            ]
        )
        self.register_buffer("input_mean", th.zeros(in_dim))
        self.register_buffer("input_std", th.ones(in_dim))
        self.register_buffer("state_low", th.full((state_dim,), -th.inf))
        self.register_buffer("state_high", th.full((state_dim,), th.inf))
        self.register_buffer("n_fits", th.zeros((), dtype=th.long))
        # Whether n_fits > 0, kept on the host: it is asked at every update, and reading the buffer would stall a GPU.
        self._trained: bool | None = False
        self.register_load_state_dict_post_hook(_forget_trained)
        self.optimizer = th.optim.Adam(self.parameters(), lr=learning_rate, fused=True)

    @property
    def is_trained(self) -> bool:
        """Whether at least one training round ran: GCMR's components wait for it."""
        if self._trained is None:
            self._trained = bool(self.n_fits > 0)
        return self._trained

    def forward(self, state: th.Tensor, action: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Mean and bounded log-variance of ``s' - s`` for member-major inputs ``[n_members, batch, dim]``."""
        x = (th.cat([state, action], dim=-1) - self.input_mean) / self.input_std
        for layer in self.layers[:-1]:
            x = F.silu(layer(x))
        mean, raw_logvar = self.layers[-1](x).chunk(2, dim=-1)
        logvar = MAX_LOGVAR - F.softplus(MAX_LOGVAR - raw_logvar)
        logvar = MIN_LOGVAR + F.softplus(logvar - MIN_LOGVAR)
        return mean, logvar

    def sample_delta(self, state: th.Tensor, action: th.Tensor, generator: th.Generator) -> th.Tensor:
        """A sample of ``s' - s`` for each row of ``[batch, dim]`` inputs, from one member drawn per row.

        Rows are dealt to members by a random permutation (a uniform member per row, in equal shares), so
        the batch runs as one member-major matmul. The Gaussian sample is reparameterised: gradients flow
        from the prediction into ``state`` and ``action`` (the penalty and the planning loss need that).
        The reference samples ``mu + U[0, 1) * sigma``; this is the paper's Gaussian.
        """
        n, b = state.shape[0], self.n_members
        per_member = -(-n // b)
        order = th.randperm(n, generator=generator).to(state.device)
        padded = th.cat([order, order[: per_member * b - n]])
        mean, logvar = self(state[padded].reshape(b, per_member, -1), action[padded].reshape(b, per_member, -1))
        noise = th.randn(mean.shape, generator=generator).to(mean.device)
        delta = (mean + noise * (0.5 * logvar).exp()).reshape(b * per_member, -1)[:n]
        return delta[th.argsort(order)]

    def predict(self, state: th.Tensor, action: th.Tensor, generator: th.Generator) -> th.Tensor:
        """A sampled next state, clipped to the range seen in training widened by half its width."""
        return th.max(th.min(state + self.sample_delta(state, action, generator), self.state_high), self.state_low)

    def nll(self, state: th.Tensor, action: th.Tensor, target: th.Tensor) -> th.Tensor:
        """Gaussian negative log-likelihood summed over members, for member-major ``[B, batch, dim]`` data."""
        mean, logvar = self(state, action)
        return (((mean - target) ** 2) * (-logvar).exp() + logvar).mean(dim=(1, 2)).sum()

    def _holdout_mse(self, state: th.Tensor, action: th.Tensor, target: th.Tensor) -> float:
        with th.no_grad():
            expand = (self.n_members, *state.shape)
            mean, _ = self(state.expand(*expand), action.expand(self.n_members, *action.shape))
            return float(((mean - target) ** 2).mean())

    def fit(self, state: th.Tensor, action: th.Tensor, target: th.Tensor, generator: th.Generator) -> DynamicsFit:
        """One training round (warm-started) on ``(state, action) -> target`` rows, with early stopping.

        The scaler is refit on the round's inputs. Each member walks the training rows in its own random
        order (the reference feeds all members the same minibatches, so they differ only by initialisation).
        Every ``eval_every`` epochs the held-out MSE of the members' means is checked; the round stops after
        ``patience`` checks without improvement, once the MSE is below ``MIN_RELATIVE_MSE`` of the targets'
        variance (never before the first epoch), or after ``max_epochs``.
        """
        n = state.shape[0]
        if n < 2:
            raise ValueError(f"The dynamics model needs at least 2 transitions to train, got {n}.")
        inputs = th.cat([state, action], dim=-1)
        self.input_mean.copy_(inputs.mean(0))
        self.input_std.copy_(inputs.std(0).nan_to_num(1.0).clamp_min(1e-6))
        low, high = state.min(0).values, state.max(0).values
        self.state_low.copy_(low - 0.5 * (high - low))
        self.state_high.copy_(high + 0.5 * (high - low))
        order = th.randperm(n, generator=generator).to(state.device)
        n_holdout = max(1, int(round(n * self.holdout_fraction)))
        holdout, train = order[:n_holdout], order[n_holdout:]
        n_train = train.shape[0]
        target_variance = float(target.var(0).mean().clamp_min(1e-12))
        best, stale, epoch, last_nll = float("inf"), 0, 0, float("nan")
        for epoch in range(self.max_epochs + 1):
            if epoch % self.eval_every == 0:
                mse = self._holdout_mse(state[holdout], action[holdout], target[holdout])
                stale = 0 if mse < best else stale + 1
                best = min(best, mse)
                converged = epoch > 0 and mse < MIN_RELATIVE_MSE * target_variance
                if stale >= self.patience or converged or epoch == self.max_epochs:
                    break
            member_orders = train[th.argsort(th.rand((self.n_members, n_train), generator=generator), dim=1).to(state.device)]
            total = 0.0
            for start in range(0, n_train, self.batch_size):
                rows = member_orders[:, start : start + self.batch_size]
                loss = self.nll(state[rows], action[rows], target[rows])
                if not th.isfinite(loss):
                    raise FloatingPointError(
                        f"The dynamics model's training loss is {float(loss)} (epoch {epoch}); the weights keep the "
                        "previous step. Check the observations for extreme values."
                    )
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                total += float(loss.detach()) * rows.shape[1]
            last_nll = total / n_train / self.n_members
        self.n_fits += 1
        self._trained = True
        return DynamicsFit(nll=last_nll, holdout_mse=best, epochs=epoch, n_samples=n)
