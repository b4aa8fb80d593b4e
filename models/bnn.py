"""The Pyro MLP behind the BBB, MC-dropout and thakur2019 policies, its guides, and its fast path.

Three pieces, shared by the three policy families:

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
  ``rho`` for thakur2019); and they skip ``AutoNormal``'s per-site ``PyroParam`` lookups (one
  loss-and-backward step of the 43-90-30-10-6 BBB on 256 rows: 14.8 ms against 20.6 ms with
  ``AutoNormal``, measured here on the shared CPU). ``tests/inference/test_svi.py`` checks
  that the ELBO of the hand-written guide equals ``AutoNormal``'s with the same parameters.
* :class:`StackedMLPController`: ``S`` frozen weight sets (posterior draws, dropout masks folded
  into the weights, or ensemble members' draws) stacked and evaluated for one observation or a
  batch of ``B`` parallel episodes with batched matmuls (no Pyro in the hot path). ``predict``
  uses the same evaluator, so everything the tests check about ``predict`` holds for it too.

:class:`PyroMLPPolicy` holds what the three policy classes share (normalisers, prediction, save /
load); the families differ only in the guide and in how one weight set is drawn.
"""

from __future__ import annotations

import itertools
import math
import typing
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, nullcontext
from typing import Any, ClassVar

import pyro
import pyro.distributions as dist
import torch
import torch.nn.functional as F
from pyro import poutine
from pyro.nn import PyroModule, PyroSample
from torch import Tensor, nn

from checks import check_num_samples, check_seed
from models.io import config_from_dict, config_to_dict, dtype_from_name, dtype_to_name
from models.normalization import Standardizer
from models.predictive import PredictiveDistribution
from models.standardized_policy import PolicyModule
from models.validation import as_tensor_2d, preserved_modes, seeded

