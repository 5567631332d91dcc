"""PETS-style probabilistic ensemble of Gaussian MLPs that predicts state deltas.

Every member ``e`` maps a z-scored ``(obs, action)`` (``O + A``) to the mean and log-variance of the
z-scored state delta ``next_obs - obs`` (``T = O``; or of other targets of size ``T``, see
:class:`~sb3_cdcem.common.models.structure.StructuredDynamics`). Members are computed together with
batched matrix products (weights ``E x in x out``), so there is no Python loop over members.

Units: training (:meth:`ProbabilisticEnsemble.loss`, :meth:`ProbabilisticEnsemble.loss_normalized`,
validation MSE) and :meth:`ProbabilisticEnsemble.forward_normalized` work on z-scored data;
:meth:`ProbabilisticEnsemble.forward` and :meth:`ProbabilisticEnsemble.step` use original units.
The log-variance bounds ``min_logvar`` / ``max_logvar`` apply in the z-scored units.
:meth:`ProbabilisticEnsemble.fit` uses the package's one mini-batch loop
(:mod:`~sb3_cdcem.common.models.training`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch as th
from torch import nn

from sb3_cdcem.common.models.training import (
    BestWeights,
    bootstrap_rows,
    holdout_split,
    member_batches,
    rand_device,
    train_minibatches,
)
from sb3_cdcem.common.type_aliases import PROPAGATIONS
from sb3_cdcem.common.validation import check_int


class Normalizer(nn.Module):
    """Z-scores data with the mean and standard deviation of a data set (kept as buffers).

    :param size: feature dimension ``D``
    :param eps: standard deviations below ``eps`` are replaced by 1 (constant features)
    :param device: PyTorch device
    """

    mean: th.Tensor
    std: th.Tensor

    def __init__(self, size: int, eps: float = 1e-6, device: th.device | str = "cpu") -> None:
        super().__init__()
        self.eps = eps
        self.register_buffer("mean", th.zeros(size, device=device))
        self.register_buffer("std", th.ones(size, device=device))

    def update(self, data: th.Tensor) -> None:
        """Set the statistics from a data set.

        :param data: ``N x D`` data (``N >= 1``)
        """
        if data.ndim != 2 or data.shape[1] != self.mean.shape[0] or data.shape[0] == 0:
            raise ValueError(f"Normalizer.update needs N x {self.mean.shape[0]} data with N >= 1, got {data.shape}.")
        data = data.detach().to(self.mean)
        std = data.std(dim=0, unbiased=False)
        self.mean.copy_(data.mean(dim=0))
        self.std.copy_(th.where(std < self.eps, th.ones_like(std), std))

    def normalize(self, x: th.Tensor) -> th.Tensor:
        """:param x: ``... x D`` data :return: ``(x - mean) / std``, ``... x D``"""
        return (x - self.mean) / self.std

    def denormalize(self, x: th.Tensor) -> th.Tensor:
        """:param x: ``... x D`` z-scores :return: ``x * std + mean``, ``... x D``"""
        return x * self.std + self.mean


class EnsembleLinear(nn.Module):
    """``E`` independent affine layers applied by one batched matrix product.

    :param ensemble_size: number of members ``E``
    :param in_features: input size ``I``
    :param out_features: output size ``U``
    :param device: PyTorch device
    """

    def __init__(
        self, ensemble_size: int, in_features: int, out_features: int, device: th.device | str = "cpu"
    ) -> None:
        super().__init__()
        self.ensemble_size, self.in_features, self.out_features = ensemble_size, in_features, out_features
        self.weight = nn.Parameter(th.empty(ensemble_size, in_features, out_features, device=device))
        self.bias = nn.Parameter(th.zeros(ensemble_size, 1, out_features, device=device))
        # Truncated normal with std 1 / (2 sqrt(I)), as PETS initialises its layers.
        nn.init.trunc_normal_(self.weight, std=1.0 / (2.0 * math.sqrt(in_features)))

    def forward(self, x: th.Tensor, members: th.Tensor | None = None) -> th.Tensor:
        """Apply member ``k``'s layer to ``x[k]``.

        :param x: inputs ``K x B x I``
        :param members: ``K`` member indices (LongTensor); ``None`` means all ``E`` members (``K = E``)
        :return: outputs ``K x B x U``
        """
        if members is None:
            return th.baddbmm(self.bias, x, self.weight)
        return th.baddbmm(self.bias[members], x, self.weight[members])

    def extra_repr(self) -> str:
        return f"ensemble_size={self.ensemble_size}, in_features={self.in_features}, out_features={self.out_features}"


class FoldedWeights(NamedTuple):
    """An ensemble's weights with its normalisers folded in (:meth:`ProbabilisticEnsemble.fold_weights`).

    Shapes for ``K`` members, observation ``O``, action ``A``, first hidden width ``U``: ``w_obs``
    ``K x O x U``, ``w_act`` ``K x A x U``, ``b_in`` ``K x 1 x U``; ``layers`` the later ``(weight, bias)``
    pairs (``K x U_i x U_{i+1}``, ``K x 1 x U_{i+1}``), the last one giving ``[target mean, raw log-variance -
    max_logvar]`` (``2T`` columns, ``T`` the target size, ``O`` for deltas); the soft-bounded variance is
    ``var0 + var1 * sigmoid(that)`` (``var0``, ``var1``: ``T``).
    """

    w_obs: th.Tensor
    w_act: th.Tensor
    b_in: th.Tensor
    layers: list[tuple[th.Tensor, th.Tensor]]
    var0: th.Tensor
    var1: th.Tensor


class ProbabilisticEnsemble(nn.Module):
    """Ensemble of Gaussian MLPs over state deltas (PETS, Chua et al. 2018).

    :param obs_dim: observation size ``O`` (the input features, with a :class:`StructuredDynamics`)
    :param action_dim: action size ``A``
    :param target_dim: size ``T`` of the predicted targets; ``None``: ``O``, the state delta ``next_obs - obs``.
        Other targets are fitted with ``fit(..., targets=...)`` and sampled with ``step(..., residual=False)``
    :param ensemble_size: number of members ``E``
    :param n_elites: members with the best validation MSE used for prediction (``elite_idx``)
    :param hidden_sizes: hidden layer sizes
    :param activation: activation module class
    :param min_logvar: initial lower bound of the (z-scored) log-variance
    :param max_logvar: initial upper bound of the (z-scored) log-variance
    :param learn_logvar_bounds: learn the bounds (they get the 0.01 penalty of the loss)
    :param device: PyTorch device
    """

    elite_idx: th.Tensor
    member_val_mse: th.Tensor

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        ensemble_size: int = 7,
        n_elites: int = 5,
        hidden_sizes: tuple[int, ...] = (64, 64, 64),
        activation: type[nn.Module] = nn.ReLU,
        min_logvar: float = -10.0,
        max_logvar: float = 0.5,
        learn_logvar_bounds: bool = True,
        device: th.device | str = "cpu",
        target_dim: int | None = None,
    ) -> None:
        super().__init__()
        t_dim = obs_dim if target_dim is None else int(target_dim)
        if obs_dim < 1 or action_dim < 1 or t_dim < 1:
            raise ValueError(f"obs_dim, action_dim and target_dim must be >= 1, got {obs_dim}, {action_dim}, {t_dim}.")
        if not 1 <= n_elites <= ensemble_size:
            raise ValueError(
                f"Need 1 <= n_elites <= ensemble_size, got n_elites={n_elites}, ensemble_size={ensemble_size}."
            )
        if min_logvar >= max_logvar:
            raise ValueError(f"min_logvar must be below max_logvar, got {min_logvar} >= {max_logvar}.")
        self.obs_dim, self.action_dim, self.target_dim = obs_dim, action_dim, t_dim
        self.ensemble_size, self.n_elites = ensemble_size, n_elites
        sizes = [obs_dim + action_dim, *hidden_sizes]
        self.hidden = nn.ModuleList(
            [EnsembleLinear(ensemble_size, i, o, device=device) for i, o in zip(sizes[:-1], sizes[1:])]
        )
        self.activation = activation()
        self.output = EnsembleLinear(ensemble_size, sizes[-1], 2 * t_dim, device=device)
        bounds_min = th.full((t_dim,), float(min_logvar), device=device)
        bounds_max = th.full((t_dim,), float(max_logvar), device=device)
        if learn_logvar_bounds:
            self.min_logvar = nn.Parameter(bounds_min)
            self.max_logvar = nn.Parameter(bounds_max)
        else:
            self.register_buffer("min_logvar", bounds_min)
            self.register_buffer("max_logvar", bounds_max)
        self.input_normalizer = Normalizer(obs_dim + action_dim, device=device)
        self.target_normalizer = Normalizer(t_dim, device=device)
        self.register_buffer("elite_idx", th.arange(n_elites, device=device))
        self.register_buffer("member_val_mse", th.full((ensemble_size,), float("inf"), device=device))

    @property
    def device(self) -> th.device:
        """:return: the device of the parameters"""
        return self.output.weight.device

    # ------------------------------------------------------------------ core network
    def forward_normalized(
        self, x: th.Tensor, members: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor]:
        """Run members on z-scored inputs (the network itself, without the normalisers).

        Inputs are z-scored with ``input_normalizer`` (``input_normalizer.normalize(cat([obs, action], -1))``);
        ``target_normalizer.denormalize(mean)`` gives the mean in original units. The log-variance is
        soft-bounded into ``[min_logvar, max_logvar]``.

        :param x: z-scored inputs ``K x B x (O + A)``
        :param members: ``K`` member indices (LongTensor), or ``None`` for all (``K = E``)
        :return: z-scored target (delta) mean and bounded log-variance, each ``K x B x T``
        """
        for layer in self.hidden:
            x = self.activation(layer(x, members))
        out = self.output(x, members)
        mean, raw_logvar = out[..., : self.target_dim], out[..., self.target_dim :]
        # Soft bounds by softplus (PETS): smooth, differentiable, inside [min_logvar, max_logvar].
        logvar = self.max_logvar - nn.functional.softplus(self.max_logvar - raw_logvar)
        logvar = self.min_logvar + nn.functional.softplus(logvar - self.min_logvar)
        return mean, logvar

    def fold_weights(self) -> FoldedWeights:
        """The elites' weights with the normalisers folded in, for :meth:`step`'s fast paths.

        A rollout computes this once and passes it to every step (``step(..., folded=...)``), instead of
        each step folding (and slicing) the weights again. Differentiable in the parameters.

        :return: the folded weights of the elites (of every member when all are elites)
        """
        members = None if self.n_elites == self.ensemble_size else self.elite_idx
        o, t = self.obs_dim, self.target_dim
        layers: list[tuple[th.Tensor, th.Tensor]] = []
        for i, layer in enumerate([*self.hidden, self.output]):
            assert isinstance(layer, EnsembleLinear)
            w = layer.weight if members is None else layer.weight[members]  # K x I x U
            b = layer.bias if members is None else layer.bias[members]  # K x 1 x U
            if i == len(self.hidden):  # output: the target scale into the mean columns, max_logvar into the rest
                sd, mu = self.target_normalizer.std, self.target_normalizer.mean
                w = th.cat([w[..., :t] * sd, w[..., t:]], dim=-1)
                b = th.cat([b[..., :t] * sd + mu, b[..., t:] - self.max_logvar], dim=-1)
            layers.append((w, b))
        # First layer: fold the input z-score in, and take obs and action apart (no concatenation).
        w, b = layers[0]
        w = w * (1.0 / self.input_normalizer.std)[:, None]
        b = b - th.matmul(self.input_normalizer.mean, w).unsqueeze(1)
        # The soft-bounded log-variance lv = mn + softplus(mx - softplus(mx - raw) - mn) gives, since
        # exp(softplus(y)) = 1 + exp(y), var = sd^2 (exp(mn) + exp(mx) sigmoid(raw - mx)): with mx taken
        # into the output bias (above), the std is sqrt(v0 + v1 * sigmoid(raw')), three passes over the particles
        # (sigmoid saturates to 0 or 1, so no clamp is needed, and its gradient stays finite).
        sd2 = self.target_normalizer.std**2
        return FoldedWeights(
            w_obs=w[:, :o].contiguous(), w_act=w[:, o:].contiguous(), b_in=b, layers=layers[1:],
            var0=th.exp(self.min_logvar) * sd2, var1=th.exp(self.max_logvar) * sd2,
        )

    def _forward_folded(
        self, obs: th.Tensor, action: th.Tensor, folded: FoldedWeights
    ) -> tuple[th.Tensor, th.Tensor]:
        """Members' delta mean and std in original units, from weights with the normalisers folded in.

        The same function as ``_to_original(*forward_normalized(normalize([obs, action])))``, computed with
        fewer passes over the particles (the planner's hot path): the input z-score is folded into the
        first layer, which takes ``obs`` and ``action`` apart (no concatenation), and the target scale
        into the output layer, whose mean and log-variance columns are one matrix product.

        :param obs: observations ``K x B x O``
        :param action: actions ``K x B x A``
        :param folded: :meth:`fold_weights` of the same parameters
        :return: target mean and std, each ``K x B x T`` (views into one ``K x B x 2T`` result)
        """
        o = self.target_dim
        no_grad = not th.is_grad_enabled()
        in_place = no_grad and isinstance(self.activation, nn.ReLU)
        x = th.baddbmm(folded.b_in, obs, folded.w_obs)
        x = x.baddbmm_(action, folded.w_act) if no_grad else th.baddbmm(x, action, folded.w_act)
        for w, b in folded.layers:
            x = x.relu_() if in_place else self.activation(x)
            x = th.baddbmm(b, x, w)
        mean = x[..., :o]
        var = th.addcmul(folded.var0, folded.var1, th.sigmoid(x[..., o:]))
        return mean, (var.sqrt_() if no_grad else var.sqrt())

    def _inputs(self, obs: th.Tensor, action: th.Tensor) -> th.Tensor:
        """Z-score ``[obs, action]`` with ``input_normalizer``.

        :param obs: observations ``... x O``
        :param action: actions ``... x A``
        :return: z-scored ``[obs, action]``, ``... x (O + A)``
        """
        return self.input_normalizer.normalize(th.cat([obs, action], dim=-1))

    def _to_original(self, mean: th.Tensor, logvar: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Map z-scored target mean and log-variance to original units.

        :param mean: z-scored mean ``... x T``
        :param logvar: z-scored log-variance ``... x T``
        :return: mean and log-variance in original units, each ``... x T``
        """
        return self.target_normalizer.denormalize(mean), logvar + 2.0 * th.log(self.target_normalizer.std)

    def forward(self, obs: th.Tensor, action: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Predict the delta distribution of every member.

        :param obs: observations ``E x B x O`` (or ``B x O``, shared by all members)
        :param action: actions ``E x B x A`` (or ``B x A``)
        :return: delta (target) mean and log-variance in original units, each ``E x B x T``
        """
        x = self._inputs(obs, action)
        if x.ndim == 2:
            x = x.unsqueeze(0).expand(self.ensemble_size, -1, -1)
        if x.ndim != 3 or x.shape[0] != self.ensemble_size:
            raise ValueError(
                f"forward needs E x B x (O + A) inputs with E={self.ensemble_size} (or B x ...), got {tuple(x.shape)}."
            )
        return self._to_original(*self.forward_normalized(x))

    # ------------------------------------------------------------------ training
    def loss_normalized(self, x: th.Tensor, target: th.Tensor) -> th.Tensor:
        """PETS training loss on z-scored data: Gaussian NLL plus the log-variance bound penalty.

        ``sum_e mean_{b,t}((mu - y)^2 exp(-logvar) + logvar) + 0.01 (sum max_logvar - sum min_logvar)``; member
        ``e`` is trained on row ``e`` of the batch (its own bootstrap sample in :meth:`fit`). Inputs are z-scored
        with ``input_normalizer``, targets with ``target_normalizer`` (see :meth:`forward_normalized`).

        :param x: z-scored inputs ``E x B x (O + A)``
        :param target: z-scored targets (deltas) ``E x B x T``
        :return: scalar loss (NLL averaged over batch and dims, summed over members)
        """
        mean, logvar = self.forward_normalized(x)
        nll = ((mean - target) ** 2 * th.exp(-logvar) + logvar).mean(dim=(1, 2)).sum()
        return nll + 0.01 * (self.max_logvar.sum() - self.min_logvar.sum())

    def loss(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        """PETS training loss (:meth:`loss_normalized`) of transitions in original units.

        Computed on z-scored deltas ``y`` with the current normaliser statistics; for a delta model (``T = O``).

        :param obs: observations ``E x B x O``
        :param action: actions ``E x B x A``
        :param next_obs: next observations ``E x B x O``
        :return: scalar loss
        """
        if self.target_dim != self.obs_dim:
            raise ValueError(
                f"loss needs a delta model (target_dim == obs_dim), this one predicts {self.target_dim} targets: "
                "z-score the inputs and targets and call loss_normalized."
            )
        target = self.target_normalizer.normalize(next_obs - obs)
        return self.loss_normalized(self._inputs(obs, action), target)

    def fit(
        self,
        obs: np.ndarray | th.Tensor,
        action: np.ndarray | th.Tensor,
        next_obs: np.ndarray | th.Tensor | None,
        epochs: int,
        batch_size: int,
        optimizer: th.optim.Optimizer,
        holdout_ratio: float = 0.1,
        generator: th.Generator | None = None,
        max_epochs_since_update: int | None = None,
        improvement_threshold: float = 0.01,
        targets: np.ndarray | th.Tensor | None = None,
    ) -> dict[str, float]:
        """Fit the ensemble on a data set of transitions and choose the elites.

        Holds out ``holdout_ratio`` of the data, sets the normaliser statistics from the rest,
        gives each member its own bootstrap resample, and trains on mini-batches (``E x b`` rows, all
        members per step) with :func:`~sb3_cdcem.common.models.training.train_minibatches`. After each
        epoch the z-scored validation MSE of each member is measured; a member's weights are kept from
        its best epoch (better by more than ``improvement_threshold``, relative, than its best so far,
        starting from the weights before this call; :class:`~sb3_cdcem.common.models.training.BestWeights`),
        and training stops early after ``max_epochs_since_update`` epochs without any member improving. The
        ``n_elites`` members with the lowest validation MSE become ``elite_idx``; all members' MSEs
        are stored in ``member_val_mse`` (``E``). The log-variance bounds are shared by the members and
        stay as trained (they are not reset to the best epoch).

        :param obs: observations ``N x O``
        :param action: actions ``N x A``
        :param next_obs: next observations ``N x O`` (the targets are ``next_obs - obs``); ``None`` with ``targets``
        :param epochs: maximum number of passes over the training data
        :param batch_size: mini-batch size (per member)
        :param optimizer: optimizer over this module's parameters
        :param holdout_ratio: fraction of the data held out for validation (0: validate on the training data)
        :param generator: random generator for the split, bootstrap and shuffling
        :param max_epochs_since_update: early-stopping patience in epochs (``None``: train all ``epochs``)
        :param improvement_threshold: relative decrease of a member's validation MSE that counts as better
        :param targets: the targets ``N x T`` instead of ``next_obs - obs`` (an ensemble with its own ``target_dim``)
        :return: ``train_loss`` (mean loss of the last epoch), ``val_mse`` (mean z-scored validation MSE of
            the elites) and ``epochs`` (epochs run)
        """
        device, dtype = self.device, self.output.weight.dtype
        obs_t, act_t = (th.as_tensor(v, dtype=dtype, device=device) for v in (obs, action))
        n = obs_t.shape[0]
        if targets is None:
            if next_obs is None:
                raise ValueError("fit needs next_obs (the targets are next_obs - obs) or targets.")
            if self.target_dim != self.obs_dim:
                raise ValueError(
                    f"This ensemble predicts targets of size {self.target_dim}, not state deltas of size "
                    f"{self.obs_dim}: pass them as fit(obs, action, None, ..., targets=...)."
                )
            next_t = th.as_tensor(next_obs, dtype=dtype, device=device)
            if next_t.shape != (n, self.obs_dim) or obs_t.shape != next_t.shape:
                raise ValueError(
                    f"fit needs obs and next_obs N x {self.obs_dim}, got {tuple(obs_t.shape)}, {tuple(next_t.shape)}."
                )
            targets_t = next_t - obs_t
        else:
            targets_t = th.as_tensor(targets, dtype=dtype, device=device)
        shapes = (tuple(obs_t.shape), tuple(act_t.shape), tuple(targets_t.shape))
        if shapes != ((n, self.obs_dim), (n, self.action_dim), (n, self.target_dim)):
            raise ValueError(
                f"fit needs obs N x {self.obs_dim}, action N x {self.action_dim}, targets N x {self.target_dim}; got "
                f"{tuple(obs_t.shape)}, {tuple(act_t.shape)}, {tuple(targets_t.shape)}."
            )
        check_int("epochs", epochs, minimum=1)
        check_int("batch_size", batch_size, minimum=1)
        train_idx, val_idx = holdout_split(n, holdout_ratio, generator, device, what="transitions")
        inputs = th.cat([obs_t, act_t], dim=-1)
        self.input_normalizer.update(inputs[train_idx])
        self.target_normalizer.update(targets_t[train_idx])
        with th.no_grad():
            x_all, y_all = self.input_normalizer.normalize(inputs), self.target_normalizer.normalize(targets_t)
        x_train, y_train = x_all[train_idx], y_all[train_idx]  # n x (O + A), n x T
        x_val, y_val = x_all[val_idx], y_all[val_idx]  # V x (O + A), V x T (the training rows without hold-out)
        bootstrap = bootstrap_rows(x_train.shape[0], self.ensemble_size, generator, device)  # E x n

        # The members' own weights (E x ...) are kept per member from its best epoch; the shared
        # log-variance bounds are not (they stay as trained).
        best = BestWeights(
            [p for p in self.parameters() if p.ndim == 3 and p.shape[0] == self.ensemble_size],
            lambda: self._member_mse(x_val, y_val),
            improvement_threshold,
            max_epochs_since_update,
        )
        self.train()
        result = train_minibatches(
            lambda rows: self.loss_normalized(x_train[rows], y_train[rows]),  # rows: E x b
            lambda: member_batches(bootstrap, batch_size, generator),
            optimizer,
            epochs,
            after_epoch=best,
        )
        best.restore()
        with th.no_grad():
            self.member_val_mse.copy_(best.best_score)
            self.elite_idx.copy_(th.sort(th.argsort(best.best_score)[: self.n_elites]).values)
        self.eval()
        return {
            "train_loss": result.train_loss,
            "val_mse": float(best.best_score[self.elite_idx].mean()),
            "epochs": float(result.epochs),
        }

    def _member_mse(self, x: th.Tensor, target: th.Tensor, chunk: int = 65536) -> th.Tensor:
        """Z-scored MSE of every member's mean on a shared data set (in chunks of rows).

        :param x: z-scored inputs ``N x (O + A)``
        :param target: z-scored targets (deltas) ``N x T``
        :param chunk: rows evaluated at once
        :return: per-member MSE ``E``
        """
        sq = th.zeros(self.ensemble_size, device=x.device)
        for start in range(0, x.shape[0], chunk):
            xb = x[start : start + chunk].unsqueeze(0).expand(self.ensemble_size, -1, -1)
            mean, _ = self.forward_normalized(xb)
            sq = sq + ((mean - target[start : start + chunk]) ** 2).sum(dim=(1, 2))
        return sq / (x.shape[0] * self.target_dim)

    # ------------------------------------------------------------------ propagation
    def _forward_grouped(
        self, x: th.Tensor, group: th.Tensor, members: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor]:
        """Run row ``m`` of ``x`` through member ``members[group[m]]`` with one batched pass.

        Rows are sorted by group and scattered into a zero-padded ``G x C x D`` block (``C`` the
        largest group), run together, and gathered back in the original order.

        :param x: z-scored inputs ``M x D``
        :param group: group of each row, ``M`` (LongTensor, values in ``[0, G)``)
        :param members: member index of each group, ``G`` (None: group ``g`` is member ``g``, ``G = E``)
        :return: z-scored target (delta) mean and log-variance, each ``M x T``
        """
        n_groups, m = (self.ensemble_size if members is None else members.shape[0]), x.shape[0]
        counts = th.bincount(group, minlength=n_groups)
        order = th.argsort(group, stable=True)
        sorted_group = group[order]
        rank = th.arange(m, device=x.device) - (th.cumsum(counts, 0) - counts)[sorted_group]
        padded = x.new_zeros(n_groups, int(counts.max()), x.shape[1]).index_put((sorted_group, rank), x[order])
        mean, logvar = self.forward_normalized(padded, members)
        inverse = th.empty_like(order)
        inverse[order] = th.arange(m, device=x.device)
        return mean[sorted_group, rank][inverse], logvar[sorted_group, rank][inverse]

    def step(
        self,
        obs: th.Tensor,
        action: th.Tensor,
        propagation: str = "ts1",
        member_idx: th.Tensor | None = None,
        generator: th.Generator | None = None,
        deterministic: bool = False,
        noise: th.Tensor | None = None,
        folded: FoldedWeights | None = None,
        residual: bool = True,
    ) -> th.Tensor:
        """Propagate ``M`` particles one step with the elite members (differentiable in obs and action).

        - ``"tsinf"``: particle ``m`` always uses elite ``member_idx[m]`` (an index into ``elite_idx``,
          in ``[0, n_elites)``). With ``member_idx=None`` the particles must be laid out member-major in
          equal contiguous blocks (``M`` divisible by ``n_elites``: particle ``m`` uses elite
          ``m // (M / n_elites)``), the fastest layout (a reshape, no gather).
        - ``"ts1"``: each particle gets a random elite at every call. When ``M`` is divisible by
          ``n_elites``, a random permutation deals the particles into equal groups; otherwise each
          particle draws an elite uniformly.
        - ``"expectation"``: the mean over elites of the predicted means, with the mean of their variances.

        The next state is ``obs + mean + std * eps`` (``eps ~ N(0, I)``), or ``obs + mean`` when deterministic;
        with ``residual=False`` the sampled target ``mean + std * eps`` itself (``M x T``).

        :param obs: observations ``M x O``
        :param action: actions ``M x A``
        :param propagation: ``"ts1"``, ``"tsinf"`` or ``"expectation"``
        :param member_idx: for ``"tsinf"``, the elite of each particle, LongTensor ``M`` (optional)
        :param generator: random generator (on the module's device, or CPU) for members and noise
        :param deterministic: return the mean prediction without noise
        :param noise: standard normal noise to use instead of drawing it (common random numbers): ``M x O``, or
            ``P x 1 x O`` shared by the ``M / P`` consecutive particles of each block (the rollout's layout)
        :param folded: :meth:`fold_weights` of the current parameters, computed once per rollout (default:
            folded here)
        :param residual: add the prediction to ``obs`` (a delta model, ``T = O``); else return the sampled target
        :return: next observations ``M x O`` (sampled targets ``M x T`` with ``residual=False``)
        """
        if residual and self.target_dim != self.obs_dim:
            raise ValueError(
                f"This ensemble predicts targets of size {self.target_dim}, not deltas of obs_dim={self.obs_dim}: "
                "call step(..., residual=False) and map the targets to observations (StructuredDynamics does)."
            )
        base = obs if residual else None
        if obs.ndim != 2 or action.ndim != 2 or obs.shape[0] != action.shape[0]:
            raise ValueError(f"step needs obs M x O and action M x A, got {tuple(obs.shape)}, {tuple(action.shape)}.")
        m, n_el = obs.shape[0], self.n_elites
        # The fast paths below fold the input normalisation into the weights; the others need it applied.
        x = obs if (propagation == "tsinf" and member_idx is None) or (propagation == "ts1" and m % n_el == 0) \
            else self._inputs(obs, action)
        # With every member an elite, the order of elites only relabels particles: skip the weight gather.
        elites = None if n_el == self.ensemble_size else self.elite_idx
        rdev = rand_device(generator, obs.device)
        if propagation == "tsinf":
            if member_idx is None:
                if m % n_el != 0:
                    raise ValueError(
                        f"tsinf with member_idx=None needs the particle count ({m}) divisible by n_elites ({n_el}); "
                        "pass member_idx (the elite of each particle) or use a multiple of n_elites particles."
                    )
                mean, std = self._forward_folded(
                    obs.reshape(n_el, m // n_el, -1), action.reshape(n_el, m // n_el, -1),
                    folded if folded is not None else self.fold_weights(),
                )
                return self._sample(base, mean.reshape(m, -1), std.reshape(m, -1), generator, deterministic, noise)
            else:
                if member_idx.shape != (m,) or member_idx.dtype != th.long:
                    raise ValueError(
                        f"member_idx must be a LongTensor of shape ({m},), got {member_idx.dtype} "
                        f"{tuple(member_idx.shape)}."
                    )
                mean, logvar = self._forward_grouped(x, member_idx.to(x.device), elites)
        elif propagation == "ts1":
            if m % n_el == 0:
                perm = th.randperm(m, generator=generator, device=rdev).to(x.device)
                mean_p, std_p = self._forward_folded(
                    obs[perm].view(n_el, m // n_el, -1), action[perm].view(n_el, m // n_el, -1),
                    folded if folded is not None else self.fold_weights(),
                )
                inverse = th.empty_like(perm)
                inverse[perm] = th.arange(m, device=x.device)
                mean, std = mean_p.reshape(m, -1)[inverse], std_p.reshape(m, -1)[inverse]
                return self._sample(base, mean, std, generator, deterministic, noise)
            else:
                group = th.randint(n_el, (m,), generator=generator, device=rdev).to(x.device)
                mean, logvar = self._forward_grouped(x, group, elites)
        elif propagation == "expectation":
            means, logvars = self.forward_normalized(x.unsqueeze(0).expand(n_el, -1, -1), elites)
            mean, logvar = means.mean(dim=0), th.logsumexp(logvars, dim=0) - math.log(n_el)
        else:
            raise ValueError(f"Unknown propagation {propagation!r}; use one of {PROPAGATIONS}.")
        mean, logvar = self._to_original(mean, logvar)
        return self._sample(base, mean, th.exp(0.5 * logvar), generator, deterministic, noise)

    @staticmethod
    def _sample(
        obs: th.Tensor | None,
        mean: th.Tensor,
        std: th.Tensor,
        generator: th.Generator | None,
        deterministic: bool,
        noise: th.Tensor | None,
    ) -> th.Tensor:
        """Sample ``obs + mean + std * eps`` (``obs + mean`` when deterministic).

        :param obs: observations ``M x T`` to add the sample to (a delta model), or ``None`` (return the target)
        :param mean: predicted means ``M x T``
        :param std: predicted standard deviations ``M x T``
        :param generator: random generator for ``eps`` (when ``noise`` is ``None``)
        :param deterministic: return ``obs + mean`` without noise
        :param noise: ``eps`` given: ``M x T``, or ``P x 1 x T`` shared by each block of ``M / P`` consecutive rows
        :return: the samples ``M x T``
        """
        centre = mean if obs is None else obs + mean
        if deterministic:
            return centre
        if noise is not None and noise.ndim == 3:  # one draw per block of particles, broadcast over the block
            m, o = mean.shape
            out = th.addcmul(centre.reshape(noise.shape[0], -1, o), std.reshape(noise.shape[0], -1, o), noise)
            return out.reshape(m, o)
        if noise is None:
            noise = th.randn(
                mean.shape, generator=generator, device=rand_device(generator, mean.device), dtype=mean.dtype
            ).to(mean.device)
        return th.addcmul(centre, std, noise)
