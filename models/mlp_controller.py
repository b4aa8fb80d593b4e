"""The fast path of the Pyro MLP policies: ``S`` frozen weight sets evaluated as one computation.

:class:`StackedMLPController` is what ``PyroMLPPolicy.controller`` returns for the control loop
(posterior draws of BBB, dropout masks of MC-dropout folded into the weights, or the thakur2019
members' draws), and what ``PyroMLPPolicy.predict`` evaluates its fresh draws with, so everything
the tests check about ``predict`` holds for the controller too. No Pyro runs here: batched
matmuls on plain tensors, then the moments over the draws.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from models.bnn import ACTIVATIONS, IN_PLACE_ACTIVATIONS, WeightSet
from models.normalization import Standardizer
from models.predictive import PredictiveDistribution
from models.validation import as_tensor_2d

__all__ = ["SMALL_MATMUL_MACS", "StackedMLPController", "mean_and_population_std"]


#: torch's CPU ``baddbmm`` multiplies matrices with fewer than this many multiply-adds each
#: (rows x inner x columns) by an elementwise loop instead of BLAS, several times slower per
#: multiply-add, so :class:`StackedMLPController` pads narrow hidden layers for small batches.
#: ``python -m benchmarks.bench_predictive`` measures one row through a 30 x 10 layer, the same
#: layer padded and a 20 x 20 one (case ``baddbmm_one_row``).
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
    padding before it is checked. The output layer is never padded. ``python -m
    benchmarks.bench_predictive`` measures the network (case ``controller_network_only``) beside
    one plain ``baddbmm`` per layer on the unpadded weights (``bare_baddbmm``).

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
        mean, epistemic = mean_and_population_std(f)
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
            # One reduction instead of PredictiveDistribution's one per std (measure the
            # difference with ``python -m benchmarks.bench_predictive``, case ``controller``):
            # ``std`` is a square root (>= 0 or NaN), or the hypot of one with a noise std (NaN
            # or inf if either is), so a finite sum makes both stds finite and >= 0.
            return PredictiveDistribution(
                mean=mean, std=std, epistemic_std=epistemic, check_values=False
            )
        if padded:  # padding can turn an overflow the network squashes into NaN (class docs)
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
#: two passes; beyond it much slower. Measure at one core, S = 100, with ``python -m timeit -s
#: "import torch; torch.set_num_threads(1); f = torch.randn(100, B, 6)" STMT`` for STMT
#: ``torch.std_mean(f, 0, correction=0)`` and ``m = f.mean(0); (f - m).square_().mean(0).sqrt_()``.
_STD_MEAN_MAX_OUTPUTS = 12


def mean_and_population_std(f: Tensor) -> tuple[Tensor, Tensor]:
    """Mean and population std (``ddof = 0``, as ``tf.nn.moments``) over dim 0 of `S x ...`.

    Up to :data:`_STD_MEAN_MAX_OUTPUTS` outputs per draw Welford's update
    (``torch.std_mean``), beyond it two passes (the mean, then the mean of squared deviations
    from it). Which runs depends only on the shape. They agree to float
    rounding for outputs of ordinary size; two passes are less accurate when the std is a tiny
    fraction of the mean (float32: about 4e-3 relative error at a std of 1e-6 of the mean), and
    their sums overflow first (float32 outputs near 1e37).
    """
    if math.prod(f.shape[1:]) <= _STD_MEAN_MAX_OUTPUTS:
        std, mean = torch.std_mean(f, dim=0, correction=0)
        return mean, std
    mean = f.mean(dim=0)
    return mean, (f - mean).square_().mean(dim=0).sqrt_()
