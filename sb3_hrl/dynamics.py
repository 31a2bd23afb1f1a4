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

from sb3_hrl.arguments import accepts_integral_floats

MAX_LOGVAR = 0.5
MIN_LOGVAR = -10.0
"""The reference's soft bounds of the predicted log-variance."""
AT_BOUND_MARGIN = 0.05
"""A predicted log-variance within this of either bound counts as saturated in ``logvar_at_bound``."""
MIN_RELATIVE_MSE = 0.01
"""A training round ends early once the held-out MSE is below this share of the targets' variance (the reference
stops below an absolute 0.01, which depends on the task's units: raw Fetch deltas start below it)."""
SAMPLE_NOISES = ("gaussian", "uniform")
"""How a prediction samples around the mean: ``mu + N(0, 1) * sigma`` (the paper) or ``mu + U[0, 1) * sigma``
(the reference code: one-sided, biased by sigma / 2)."""
STOP_METRICS = ("nll", "weighted_mse", "mse")
"""Held-out metrics a training round can stop on (see ``DynamicsEnsemble``)."""
HOLDOUT_HASH = 2654435761
"""Knuth's multiplicative hash: a buffer slot is held out when ``slot * HOLDOUT_HASH mod 2^32`` falls in the
holdout share, so the same slots stay held out in every round."""
EVAL_CHUNK = 4096
"""Held-out rows per forward pass when the health statistics are computed."""


def holdout_slots(slots: th.Tensor, fraction: float) -> th.Tensor:
    """Boolean mask of the buffer ``slots`` that are held out from every training round."""
    return (slots.long() * HOLDOUT_HASH) % 2**32 < int(fraction * 2**32)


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
class DynamicsHealth:
    """How well the ensemble fits held-out rows, in the model's output units (normalised targets by default).

    :param mse: Squared error of the members' means.
    :param nll: Gaussian negative log-likelihood, ``err^2 / var + log var`` per output (up to a constant).
    :param calibration: Mean of ``err^2 / var``: 1 when the predicted variance matches the error, above 1 when
        the model is overconfident (this is the reference code's variance-weighted early-stopping error).
    :param logvar_at_bound: Share of the predicted log-variances within ``AT_BOUND_MARGIN`` of either bound.
    :param weight_norm: L2 norm of all the members' weights together.
    """

    mse: float
    nll: float
    calibration: float
    logvar_at_bound: float
    weight_norm: float


@dataclass
class DynamicsFit:
    """Outcome of one training round: its last epoch's mean training NLL, the health on the holdout after the
    round, the epochs and Adam steps it ran, and how many rows it had (training and held out)."""

    nll: float
    health: DynamicsHealth
    epochs: int
    updates: int
    n_samples: int
    n_holdout: int

    @property
    def holdout_mse(self) -> float:
        return self.health.mse


def _forget_trained(module: DynamicsEnsemble, incompatible_keys: Any) -> None:
    """After a load, ``is_trained`` reads the loaded ``n_fits`` once."""
    module._trained = None


def _fill_missing_state(module: DynamicsEnsemble, state_dict: dict[str, Any], prefix: str, *args: Any) -> None:
    """A state saved before the model scaled its targets loads as the model it was, with identity scaling."""
    for name, value in module.legacy_state().items():
        state_dict.setdefault(prefix + name, value)


