"""Committed MuJoCo experts: small MLP policies loaded from safetensors + JSON (no unpickling).

Each expert is two files under ``envs/experts/<Domain>/``: ``context-<label>.json`` (the config:
context, physics mode, architecture, observation normalisation, action post-processing, training
provenance and recorded scores) and ``context-<label>.safetensors`` (the weights). They were
exported from stable-baselines3 policies by ``scripts/train_experts.py``; stable-baselines3 is not
needed here. The forward pass reproduces SB3's deterministic ``predict``:

1. observation normalisation as SB3's ``VecNormalize`` (float64):
   ``clip((obs - mean) / sqrt(var + epsilon), -clip, clip)``;
2. a float32 MLP (``Linear`` layers with the listed activations), as SB3 evaluates it;
3. ``clip`` to the action bounds (SB3 clips unsquashed Box actions in ``predict``).

Stochastic actions (the original demonstrations were samples of a Gaussian PPO policy) add
``std * N(0, 1)`` noise from a seeded generator before the clip; ``std`` is the policy's learned,
state-independent standard deviation, or ``action_std`` for experts without one (ARS).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from safetensors import SafetensorError
from safetensors.numpy import load_file, save_file

from checks import check_int, check_number
from envs.atomic import atomic_write, atomic_write_text
from envs.contexts import Context
from envs.errors import LoadError

__all__ = [
    "EXPERT_FORMAT_VERSION",
    "ExpertLayerConfig",
    "MlpExpert",
    "MlpExpertConfig",
    "expert_directory",
    "find_expert_path",
    "list_expert_paths",
    "load_expert",
    "save_expert",
]

EXPERT_FORMAT_VERSION = 1
_ACTIVATIONS = {
    "relu": lambda x: np.maximum(x, 0, dtype=x.dtype),
    "tanh": np.tanh,
    "identity": lambda x: x,
}


def expert_directory(domain: str | None = None) -> Path:
    """The committed experts' folder (of one domain if given)."""
    root = Path(__file__).resolve().parent
    return root if domain is None else root / domain


@dataclass(frozen=True)
class ExpertLayerConfig:
    """One ``Linear`` layer and the activation applied after it.

    Attributes:
        weight: tensor name of the `out x in` weight.
        bias: tensor name of the `out` bias, or ``None`` for a layer without bias.
        activation: ``"relu"``, ``"tanh"`` or ``"identity"``.
    """

    weight: str
    bias: str | None
    activation: str

    def __post_init__(self) -> None:
        if self.activation not in _ACTIVATIONS:
            raise ValueError(
                f"unknown activation {self.activation!r}; known: {sorted(_ACTIVATIONS)}"
            )


