"""The Pyro MLP behind the BBB, MC-dropout and thakur2019 policies, and its two guides.

* :class:`BayesianMLP`, a ``PyroModule`` whose weights and biases are ``PyroSample`` sites with
  Gaussian priors, with optional dropout after every hidden layer, an optional plate of independent
  members (the thakur2019 variational ensemble), and a Gaussian likelihood inside a data plate
  that supports subsampling (so the likelihood is scaled by ``N / B`` under minibatching while the
  prior / KL term is counted once per step).
* Two guides: :class:`MeanFieldNormalGuide` (BBB) and :class:`PointGuide` (MAP, for MC-dropout).
  They are what ``AutoNormal`` / ``AutoDelta`` compute, written by hand for three reasons: every
  variational parameter is a plain ``nn.Parameter`` of the policy (no Pyro param store, so two
  policies never share state, and save/load is a plain state dict); each site gets its own
  initialisation (fan-in scaled means for BBB, the original code's zero means and truncated-normal
  ``rho`` for thakur2019); and they skip ``AutoNormal``'s per-site ``PyroParam`` lookups on every
  step. ``tests/inference/test_svi.py`` checks that the ELBO of the hand-written guide equals
  ``AutoNormal``'s with the same parameters.

The policies built on them are in ``models.pyro_policy`` (the shared base) and the family modules
(``models.bbb``, ``models.mc_dropout``, ``models.thakur2019``); their control-loop path is
``models.mlp_controller``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, nullcontext
from typing import Any

import pyro
import pyro.distributions as dist
import torch
import torch.nn.functional as F
from pyro import poutine
from pyro.nn import PyroModule, PyroSample
from torch import Tensor, nn

from checks import check_choice, check_positive
from models.validation import check_layer_sizes

__all__ = [
    "ACTIVATIONS",
    "IN_PLACE_ACTIVATIONS",
    "BayesianLinear",
    "BayesianMLP",
    "MeanFieldNormalGuide",
    "PointGuide",
    "WeightSet",
    "check_architecture",
    "init_fan_in_uniform_",
    "inverse_softplus",
]

#: Hidden-layer nonlinearities by name (configs store the name, so they serialise to JSON).
ACTIVATIONS: dict[str, Callable[[Tensor], Tensor]] = {
    "relu": torch.relu,
    "tanh": torch.tanh,
    "elu": F.elu,
    "gelu": F.gelu,
    "sigmoid": torch.sigmoid,
}

#: In-place variants of :data:`ACTIVATIONS`, for code where every hidden activation overwrites a
#: fresh affine output: the no-grad control path, and the fused SVI loss (their backward uses
#: only their output). An activation missing here runs out of place. Measure a change with
#: ``python -m benchmarks.bench_rollouts --baseline-rev REV``.
IN_PLACE_ACTIVATIONS: dict[str, Callable[[Tensor], Tensor]] = {
    "relu": torch.relu_,
    "tanh": torch.tanh_,
    "sigmoid": torch.sigmoid_,
    "elu": F.elu_,
}

#: A stack of ``S`` weight sets for an MLP: per layer ``(W, b)`` with ``W`` `S x out x in` and
#: ``b`` `S x out`.
WeightSet = list[tuple[Tensor, Tensor]]


def check_architecture(
    owner: str,
    *,
    hidden_sizes: Sequence[int],
    activation: str,
    prior_scale: float,
) -> None:
    """Shared validation of the architecture fields of the Pyro MLP configs.

    Raises:
        TypeError: ``hidden_sizes`` is not a tuple of integers, ``activation`` not a string or
            ``prior_scale`` not a number.
        ValueError: a width < 1, an unknown activation, or a ``prior_scale`` that is not finite
            and > 0.
    """
    check_layer_sizes(owner, "hidden_sizes", hidden_sizes)
    check_choice(owner, "activation", activation, ACTIVATIONS)
    check_positive(owner, "prior_scale", prior_scale)


def _drop_data_slot(value: Tensor, event_dim: int) -> Tensor:
    """Remove the data plate's size-1 slot from a weight drawn under plates.

    A weight is global (not inside the data plate), so a weight drawn under other plates (the
    particles of a vectorised ELBO, ensemble members) has batch shape ``... x 1`` with the
    trailing ``1`` in the data plate's dimension. Dropping it makes the layer output ``... x N x
    out``, with ``N`` where the data plate expects it. Values without that slot (a parallel
    ``Predictive`` replays guide draws of shape `S x event`) already line up.
    """
    if value.dim() > event_dim and value.shape[-event_dim - 1] == 1:
        return value.squeeze(-event_dim - 1)
    return value


class BayesianLinear(PyroModule):
    """An affine layer ``x @ W.T + b`` whose ``W`` and ``b`` are ``PyroSample`` sites.

    Prior: every entry of ``W`` (`out x in`) and ``b`` (`out`) is independent ``N(0,
    prior_scale^2)``.

    Args:
        in_features: input width.
        out_features: output width.
        prior_scale: prior standard deviation (in normalised units).
        dtype: dtype of the prior's tensors.
    """

    def __init__(
        self, in_features: int, out_features: int, *, prior_scale: float, dtype: torch.dtype
    ) -> None:
        super().__init__()
        self.in_features = in_features
        self.out_features = out_features
        self.register_buffer("prior_scale", torch.tensor(float(prior_scale), dtype=dtype))
        self.weight = PyroSample(
            lambda layer: (
                dist.Normal(layer.prior_scale.new_zeros(()), layer.prior_scale)
                .expand([layer.out_features, layer.in_features])
                .to_event(2)
            )
        )
        self.bias = PyroSample(
            lambda layer: (
                dist.Normal(layer.prior_scale.new_zeros(()), layer.prior_scale)
                .expand([layer.out_features])
                .to_event(1)
            )
        )

    def forward(self, x: Tensor) -> Tensor:
        """`... x N x in` -> `... x N x out` with one weight draw per leading batch index."""
        weight = _drop_data_slot(self.weight, 2)
        bias = _drop_data_slot(self.bias, 1)
        return torch.matmul(x, weight.transpose(-1, -2)) + bias.unsqueeze(-2)


class BayesianMLP(PyroModule):
    """A Bayesian MLP regression model ``y ~ N(f_w(x), noise^2)`` in normalised units.

    Args:
        input_dim: `D`.
        output_dim: `A`.
        hidden_sizes: widths of the hidden layers (empty: Bayesian linear regression).
        activation: name in :data:`ACTIVATIONS`, applied after every hidden layer.
        prior_scale: standard deviation of the ``N(0, prior_scale^2)`` prior of every weight/bias.
        noise_scale: likelihood standard deviation (initial value if ``learn_noise``).
        learn_noise: learn one noise standard deviation per output (a point estimate).
        dropout_rate: dropout probability after every hidden activation (0: no dropout layers).
        num_members: if given, that many independent networks under a ``members`` plate (each
            with its own prior draw, its own guide parameters, and the likelihood summed over
            members), as in the original code's 25-net "BBB".
        complexity_weight: multiplies the prior's log density (and, in the guides, the
            variational density), i.e. the KL term; 1 for a proper ELBO.
        dtype: parameter dtype.

    ``forward(x, y=None, *, num_data=None, subsample=None)`` returns the noiseless output `... x N
    x A`; with ``subsample`` (the minibatch's row indices in a data set of ``num_data`` rows) the
    data plate scales the likelihood by ``num_data / len(subsample)``.
    """

    def __init__(
        self,
        *,
        input_dim: int,
        output_dim: int,
        hidden_sizes: Sequence[int],
        activation: str,
        prior_scale: float,
        noise_scale: float,
        learn_noise: bool,
        dropout_rate: float = 0.0,
        num_members: int | None = None,
        complexity_weight: float = 1.0,
        dtype: torch.dtype,
    ) -> None:
        # Created in module-local mode, so the model can also be called by code that runs with
        # pyro.settings module_local_params=True (PyroModule needs that mode at construction).
        with pyro.settings.context(module_local_params=True):
            super().__init__()
        sizes = [input_dim, *hidden_sizes, output_dim]
        self.layer_sizes = tuple(sizes)
        self.activation = activation
        self.num_members = num_members
        self.complexity_weight = float(complexity_weight)
        self.learn_noise = learn_noise
        self.layers = PyroModule[nn.ModuleList](
            [
                BayesianLinear(i, o, prior_scale=prior_scale, dtype=dtype)
                for i, o in itertools.pairwise(sizes)
            ]
        )
        self.dropout_rate = float(dropout_rate)
        self.dropouts = nn.ModuleList(
            [nn.Dropout(dropout_rate) for _ in hidden_sizes] if dropout_rate > 0 else []
        )
        log_noise = torch.full((output_dim,), math.log(noise_scale), dtype=dtype)
        if learn_noise:
            self.log_noise_scale = nn.Parameter(log_noise)
        else:
            self.register_buffer("log_noise_scale", log_noise)

    @property
    def max_plate_nesting(self) -> int:
        """Plates the model nests (data, and members if any); an ELBO's particles go outside."""
        return 1 if self.num_members is None else 2

    @property
    def noise_scale(self) -> Tensor:
        """`A` likelihood standard deviation in normalised units."""
        return self.log_noise_scale.exp()

    def forward(
        self,
        x: Tensor,
        y: Tensor | None = None,
        *,
        num_data: int | None = None,
        subsample: Tensor | None = None,
    ) -> Tensor:
        # Module-local params: the learned noise must never reach Pyro's global param store,
        # whoever calls the model (the fit, a user's Predictive, ...).
        with pyro.settings.context(module_local_params=True), ExitStack() as stack:
            if self.num_members is not None:
                stack.enter_context(pyro.plate("members", self.num_members, dim=-2))
            with self._complexity_scale():
                f = self._network(x)
            num_rows = x.shape[-2]
            size = num_rows if num_data is None else num_data
            with pyro.plate("data", size=size, subsample=subsample, dim=-1):
                pyro.sample("obs", dist.Normal(f, self.noise_scale).to_event(1), obs=y)
        return f

    def _complexity_scale(self) -> nullcontext | poutine.messenger.Messenger:
        if self.complexity_weight == 1.0:
            return nullcontext()
        return poutine.scale(scale=self.complexity_weight)

    def _network(self, x: Tensor) -> Tensor:
        act = ACTIVATIONS[self.activation]
        h = x
        last = len(self.layers) - 1
        for i, layer in enumerate(self.layers):
            h = layer(h)
            if i < last:
                h = act(h)
                if self.dropouts:
                    h = self.dropouts[i](h)
        return h


class _MLPGuide(nn.Module):
    """Shared layout of the hand-written guides: one parameter pair per layer and site."""

    def __init__(self, model: BayesianMLP) -> None:
        super().__init__()
        sizes = model.layer_sizes
        self.layer_sizes = sizes
        self.num_members = model.num_members
        self.complexity_weight = model.complexity_weight
        dtype = model.log_noise_scale.dtype
        lead = () if model.num_members is None else (model.num_members,)
        self.weight_shapes = [(*lead, o, i) for i, o in itertools.pairwise(sizes)]
        self.bias_shapes = [(*lead, o) for o in sizes[1:]]
        self._dtype = dtype

    def _new(self, shapes: list[tuple[int, ...]]) -> nn.ParameterList:
        return nn.ParameterList([nn.Parameter(torch.zeros(s, dtype=self._dtype)) for s in shapes])

    def _plates(self) -> ExitStack:
        stack = ExitStack()
        if self.num_members is not None:
            stack.enter_context(pyro.plate("members", self.num_members, dim=-2))
        if self.complexity_weight != 1.0:
            stack.enter_context(poutine.scale(scale=self.complexity_weight))
        return stack

    def _member_slot(self, value: Tensor, event_dim: int) -> Tensor:
        # Members sit in plate dim -2; the data plate's slot (-1) must be a size-1 dim.
        return value if self.num_members is None else value.unsqueeze(-event_dim - 1)


class MeanFieldNormalGuide(_MLPGuide):
    """Fully factorised Gaussian ``q(w) = prod_j N(w_j | loc_j, softplus(rho_j)^2)``.

    The BBB parameterisation (Blundell et al. 2015): ``sigma = softplus(rho)``, so ``rho`` is an
    unconstrained parameter. With ``num_members`` the parameters have a leading members dimension:
    one independent mean-field posterior per member.

    Attributes:
        weight_loc, weight_rho: per layer, `[M x] out x in`.
        bias_loc, bias_rho: per layer, `[M x] out`.
    """

    def __init__(self, model: BayesianMLP) -> None:
        super().__init__(model)
        self.weight_loc = self._new(self.weight_shapes)
        self.weight_rho = self._new(self.weight_shapes)
        self.bias_loc = self._new(self.bias_shapes)
        self.bias_rho = self._new(self.bias_shapes)

    def sites(self) -> Iterator[tuple[str, Tensor, Tensor, int]]:
        """``(name, loc, scale, event_dim)`` per latent site, in the model's order."""
        for i in range(len(self.weight_loc)):
            yield f"layers.{i}.weight", self.weight_loc[i], F.softplus(self.weight_rho[i]), 2
            yield f"layers.{i}.bias", self.bias_loc[i], F.softplus(self.bias_rho[i]), 1

    def forward(self, *args: Any, **kwargs: Any) -> dict[str, Tensor]:
        values = {}
        with self._plates():
            for name, loc, scale, event_dim in self.sites():
                values[name] = pyro.sample(
                    name,
                    dist.Normal(
                        self._member_slot(loc, event_dim), self._member_slot(scale, event_dim)
                    ).to_event(event_dim),
                )
        return values

    @torch.no_grad()
    def draw(self, num_samples: int, members: Tensor | None = None) -> WeightSet:
        """``S`` reparameterised draws ``loc + scale * eps`` (global RNG), as a :data:`WeightSet`.

        Args:
            num_samples: `S`.
            members: with a members dimension, the member index of each draw (`S`).
        """
        layers = []
        params = zip(self.weight_loc, self.weight_rho, self.bias_loc, self.bias_rho, strict=True)
        for w_loc, w_rho, b_loc, b_rho in params:
            pair = []
            for loc, rho in ((w_loc, w_rho), (b_loc, b_rho)):
                scale = F.softplus(rho)
                if members is None:
                    loc = loc.expand(num_samples, *loc.shape)
                    scale = scale.expand(num_samples, *scale.shape)
                else:
                    loc, scale = loc[members], scale[members]
                pair.append(
                    loc + scale * torch.randn(loc.shape, dtype=loc.dtype, device=loc.device)
                )
            layers.append((pair[0], pair[1]))
        return layers


class PointGuide(_MLPGuide):
    """A point mass ``q(w) = delta(w - loc)`` (MAP): what ``AutoDelta`` computes.

    With a point guide the negative ELBO is the negative log joint, so the Gaussian prior acts as
    weight decay ``|w|^2 / (2 prior_scale^2)`` (per data set, not per minibatch).

    Attributes:
        weight_loc: per layer, `out x in`.
        bias_loc: per layer, `out`.
    """

    def __init__(self, model: BayesianMLP) -> None:
        super().__init__(model)
        self.weight_loc = self._new(self.weight_shapes)
        self.bias_loc = self._new(self.bias_shapes)

    def forward(self, *args: Any, **kwargs: Any) -> dict[str, Tensor]:
        values = {}
        with self._plates():
            for i in range(len(self.weight_loc)):
                for name, value, event_dim in (
                    (f"layers.{i}.weight", self.weight_loc[i], 2),
                    (f"layers.{i}.bias", self.bias_loc[i], 1),
                ):
                    values[name] = pyro.sample(
                        name, dist.Delta(self._member_slot(value, event_dim), event_dim=event_dim)
                    )
        return values


def init_fan_in_uniform_(guide: MeanFieldNormalGuide | PointGuide) -> None:
    """Means ``~ U(-1/sqrt(fan_in), 1/sqrt(fan_in))`` (torch's ``nn.Linear`` default)."""
    with torch.no_grad():
        for w, b in zip(guide.weight_loc, guide.bias_loc, strict=True):
            bound = 1.0 / math.sqrt(w.shape[-1])
            w.uniform_(-bound, bound)
            b.uniform_(-bound, bound)


def inverse_softplus(value: float) -> float:
    """``rho`` with ``softplus(rho) == value``."""
    return value + math.log(-math.expm1(-value))