__all__ = [
    "ACTIVATIONS",
    "IN_PLACE_ACTIVATIONS",
    "SMALL_MATMUL_MACS",
    "BayesianLinear",
    "BayesianMLP",
    "MeanFieldNormalGuide",
    "PointGuide",
    "PyroMLPPolicy",
    "StackedMLPController",
    "WeightSet",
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
    """Shared validation of the architecture fields of the Pyro MLP configs."""
    if not isinstance(hidden_sizes, tuple) or not all(
        isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden_sizes
    ):
        raise ValueError(
            f"{owner}: hidden_sizes must be a tuple of positive ints, got {hidden_sizes!r}"
        )
    if activation not in ACTIVATIONS:
        raise ValueError(
            f"{owner}: activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}"
        )
    check_positive(owner, "prior_scale", prior_scale)


def check_positive(owner: str, name: str, value: float) -> None:
    """``value`` must be a finite number > 0."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or value <= 0
    ):
        raise ValueError(f"{owner}: {name} must be a finite number > 0, got {value!r}")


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


#: torch's CPU ``baddbmm`` multiplies matrices with fewer than this many multiply-adds each
#: (rows x inner x columns) by an elementwise loop instead of BLAS, several times slower per
#: multiply-add: one row through S = 100 draws of a 30 x 10 layer took 32 us, of the same layer
#: zero-padded to 30 x 14 13 us, of a 20 x 20 one 9 us (one core; ``python -m
#: benchmarks.bench_predictive``, case ``baddbmm_one_row`` in ``benchmarks/results/
#: predictive.json``). :class:`StackedMLPController` pads narrow hidden layers for small batches.
SMALL_MATMUL_MACS = 400


class StackedMLPController:
    """``S`` frozen MLP weight sets evaluated as one batched computation.

    The input standardisation is folded into the first layer and the output de-normalisation into
    the last. The first layer of all draws is one GEMM (`B x D` times `D x S H`, the draws side
    by side), every later layer a batched matmul (``torch.baddbmm`` over `S x B x H`), then mean
    and standard deviations over the `S` draws (population variance, ``ddof = 0``, as the
    original code's ``tf.nn.moments``).

    Narrow hidden layers: a hidden layer whose inputs times outputs is below
    :data:`SMALL_MATMUL_MACS`, and which doubling its width at most lifts above it, is also
    stored widened with units whose weights, bias and outgoing weights are zero. Batches small
    enough that every such layer would run torch's elementwise loop (one row, for 43-90-30-10-6)
    use the padded layers; larger batches the unpadded ones, where padding would only add work.
    A padded unit changes no finite output; an activation that overflows to inf would make it
    NaN (inf times its zero weight), so a result that is not finite is recomputed without
    padding before it is checked. On the control loop's one observation the network measured
    1.13x faster than one plain ``baddbmm`` per layer on the unpadded weights (43-90-30-10-6,
    S = 100; ``python -m benchmarks``, figure "network only"). The output layer is never padded.

    Args:
        weights: per layer ``(W, b)``, ``W`` `S x out x in`, ``b`` `S x out`, in normalised units.
        activation: name in :data:`ACTIVATIONS`.
        input_normalizer: the policy's input standardiser.
        output_normalizer: the policy's output standardiser.
        noise_var: `A` observation-noise variance in normalised units, or ``None`` (no noise: the
            total std is the epistemic std).
    """

    def __init__(
        self,
        weights: WeightSet,
        *,
        activation: str,
        input_normalizer: Standardizer,
        output_normalizer: Standardizer,
        noise_var: Tensor | None,
    ) -> None:
        loc_x, scale_x = input_normalizer.loc, input_normalizer.scale
        loc_y, scale_y = output_normalizer.loc, output_normalizer.scale
        folded = [(w.detach(), b.detach()) for w, b in weights]
        # (x - loc) / scale -> W (x - loc) / scale + b = (W / scale) x + (b - (W / scale) loc).
        w, b = folded[0]
        w = w / scale_x
        folded[0] = (w, b - w @ loc_x)
        # y = f * scale + loc -> (W * scale) h + (b * scale + loc); the same layer if L = 1.
        w, b = folded[-1]
        folded[-1] = (w * scale_y.unsqueeze(-1), b * scale_y + loc_y)
        w, b = folded[0]
        num_samples, width, input_dim = w.shape
        self.num_samples, self.input_dim, self.dtype = num_samples, input_dim, w.dtype
        # All fresh contiguous copies: the controller stays frozen whatever happens to the
        # policy. First layer: `D x S H` with column s H + h the weight of draw s, unit h.
        self._first = (
            w.permute(2, 0, 1).reshape(input_dim, num_samples * width).contiguous(),
            b.reshape(num_samples * width).clone(),
        )
        self._first_width = width
        # Later layers transposed for baddbmm: `S x in x out` and `S x 1 x out`.
        self._layers = [
            (w.transpose(-1, -2).contiguous(), b.unsqueeze(-2).contiguous()) for w, b in folded[1:]
        ]
        self._padded_layers, narrow = _pad_narrow_layers(self._layers)
        #: Batches of at most this many rows use the padded layers (0: none are padded).
        self.padded_max_rows = (SMALL_MATMUL_MACS - 1) // max(narrow) if narrow else 0
        #: The widest layer (unpadded): what one input row costs in memory per draw.
        self.max_width = max([width, *(w.shape[-1] for w, _ in self._layers)])
        self._activation_ = IN_PLACE_ACTIVATIONS.get(activation, ACTIVATIONS[activation])
        self._noise_std = None if noise_var is None else noise_var.sqrt() * scale_y

    def evaluate(self, x: Tensor, *, padded: bool | None = None) -> Tensor:
        """Noiseless outputs in action units, `S x B x A`, for validated `B x D` raw inputs.

        ``padded``: evaluate with the padded narrow layers (``None``: when the batch is small
        enough for them to help, see the class docstring). No autograd graph is built: the
        weights are frozen copies that require no grad, and validated inputs
        (:func:`~models.validation.as_tensor_2d`) are detached; cheaper than a ``torch.no_grad``
        context on every control step.
        """
        rows = x.shape[0]
        if padded is None:
            padded = rows <= self.padded_max_rows
        w, b = self._first
        h = torch.addmm(b, x, w)
        # One row: `1 x S H` is already `S x 1 x H` in memory (one view instead of two).
        h = (
            h.view(self.num_samples, 1, self._first_width)
            if rows == 1
            else h.view(rows, self.num_samples, self._first_width).transpose(0, 1)
        )
        act_ = self._activation_
        for w, b in self._padded_layers if padded else self._layers:
            h = torch.baddbmm(b, act_(h), w)
        return h

    def summarise(self, f: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``(mean, std, epistemic_std)`` over the draws of `S x B x A` outputs."""
        mean, epistemic = _mean_and_population_std(f)
        # hypot(e, n) = sqrt(e^2 + n^2): the noise added in quadrature, in one op.
        std = epistemic if self._noise_std is None else torch.hypot(epistemic, self._noise_std)
        return mean, std, epistemic

    @property
    def noise_std(self) -> Tensor | None:
        """`A` observation-noise std in action units (``None``: no noise); a copy."""
        return None if self._noise_std is None else self._noise_std.clone()

    def __call__(self, inputs: Tensor) -> PredictiveDistribution:
        """Predict for `B x D` raw inputs (one observation may be a `D` vector)."""
        x = as_tensor_2d(inputs, width=self.input_dim, name="inputs", dtype=self.dtype)
        padded = x.shape[0] <= self.padded_max_rows
        mean, std, epistemic = self.summarise(self.evaluate(x, padded=padded))
        if math.isfinite(std.sum().item()):
            # One reduction stands in for PredictiveDistribution's checks. The std is a square
            # root (>= 0 or NaN), or the hypot of one with a noise std (NaN or inf if either
            # is), so a finite sum makes both stds finite and >= 0; shapes and dtypes hold by
            # construction.
            return PredictiveDistribution._from_checked(mean, std, epistemic)
        if padded:
            mean, std, epistemic = self.summarise(self.evaluate(x, padded=False))
        # NaN/inf (weights, noise or inputs that overflow): the full checks name what is wrong.
        return PredictiveDistribution(mean=mean, std=std, epistemic_std=epistemic)


def _pad_narrow_layers(
    layers: list[tuple[Tensor, Tensor]],
) -> tuple[list[tuple[Tensor, Tensor]], list[int]]:
    """The layers (`S x in x out`, `S x 1 x out`) with narrow hidden ones zero-padded.

    A hidden layer (not the last) is widened to ``ceil(SMALL_MATMUL_MACS / in)`` units when its
    ``in x out`` is below :data:`SMALL_MATMUL_MACS` and that at most doubles it; the next
    layer gets zero rows for the new units. Unchanged layers are the same tensors. Also returns
    the unpadded ``in x out`` of every padded layer.
    """
    padded, narrow = [], []
    extra_inputs = 0  # zero units the previous layer gained
    for index, (w, b) in enumerate(layers):
        num_samples, in_width, out_width = w.shape
        new_in, new_out = in_width + extra_inputs, out_width
        wide_enough = -(-SMALL_MATMUL_MACS // new_in)
        if index < len(layers) - 1 and out_width < wide_enough <= 2 * out_width:
            new_out = wide_enough
            narrow.append(in_width * out_width)
        if (new_in, new_out) == (in_width, out_width):
            padded.append((w, b))
        else:
            padded_w = w.new_zeros(num_samples, new_in, new_out)
            padded_w[:, :in_width, :out_width] = w
            padded_b = b.new_zeros(num_samples, 1, new_out)
            padded_b[..., :out_width] = b
            padded.append((padded_w, padded_b))
        extra_inputs = new_out - out_width
    return padded, narrow


#: Up to this many outputs per draw (`B x A`), ``torch.std_mean`` over the draws is faster than
#: two passes; beyond it much slower. One core, S = 100: 14.5 against 21.9 us at 1 x 6, 24.9
#: against 21.3 us at 3 x 6, 112 against 23.4 us at 16 x 6, from ``python -m timeit -s "import
#: torch; torch.set_num_threads(1); f = torch.randn(100, B, 6)" STMT`` with STMT
#: ``torch.std_mean(f, 0, correction=0)`` or ``m = f.mean(0); (f - m).square_().mean(0).sqrt_()``.
_STD_MEAN_MAX_OUTPUTS = 12


def _mean_and_population_std(f: Tensor) -> tuple[Tensor, Tensor]:
    """Mean and population std (``ddof = 0``, as ``tf.nn.moments``) over dim 0 of `S x ...`.

    Up to :data:`_STD_MEAN_MAX_OUTPUTS` outputs per draw Welford's update
    (``torch.std_mean``), beyond it two passes (the mean, then the mean of squared deviations
    from it), as before this split. Which runs depends only on the shape. They agree to float
    rounding for outputs of ordinary size; two passes are less accurate when the std is a tiny
    fraction of the mean (float32: about 4e-3 relative error at a std of 1e-6 of the mean), and
    their sums overflow first (float32 outputs near 1e37).
    """
    if math.prod(f.shape[1:]) <= _STD_MEAN_MAX_OUTPUTS:
        std, mean = torch.std_mean(f, dim=0, correction=0)
        return mean, std
    mean = f.mean(dim=0)
    return mean, (f - mean).square_().mean(dim=0).sqrt_()


class PyroMLPPolicy(PolicyModule):
    """What the BBB, MC-dropout and thakur2019 policies share.

    Subclasses set ``config_class``, build ``self.model`` and ``self.guide`` in
    :meth:`_build`, initialise the guide in :meth:`reset_parameters`, draw ``S`` weight sets in
    :meth:`draw_weights`, and say whether the predictive includes observation noise in
    :meth:`noise_variance`.

    Args:
        input_dim: `D`, the raw window width.
        action_dim: `A`.
        config: the family's config (``None``: its defaults).
        dtype: ``torch.float32`` or ``torch.float64`` (``None``: torch's default dtype).
    """

    #: How many rows ``predict`` evaluates at once (memory is `S x rows x width`).
    max_elements_per_chunk: ClassVar[int] = 1 << 22

    model: BayesianMLP
    guide: MeanFieldNormalGuide | PointGuide
    is_fitted: Tensor

    def __init__(
        self,
        *,
        input_dim: int,
        action_dim: int,
        config: Any = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__(
            input_dim=input_dim,
            action_dim=action_dim,
            config=config,
            dtype=torch.get_default_dtype() if dtype is None else dtype,
        )
        self.register_buffer("is_fitted", torch.tensor(False))
        self._build()
        with torch.no_grad():
            self.reset_parameters()

    # -- family-specific ---------------------------------------------------------------------

    def _build(self) -> None:
        raise NotImplementedError

    def reset_parameters(self) -> None:
        """(Re)initialise the guide and the noise from the global RNG (the fit seeds it)."""
        raise NotImplementedError

    def draw_weights(self, num_samples: int) -> WeightSet:
        """``S`` weight sets in normalised units (global RNG), as a :data:`WeightSet`."""
        raise NotImplementedError

    def noise_variance(self) -> Tensor | None:
        """`A` observation-noise variance in normalised units, or ``None`` if the predictive has
        no observation noise."""
        return self.model.noise_scale.detach().square()

    # -- shared --------------------------------------------------------------------------------

    def extra_repr(self) -> str:
        return f"input_dim={self.input_dim}, action_dim={self.action_dim}, config={self.config}"

    def _check_fitted(self) -> None:
        if not bool(self.is_fitted):
            raise ValueError(
                f"{type(self).__name__} is not fitted; call inference.fit(policy, inputs, targets)"
            )

    def controller(self, *, num_samples: int, seed: int) -> StackedMLPController:
        """Freeze ``num_samples`` weight draws (seeded) into a :class:`StackedMLPController`."""
        num_samples = check_num_samples(num_samples)
        seed = check_seed(seed, f"{type(self).__name__}.controller")
        self._check_fitted()
        with preserved_modes(self), torch.no_grad(), seeded(seed):
            weights = self.draw_weights(num_samples)
        return StackedMLPController(
            weights,
            activation=self.model.activation,
            input_normalizer=self.input_normalizer,
            output_normalizer=self.output_normalizer,
            noise_var=self.noise_variance(),
        )

    def predict(
        self, inputs: Tensor, *, num_samples: int, seed: int | None = None
    ) -> PredictiveDistribution:
        """Posterior predictive for `N x D` raw inputs from ``num_samples`` weight draws.

        ``mean`` is the mean of the noiseless outputs over the draws, ``epistemic_std`` their
        population standard deviation, ``std`` adds the observation noise (if the family has
        any) in quadrature, and ``samples`` (`S x N x A`) are the outputs plus noise draws. All in
        action units.
        """
        num_samples = check_num_samples(num_samples)
        if seed is not None:
            seed = check_seed(seed, f"{type(self).__name__}.predict")
        x = as_tensor_2d(inputs, width=self.input_dim, name="inputs", dtype=self.dtype)
        self._check_fitted()
        with preserved_modes(self), torch.no_grad(), seeded(seed):
            evaluator = StackedMLPController(
                self.draw_weights(num_samples),
                activation=self.model.activation,
                input_normalizer=self.input_normalizer,
                output_normalizer=self.output_normalizer,
                noise_var=self.noise_variance(),
            )
            rows = max(1, self.max_elements_per_chunk // (num_samples * evaluator.max_width))
            chunks = x.split(rows)
            f = torch.cat([evaluator.evaluate(chunk, padded=False) for chunk in chunks], dim=1)
            mean, std, epistemic = evaluator.summarise(f)
            noise_std = evaluator.noise_std
            samples = f if noise_std is None else f + noise_std * torch.randn_like(f)
        return PredictiveDistribution(mean=mean, std=std, samples=samples, epistemic_std=epistemic)

    # -- save / load (models.io) -----------------------------------------------------------------

    def config_dict(self) -> dict[str, Any]:
        return {
            "input_dim": self.input_dim,
            "action_dim": self.action_dim,
            "dtype": dtype_to_name(self.dtype),
            "config": config_to_dict(self.config),
        }

    @classmethod
    def from_config_dict(cls, config: dict[str, Any]) -> PyroMLPPolicy:
        try:
            return cls(
                input_dim=int(config["input_dim"]),
                action_dim=int(config["action_dim"]),
                config=config_from_dict(cls.config_class, config["config"]),
                dtype=dtype_from_name(config["dtype"]),
            )
        except KeyError as err:
            raise ValueError(f"{cls.__name__}: saved config lacks {err}") from err


def literal_values(cls: type, field: str) -> tuple[Any, ...]:
    """The allowed values of a ``Literal``-annotated dataclass field (for validation messages)."""
    hints = typing.get_type_hints(cls)
    return typing.get_args(hints[field])