@dataclass(frozen=True)
class MlpExpertConfig:
    """Everything an expert needs besides its weights (the JSON file, field by field).

    Attributes:
        domain: domain name (``"HalfCheetah"``, ``"Swimmer"``).
        context_id: :attr:`Context.id` of the context it was trained on.
        context_label: the listed label of that context (``"3"``), if any.
        context_params: that context's parameters.
        physics: physics mode of the training envs (``"faithful"`` or ``"consistent"``).
        observation_dim: `O` the policy reads (without any time feature).
        action_dim: `A`.
        layers: the MLP, input to output.
        observation_mean: tensor name of VecNormalize's running mean, or ``None`` (no
            normalisation).
        observation_var: tensor name of VecNormalize's running variance, or ``None``.
        observation_epsilon: VecNormalize's epsilon.
        observation_clip: VecNormalize's ``clip_obs``.
        action_low: lower action bounds (the clip), length `A`.
        action_high: upper action bounds, length `A`.
        log_std: tensor name of the Gaussian policy's state-independent log std, or ``None``.
        algorithm: the RL algorithm that trained it (``"PPO"``, ``"ARS"``).
        training: provenance (library versions, hyperparameters, seed, steps, CPU seconds).
        evaluation: recorded scores (own-context mean return, the check episode).
    """

    domain: str
    context_id: str
    context_label: str | None
    context_params: dict[str, float]
    physics: str
    observation_dim: int
    action_dim: int
    layers: tuple[ExpertLayerConfig, ...]
    observation_mean: str | None
    observation_var: str | None
    observation_epsilon: float
    observation_clip: float
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    log_std: str | None
    algorithm: str
    training: dict[str, Any] = field(default_factory=dict)
    evaluation: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.action_low) != self.action_dim or len(self.action_high) != self.action_dim:
            raise ValueError("MlpExpertConfig: action bounds must have action_dim entries")
        if not self.layers:
            raise ValueError("MlpExpertConfig: an expert needs at least one layer")
        if (self.observation_mean is None) != (self.observation_var is None):
            raise ValueError("MlpExpertConfig: observation mean and var go together")

    def to_json_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict (with the format version)."""
        return {
            "format_version": EXPERT_FORMAT_VERSION,
            "domain": self.domain,
            "context_id": self.context_id,
            "context_label": self.context_label,
            "context_params": dict(self.context_params),
            "physics": self.physics,
            "observation_dim": self.observation_dim,
            "action_dim": self.action_dim,
            "layers": [
                {"weight": layer.weight, "bias": layer.bias, "activation": layer.activation}
                for layer in self.layers
            ],
            "observation_mean": self.observation_mean,
            "observation_var": self.observation_var,
            "observation_epsilon": self.observation_epsilon,
            "observation_clip": self.observation_clip,
            "action_low": list(self.action_low),
            "action_high": list(self.action_high),
            "log_std": self.log_std,
            "algorithm": self.algorithm,
            "training": self.training,
            "evaluation": self.evaluation,
        }

    @classmethod
    def from_json_dict(cls, data: Mapping[str, Any]) -> MlpExpertConfig:
        """Parse a dict written by :meth:`to_json_dict`.

        Nothing is converted silently: a count must be an integer, a bound a number, a name a
        string (or ``null`` where the field allows it).

        Raises:
            TypeError: a field has the wrong JSON type (or ``data`` is not a mapping).
            ValueError: another format version, a missing field or a bad value.
        """
        owner = "expert config"
        if not isinstance(data, Mapping):
            raise TypeError(f"{owner}: expected a JSON object, got {type(data).__name__}")
        if data.get("format_version") != EXPERT_FORMAT_VERSION:
            raise ValueError(f"unsupported expert format version {data.get('format_version')!r}")
        missing = sorted(_REQUIRED_FIELDS - set(data))
        if missing:
            raise ValueError(f"{owner}: missing fields {missing}")

        def name(key: str, value: Any, *, optional: bool = False) -> str | None:
            if (value is None and optional) or isinstance(value, str):
                return value
            kind = "a string or null" if optional else "a string"
            raise TypeError(f"{owner}: {key} must be {kind}, got {value!r}")

        def mapping(key: str, value: Any) -> Mapping[str, Any]:
            if not isinstance(value, Mapping):
                raise TypeError(f"{owner}: {key} must be a JSON object, got {value!r}")
            return value

        def numbers(key: str, value: Any) -> tuple[float, ...]:
            if not isinstance(value, list):
                raise TypeError(f"{owner}: {key} must be a list of numbers, got {value!r}")
            return tuple(check_number(owner, key, v, finite=False) for v in value)

        layers = data["layers"]
        if not isinstance(layers, list) or not all(isinstance(v, Mapping) for v in layers):
            raise TypeError(f"{owner}: layers must be a list of JSON objects, got {layers!r}")
        params = mapping("context_params", data["context_params"])
        return cls(
            domain=name("domain", data["domain"]),
            context_id=name("context_id", data["context_id"]),
            context_label=name("context_label", data["context_label"], optional=True),
            context_params={
                name("context_params", k): check_number(owner, f"context_params[{k!r}]", v)
                for k, v in params.items()
            },
            physics=name("physics", data["physics"]),
            observation_dim=check_int(owner, "observation_dim", data["observation_dim"], minimum=1),
            action_dim=check_int(owner, "action_dim", data["action_dim"], minimum=1),
            layers=tuple(
                ExpertLayerConfig(
                    weight=name("layer weight", layer.get("weight")),
                    bias=name("layer bias", layer.get("bias"), optional=True),
                    activation=name("layer activation", layer.get("activation")),
                )
                for layer in layers
            ),
            observation_mean=name("observation_mean", data["observation_mean"], optional=True),
            observation_var=name("observation_var", data["observation_var"], optional=True),
            observation_epsilon=check_number(
                owner, "observation_epsilon", data["observation_epsilon"], minimum=0.0
            ),
            observation_clip=check_number(
                owner, "observation_clip", data["observation_clip"], positive=True, finite=False
            ),
            action_low=numbers("action_low", data["action_low"]),
            action_high=numbers("action_high", data["action_high"]),
            log_std=name("log_std", data["log_std"], optional=True),
            algorithm=name("algorithm", data["algorithm"]),
            training=dict(mapping("training", data.get("training", {}))),
            evaluation=dict(mapping("evaluation", data.get("evaluation", {}))),
        )

    @property
    def context(self) -> Context:
        """The training context."""
        return Context.from_mapping(self.domain, self.context_params, label=self.context_label)


class MlpExpert:
    """A trained expert of one context: `B x O` observations -> `B x A` actions.

    Attributes:
        context: the context it was trained on.
        physics: physics mode of its training envs.
        config: the full :class:`MlpExpertConfig`.
        stochastic: whether it samples actions.
        time_feature: whether it expects (and drops) a trailing time-feature column.
    """

    def __init__(
        self,
        config: MlpExpertConfig,
        tensors: Mapping[str, np.ndarray],
        *,
        stochastic: bool = False,
        seed: int | None = None,
        action_std: float | Sequence[float] | None = None,
        clip_actions: bool = True,
        time_feature: bool = False,
    ) -> None:
        self.config = config
        self.context = config.context
        self.physics = config.physics
        self.stochastic = bool(stochastic)
        self.time_feature = bool(time_feature)
        self.clip_actions = bool(clip_actions)
        self._layers = []
        width = config.observation_dim
        for layer in config.layers:
            weight = self._tensor(tensors, layer.weight, np.float32)
            if weight.ndim != 2 or weight.shape[1] != width:
                raise ValueError(f"expert layer {layer.weight}: shape {weight.shape} after {width}")
            bias = None if layer.bias is None else self._tensor(tensors, layer.bias, np.float32)
            if bias is not None and bias.shape != (weight.shape[0],):
                raise ValueError(f"expert layer {layer.bias}: shape {bias.shape}")
            self._layers.append((weight.T.copy(), bias, _ACTIVATIONS[layer.activation]))
            width = weight.shape[0]
        if width != config.action_dim:
            raise ValueError(f"expert output width {width} != action_dim {config.action_dim}")
        self._mean = self._var = None
        if config.observation_mean is not None:
            self._mean = self._tensor(tensors, config.observation_mean, np.float64)
            self._var = self._tensor(tensors, config.observation_var, np.float64)
        self._low = np.asarray(config.action_low, dtype=np.float32)
        self._high = np.asarray(config.action_high, dtype=np.float32)
        self._std = None
        self._rng = None
        if self.stochastic:
            if action_std is not None:
                std = np.broadcast_to(
                    np.asarray(action_std, dtype=np.float64), (config.action_dim,)
                )
            elif config.log_std is not None:
                std = np.exp(self._tensor(tensors, config.log_std, np.float64))
            else:
                raise ValueError(
                    f"the {config.algorithm} expert of {config.context_id} has no learned action "
                    "std; pass action_std= for stochastic actions"
                )
            if not np.all(np.isfinite(std)) or np.any(std < 0):
                raise ValueError(f"action_std must be finite and non-negative, got {std}")
            self._std = std.copy()
            self._rng = np.random.default_rng(seed)
        elif action_std is not None or seed is not None:
            raise ValueError("action_std and seed apply to stochastic experts only")

    @staticmethod
    def _tensor(tensors: Mapping[str, np.ndarray], name: str, dtype: type) -> np.ndarray:
        try:
            value = tensors[name]
        except KeyError:
            raise ValueError(f"expert weights lack tensor {name!r}") from None
        return np.asarray(value, dtype=dtype)

    @property
    def observation_dim(self) -> int:
        """`O` the expert accepts (one more than the policy reads with the time feature)."""
        return self.config.observation_dim + int(self.time_feature)

    @property
    def action_dim(self) -> int:
        """`A`."""
        return self.config.action_dim

    def mean_actions(self, observations: np.ndarray) -> np.ndarray:
        """The policy's unclipped mean action `B x A` (float32 MLP, as SB3), as float64."""
        obs = np.asarray(observations, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != self.observation_dim:
            raise ValueError(
                f"expert of {self.config.context_id}: observations must be B x "
                f"{self.observation_dim}, got shape {obs.shape}"
            )
        if not np.isfinite(obs).all():
            raise ValueError("expert observations contain NaN or inf")
        if self.time_feature:
            obs = obs[:, :-1]
        if self._mean is not None:
            clip = self.config.observation_clip
            eps = self.config.observation_epsilon
            obs = np.clip((obs - self._mean) / np.sqrt(self._var + eps), -clip, clip)
        # Rows as a stack of 1 x O matrices: NumPy then multiplies each row on its own, so a
        # row's action does not depend on the batch it is in (a B x O matmul lets BLAS pick
        # batch-size-dependent float32 summation orders, and 1e-7 differences grow over an
        # episode of contact dynamics). It is also faster than the 2-D product for B >= 10.
        x = obs.astype(np.float32)[:, None, :]
        for weight, bias, activation in self._layers:
            x = x @ weight
            if bias is not None:
                x = x + bias
            x = activation(x)
        return x[:, 0, :].astype(np.float64)

    def __call__(self, observations: np.ndarray, *, step: int) -> np.ndarray:
        """Actions `B x A` for observations `B x O` (``step`` is unused: stationary policy)."""
        if isinstance(step, bool) or not isinstance(step, int | np.integer) or step < 0:
            raise ValueError(f"step must be a non-negative int, got {step!r}")
        actions = self.mean_actions(observations)
        if self.stochastic:
            actions = actions + self._std * self._rng.standard_normal(actions.shape)
        if self.clip_actions:
            # SB3 clips float32 actions; clipping the float64 value to float32 bounds agrees.
            actions = np.clip(actions, self._low, self._high)
        return actions


def load_expert(
    path: str | os.PathLike,
    *,
    stochastic: bool = False,
    seed: int | None = None,
    action_std: float | Sequence[float] | None = None,
    clip_actions: bool = True,
    time_feature: bool = False,
) -> MlpExpert:
    """Load an expert from its JSON config (the ``.safetensors`` file lies next to it).

    Args:
        path: the ``.json`` file (or the ``.safetensors`` one).
        stochastic: sample Gaussian actions instead of the deterministic mean.
        seed: seed of the sampling generator (stochastic only).
        action_std: noise std for stochastic actions, overriding the learned one (required for
            experts without a learned std).
        clip_actions: clip actions to the action bounds (SB3's convention; MuJoCo also clamps
            ``ctrl``, but the control cost sees the unclipped action).
        time_feature: observations carry a trailing time-feature column, which is dropped.

    Raises:
        envs.errors.LoadError: a file is missing or damaged: the JSON is invalid or not an
            expert config of this version (missing fields, wrong types or values), the weights
            are not a readable safetensors file, or their names, dtypes, shapes or values
            (NaN, inf) do not fit the config. The message names the file and what is wrong.
        ValueError: the keyword arguments do not fit the expert (``action_std`` for a
            deterministic one, a stochastic one without a std).
    """
    path = Path(path)
    json_path = path.with_suffix(".json")
    weights_path = path.with_suffix(".safetensors")
    for needed in (json_path, weights_path):
        if not needed.is_file():
            raise LoadError(
                "load_expert",
                needed,
                f"is missing (no such file; an expert needs {json_path.name} and "
                f"{weights_path.name})",
            )
    config = _read_expert_config(json_path)
    try:
        tensors = load_file(weights_path)
    except (SafetensorError, OSError, ValueError, TypeError, KeyError) as err:
        raise LoadError(
            "load_expert",
            weights_path,
            f"is not a readable safetensors file ({type(err).__name__}: {err})",
        ) from err
    _check_expert_tensors(weights_path, config, tensors)
    try:
        MlpExpert(config, tensors)  # the layer shapes and the context against the config
    except (ValueError, TypeError, KeyError) as err:
        raise LoadError(
            "load_expert", weights_path, f"does not fit its config {json_path.name} ({err})"
        ) from err
    return MlpExpert(
        config,
        tensors,
        stochastic=stochastic,
        seed=seed,
        action_std=action_std,
        clip_actions=clip_actions,
        time_feature=time_feature,
    )


_REQUIRED_FIELDS = frozenset(
    f.name for f in dataclasses.fields(MlpExpertConfig) if f.name not in ("training", "evaluation")
) | {"format_version"}


def _read_expert_config(json_path: Path) -> MlpExpertConfig:
    """The config in ``json_path``, any damage as a :class:`~envs.errors.LoadError`."""
    try:
        data = json.loads(json_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise LoadError("load_expert", json_path, f"is not valid JSON ({err})") from err
    try:
        return MlpExpertConfig.from_json_dict(data)
    except (TypeError, ValueError) as err:
        raise LoadError("load_expert", json_path, f"is not a valid expert config ({err})") from err


def _check_expert_tensors(
    weights_path: Path, config: MlpExpertConfig, tensors: Mapping[str, np.ndarray]
) -> None:
    """The weights hold exactly the tensors the config names, floating-point and finite, and
    the normalisation and log-std vectors have their dimension (the layers are checked by
    :class:`MlpExpert`)."""
    vectors = {
        config.observation_mean: config.observation_dim,
        config.observation_var: config.observation_dim,
        config.log_std: config.action_dim,
    }
    named = {layer.weight for layer in config.layers} | {layer.bias for layer in config.layers}
    named = (named | set(vectors)) - {None}
    if set(tensors) != named:
        raise LoadError(
            "load_expert",
            weights_path,
            f"holds the tensors {sorted(tensors)}, its config names {sorted(named)}",
        )
    for tensor_name, value in tensors.items():
        if value.dtype.kind != "f":
            problem = f"holds {tensor_name} as {value.dtype}, not floating-point"
            raise LoadError("load_expert", weights_path, problem)
        if not np.isfinite(value).all():
            raise LoadError("load_expert", weights_path, f"holds NaN or inf in {tensor_name}")
    for tensor_name, size in vectors.items():
        if tensor_name is not None and tensors[tensor_name].shape != (size,):
            raise LoadError(
                "load_expert",
                weights_path,
                f"holds {tensor_name} of shape {tensors[tensor_name].shape}, expected ({size},)",
            )


def list_expert_paths(domain: str, directory: str | os.PathLike | None = None) -> list[Path]:
    """The JSON configs of the committed experts of ``domain``, sorted by context label."""
    folder = expert_directory(domain) if directory is None else Path(directory)
    paths = [p for p in folder.glob("context-*.json") if p.with_suffix(".safetensors").is_file()]

    def label_key(p: Path) -> tuple[int, str]:
        label = p.stem.removeprefix("context-")
        return (int(label), label) if label.isdigit() else (1 << 30, label)

    return sorted(paths, key=label_key)


def find_expert_path(
    domain: str, context: Context, directory: str | os.PathLike | None = None
) -> Path:
    """The JSON config of the expert trained on ``context`` (matched by :attr:`Context.id`)."""
    available = []
    for path in list_expert_paths(domain, directory):
        context_id = _read_expert_config(path).context_id
        if context_id == context.id:
            return path
        available.append(path.stem)
    raise ValueError(
        f"no committed {domain} expert for context {context}; available: "
        f"{', '.join(available) or 'none'} (train more with scripts/train_experts.py)"
    )


def save_expert(
    config: MlpExpertConfig, tensors: Mapping[str, np.ndarray], path: str | os.PathLike
) -> Path:
    """Write ``<path>.safetensors`` then ``<path>.json`` atomically; returns the JSON path.

    The JSON goes last, so a reader that sees it also sees complete weights.
    """
    path = Path(path)
    arrays = {name: np.ascontiguousarray(value) for name, value in tensors.items()}
    MlpExpert(config, arrays)  # validates shapes and names before anything is written
    atomic_write(path.with_suffix(".safetensors"), lambda tmp: save_file(arrays, tmp))
    text = json.dumps(config.to_json_dict(), indent=2, sort_keys=False) + "\n"
    atomic_write_text(path.with_suffix(".json"), text)
    return path.with_suffix(".json")