class DynamicsEnsemble(nn.Module):
    """B probabilistic members ``(s, a) -> N(mu, diag(sigma^2))`` over ``s' - s``, trained by (beta-)Gaussian NLL.

    Inputs are standardised with statistics refit at every training round; so are the targets (unless
    ``normalize_targets=False``, the reference's raw state changes). Both are buffers, saved with the weights.

    A warm-started model refit every few thousand steps on a growing, drifting stream must not drift into
    overconfidence or saturation between rounds. Three settings keep it healthy: targets in units of their
    spread, so that the fixed log-variance bounds mean the same on every output (in raw units the Ant's joint
    velocity changes spread wider than the reference's cap of sigma = 1.28, so those outputs sit at it, where
    the soft cap leaves no gradient); early stopping on the held-out NLL, which turns up as soon as the variance
    gets overconfident where the MSE keeps falling, with each member rolled back to its best check (as MBPO's
    ensembles are); and an L2 weight decay (MBPO's; 5e-4 holds the weight norm level on the Ant's stream, where
    5e-5 let it grow by half in 18k steps). ``max_updates`` bounds a round's effort.

    A fourth setting is for heavy-tailed state changes, such as the Ant's joint velocities at contacts. The plain
    Gaussian NLL weighs each row's error by its inverse predicted variance, so where the variance is high the
    means stop being fitted; the variance then grows further, to the soft upper bound, where the raw output gets
    almost no gradient and stays. beta-NLL (Seitzer et al., 2022) multiplies each row's NLL by its predicted
    variance to the power ``nll_beta`` (not differentiated): it leaves each row's best variance where it was,
    the squared error, but keeps every row's mean fitted. It is used with an upper bound of 2 (sigma = 2.7
    spreads of the target), which the heavy tails need.

    :param state_dim: Size of the model state ``[observation, achieved_goal]``.
    :param action_dim: Size of the (normalised) action.
    :param n_members: Ensemble size B.
    :param hidden_size: Width of the two hidden Swish layers.
    :param learning_rate: Adam learning rate.
    :param batch_size: Minibatch size per member.
    :param max_epochs: Upper bound of epochs per training round.
    :param max_updates: Upper bound of Adam steps per training round; ``None`` for no bound (the reference).
    :param holdout_fraction: Share of the rows held out for early stopping and the health statistics.
    :param eval_every: Epochs between held-out evaluations.
    :param patience: Stop after this many held-out evaluations in which no member improved.
    :param stop_metric: Held-out metric of the early stop: ``"nll"``, ``"weighted_mse"`` (the reference code's
        ``err^2 / var``, which a growing variance also lowers) or ``"mse"`` (members' means only). With
        ``"nll"`` each member ends the round with the weights of its best check.
    :param weight_decay: Coefficient of the L2 penalty ``wd / 2 * ||W||^2`` on every layer's weights (0: the
        reference).
    :param normalize_targets: Standardise the state changes per output before fitting them.
    :param sample_noise: ``"gaussian"`` or ``"uniform"`` (the reference's one-sided noise, see ``SAMPLE_NOISES``).
    :param nll_beta: Exponent of beta-NLL's per-row weight ``var^beta`` (0: the plain NLL, the reference's).
    :param max_logvar: Upper soft bound of the predicted log-variance, in the units of the (scaled) targets.
    :param min_logvar: Lower soft bound of the predicted log-variance.
    """

    @accepts_integral_floats("dynamics_kwargs[{!r}]")
    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        n_members: int = 5,
        hidden_size: int = 256,
        learning_rate: float = 5e-3,
        batch_size: int = 512,
        max_epochs: int = 50,
        max_updates: int | None = 1000,
        holdout_fraction: float = 0.2,
        eval_every: int = 1,
        patience: int = 5,
        stop_metric: str = "nll",
        weight_decay: float = 5e-4,
        normalize_targets: bool = True,
        sample_noise: str = "gaussian",
        nll_beta: float = 0.5,
        max_logvar: float = 2.0,
        min_logvar: float = MIN_LOGVAR,
    ) -> None:
        super().__init__()
        counts = {"n_members": n_members, "hidden_size": hidden_size, "batch_size": batch_size, "max_epochs": max_epochs}
        counts.update({"eval_every": eval_every, "patience": patience, "max_updates": 1 if max_updates is None else max_updates})
        for name, value in counts.items():
            if int(value) < 1:
                raise ValueError(f"dynamics_kwargs['{name}'] must be >= 1, got {value}.")
        if not 0.0 < holdout_fraction < 1.0:
            raise ValueError(f"dynamics_kwargs['holdout_fraction'] must be in (0, 1), got {holdout_fraction}.")
        if stop_metric not in STOP_METRICS:
            raise ValueError(f"Unknown dynamics_kwargs['stop_metric']={stop_metric!r}: use one of {STOP_METRICS}.")
        if sample_noise not in SAMPLE_NOISES:
            raise ValueError(f"Unknown dynamics_kwargs['sample_noise']={sample_noise!r}: use one of {SAMPLE_NOISES}.")
        if weight_decay < 0:
            raise ValueError(f"dynamics_kwargs['weight_decay'] must be >= 0, got {weight_decay}.")
        if not 0.0 <= nll_beta <= 1.0:
            raise ValueError(f"dynamics_kwargs['nll_beta'] must be in [0, 1], got {nll_beta}.")
        if not min_logvar < max_logvar:
            raise ValueError(
                f"dynamics_kwargs['min_logvar'] must be below dynamics_kwargs['max_logvar'], got {min_logvar} and {max_logvar}."
            )
        self.state_dim, self.action_dim, self.n_members = state_dim, action_dim, n_members
        self.batch_size, self.max_epochs, self.max_updates = batch_size, max_epochs, max_updates
        self.holdout_fraction, self.eval_every, self.patience = holdout_fraction, eval_every, patience
        self.stop_metric, self.weight_decay = stop_metric, weight_decay
        self.normalize_targets, self.sample_noise = normalize_targets, sample_noise
        self.nll_beta, self.max_logvar, self.min_logvar = nll_beta, max_logvar, min_logvar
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
        self.register_buffer("target_mean", th.zeros(state_dim))
        self.register_buffer("target_std", th.ones(state_dim))
        self.register_buffer("state_low", th.full((state_dim,), -th.inf))
        self.register_buffer("state_high", th.full((state_dim,), th.inf))
        self.register_buffer("n_fits", th.zeros((), dtype=th.long))
        # Whether n_fits > 0, kept on the host: it is asked at every update, and reading the buffer would stall a GPU.
        self._trained: bool | None = False
        self.register_load_state_dict_pre_hook(_fill_missing_state)
        self.register_load_state_dict_post_hook(_forget_trained)
        self.optimizer = th.optim.Adam(self.parameters(), lr=learning_rate, fused=True)

    def legacy_state(self) -> dict[str, th.Tensor]:
        """The entries that a state saved before target scaling lacks: the identity scaling that model ran with."""
        return {"target_mean": th.zeros_like(self.target_mean), "target_std": th.ones_like(self.target_std)}

    @property
    def is_trained(self) -> bool:
        """Whether at least one training round ran: GCMR's components wait for it."""
        if self._trained is None:
            self._trained = bool(self.n_fits > 0)
        return self._trained

    def forward(self, state: th.Tensor, action: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Mean and bounded log-variance of the (scaled) ``s' - s`` for member-major inputs ``[B, batch, dim]``."""
        x = (th.cat([state, action], dim=-1) - self.input_mean) / self.input_std
        for layer in self.layers[:-1]:
            x = F.silu(layer(x))
        mean, raw_logvar = self.layers[-1](x).chunk(2, dim=-1)
        logvar = self.max_logvar - F.softplus(self.max_logvar - raw_logvar)
        logvar = self.min_logvar + F.softplus(logvar - self.min_logvar)
        return mean, logvar

    def sample_delta(self, state: th.Tensor, action: th.Tensor, generator: th.Generator) -> th.Tensor:
        """A sample of ``s' - s`` for each row of ``[batch, dim]`` inputs, from one member drawn per row.

        Rows are dealt to members by a random permutation (a uniform member per row, in equal shares), so
        the batch runs as one member-major matmul. The sample (``sample_noise``) is reparameterised: gradients
        flow from the prediction into ``state`` and ``action`` (the penalty and the planning loss need that).
        """
        n, b = state.shape[0], self.n_members
        per_member = -(-n // b)
        order = th.randperm(n, generator=generator).to(state.device)
        padded = th.cat([order, order[: per_member * b - n]])
        mean, logvar = self(state[padded].reshape(b, per_member, -1), action[padded].reshape(b, per_member, -1))
        draw = th.randn if self.sample_noise == "gaussian" else th.rand
        noise = draw(mean.shape, generator=generator).to(mean.device)
        delta = (mean + noise * (0.5 * logvar).exp()).reshape(b * per_member, -1)[:n]
        return self.target_mean + self.target_std * delta[th.argsort(order)]

    def mean_delta(self, state: th.Tensor, action: th.Tensor) -> th.Tensor:
        """Every member's mean ``s' - s`` in state units, ``[n_members, batch, dim]`` for ``[batch, dim]`` inputs."""
        mean, _ = self(state.expand(self.n_members, *state.shape), action.expand(self.n_members, *action.shape))
        return self.target_mean + self.target_std * mean

    def predict(self, state: th.Tensor, action: th.Tensor, generator: th.Generator) -> th.Tensor:
        """A sampled next state, clipped to the range seen in training widened by half its width."""
        return th.max(th.min(state + self.sample_delta(state, action, generator), self.state_high), self.state_low)

    def loss(self, state: th.Tensor, action: th.Tensor, target: th.Tensor) -> th.Tensor:
        """Training loss on member-major ``[B, batch, dim]`` rows of scaled targets: the (beta-)NLL summed over
        members, plus the weight decay."""
        mean, logvar = self(state, action)
        nll = ((mean - target) ** 2) * (-logvar).exp() + logvar
        if self.nll_beta > 0:
            nll = nll * (self.nll_beta * logvar.detach()).exp()
        loss = nll.mean(dim=(1, 2)).sum()
        if self.weight_decay > 0:
            loss = loss + 0.5 * self.weight_decay * sum(layer.weight.pow(2).sum() for layer in self.layers)
        return loss

    def _scale_targets(self, target: th.Tensor) -> th.Tensor:
        return (target - self.target_mean) / self.target_std

    def _member_errors(self, state: th.Tensor, action: th.Tensor, target: th.Tensor) -> dict[str, th.Tensor]:
        """Per-member sums over rows and outputs of each held-out statistic, for scaled targets ``[rows, dim]``."""
        sums: dict[str, th.Tensor] = {}
        with th.no_grad():
            for start in range(0, state.shape[0], EVAL_CHUNK):
                s, a, y = (x[start : start + EVAL_CHUNK] for x in (state, action, target))
                mean, logvar = self(s.expand(self.n_members, *s.shape), a.expand(self.n_members, *a.shape))
                squared = (mean - y) ** 2
                weighted = squared * (-logvar).exp()
                at_bound = (logvar > self.max_logvar - AT_BOUND_MARGIN) | (logvar < self.min_logvar + AT_BOUND_MARGIN)
                chunk = {"mse": squared, "weighted_mse": weighted, "nll": weighted + logvar, "at_bound": at_bound.float()}
                for key, value in chunk.items():
                    sums[key] = sums.get(key, 0.0) + value.sum(dim=(1, 2))
        return {key: value / (state.shape[0] * self.state_dim) for key, value in sums.items()}

    def health(self, state: th.Tensor, action: th.Tensor, target: th.Tensor) -> DynamicsHealth:
        """The model's fit of ``(state, action) -> target`` rows (raw state changes), averaged over members."""
        errors = self._member_errors(state, action, self._scale_targets(target))
        with th.no_grad():
            norm = th.sqrt(sum(layer.weight.pow(2).sum() for layer in self.layers))
        return DynamicsHealth(
            mse=float(errors["mse"].mean()),
            nll=float(errors["nll"].mean()),
            calibration=float(errors["weighted_mse"].mean()),
            logvar_at_bound=float(errors["at_bound"].mean()),
            weight_norm=float(norm),
        )

    def _fit_scalers(self, state: th.Tensor, action: th.Tensor, target: th.Tensor) -> None:
        """Input scaler and state range from every row; the target scaler from the training rows ``target``."""
        inputs = th.cat([state, action], dim=-1)
        self.input_mean.copy_(inputs.mean(0))
        self.input_std.copy_(inputs.std(0).nan_to_num(1.0).clamp_min(1e-6))
        if self.normalize_targets:
            self.target_mean.copy_(target.mean(0))
            self.target_std.copy_(target.std(0).nan_to_num(1.0).clamp_min(1e-6))
        low, high = state.min(0).values, state.max(0).values
        self.state_low.copy_(low - 0.5 * (high - low))
        self.state_high.copy_(high + 0.5 * (high - low))

    def fit(
        self, state: th.Tensor, action: th.Tensor, target: th.Tensor, generator: th.Generator, holdout: th.Tensor | None = None
    ) -> DynamicsFit:
        """One training round (warm-started) on ``(state, action) -> target`` rows, with early stopping.

        ``holdout`` marks the rows held out: pass the same rows every round (e.g. by buffer slot, with
        :func:`holdout_slots`) so that the early stop and the health statistics judge rows never trained on;
        ``None`` holds out a fresh random share. The input scaler is refit on all the round's rows (the
        reference's, on the whole buffer), the target scaler on the training rows. Each member walks the
        training rows in its own random order (the reference feeds all members the same minibatches, so they
        differ only by initialisation). Every ``eval_every`` epochs each member's held-out ``stop_metric`` is
        checked; the round stops after ``patience`` checks in which no member improved, once the MSE is below
        ``MIN_RELATIVE_MSE`` of the targets' variance (never before the first epoch), or after ``max_epochs``
        epochs or ``max_updates`` Adam steps.
        """
        n = state.shape[0]
        if holdout is None:
            order = th.randperm(n, generator=generator).to(state.device)
            holdout = th.zeros(n, dtype=th.bool, device=state.device)
            holdout[order[: max(1, int(round(n * self.holdout_fraction)))]] = True
        train, held = (~holdout).nonzero().squeeze(1), holdout.nonzero().squeeze(1)
        if train.numel() < 1 or held.numel() < 1:
            raise ValueError(
                f"The dynamics model needs at least one training and one held-out transition, got {train.numel()} and "
                f"{held.numel()} of {n}."
            )
        self._fit_scalers(state, action, target[train])
        scaled = self._scale_targets(target)
        held_state, held_action, held_target = state[held], action[held], scaled[held]
        n_train = train.shape[0]
        target_variance = float(scaled[held].var(0).mean().nan_to_num(1.0).clamp_min(1e-12))
        params = list(self.parameters())
        best_params = [p.detach().clone() for p in params]
        best = th.full((self.n_members,), float("inf"), device=state.device)
        stale, epoch, updates, last_nll = 0, 0, 0, float("nan")
        budget = float("inf") if self.max_updates is None else self.max_updates
        for epoch in range(self.max_epochs + 1):
            if epoch % self.eval_every == 0 or updates >= budget:
                errors = self._member_errors(held_state, held_action, held_target)
                metric = errors[self.stop_metric]
                improved = metric < best
                stale = 0 if bool(improved.any()) else stale + 1
                best = th.where(improved, metric, best)
                if self.stop_metric == "nll":
                    self._keep_best_members(params, best_params, improved)
                converged = epoch > 0 and float(errors["mse"].mean()) < MIN_RELATIVE_MSE * target_variance
                if stale >= self.patience or converged or epoch == self.max_epochs or updates >= budget:
                    break
            member_orders = train[th.argsort(th.rand((self.n_members, n_train), generator=generator), dim=1).to(state.device)]
            total, seen = 0.0, 0
            for start in range(0, n_train, self.batch_size):
                if updates >= budget:
                    break
                rows = member_orders[:, start : start + self.batch_size]
                loss = self.loss(state[rows], action[rows], scaled[rows])
                if not th.isfinite(loss):
                    raise FloatingPointError(
                        f"The dynamics model's training loss is {float(loss)} (epoch {epoch}); the weights keep the "
                        "previous step. Check the observations for extreme values."
                    )
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                updates += 1
                total += float(loss.detach()) * rows.shape[1]
                seen += rows.shape[1]
            last_nll = total / max(seen, 1) / self.n_members
        if self.stop_metric == "nll":
            with th.no_grad():
                for param, kept in zip(params, best_params):
                    param.copy_(kept)
        self.n_fits += 1
        self._trained = True
        health = self.health(held_state, held_action, target[held])
        return DynamicsFit(nll=last_nll, health=health, epochs=epoch, updates=updates, n_samples=n_train, n_holdout=held.numel())

    def _keep_best_members(self, params: list[th.Tensor], best_params: list[th.Tensor], improved: th.Tensor) -> None:
        """Copy the members that just improved into the kept weights (every parameter is member-major)."""
        with th.no_grad():
            for param, kept in zip(params, best_params):
                kept[improved] = param[improved]
