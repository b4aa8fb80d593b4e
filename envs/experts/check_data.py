"""Open-loop check data of the committed experts: recorded observations and the network's actions.

A closed-loop return of contact dynamics with a float32 MLP in the loop is reproducible on one
machine but not across CPUs: another CPU's BLAS or vectorised kernels round a sum differently
and the episode diverges from there. What does carry across machines is the network on fixed
inputs. So each expert ``context-<label>.json`` has a ``context-<label>.check.npz`` beside it
(no pickle; ``numpy.savez_compressed`` of two arrays) with

* ``observations`` (`N x O`, float64): the observations of one deterministic episode of the
  expert on its own context, from reset seed :data:`CHECK_SEED` (the seed of the check episode
  in the expert's JSON), every step of the first :data:`CHECK_STEPS` and every
  :data:`LATER_EVERY`-th of the rest up to step :data:`EPISODE_STEPS`, so that both the start
  and the steady gait are covered;
* ``mean_actions`` (`N x A`, float32): :meth:`envs.experts.MlpExpert.mean_actions` on them (the
  unclipped network output, which is float32 arithmetic, so float32 stores it exactly).

The tests compare the network's actions on these observations with the recorded ones to a
float32 tolerance (``tests/envs/test_experts.py``). ``scripts/train_experts.py`` records the file
when it exports an expert; to record it again for every committed expert (after changing an
expert's weights, or this file's layout)::

    OMP_NUM_THREADS=1 .venv/bin/python -c \
        "from envs.experts.check_data import record_committed_check_data as r; r()"
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from checks import check_int, check_seed
from envs.atomic import atomic_write
from envs.domains import get_domain
from envs.errors import LoadError
from envs.experts import MlpExpert, list_expert_paths, load_expert

__all__ = [
    "CHECK_SEED",
    "CHECK_STEPS",
    "EPISODE_STEPS",
    "LATER_EVERY",
    "ExpertCheckData",
    "check_data_path",
    "closed_loop_returns",
    "load_check_data",
    "measure_return_spread",
    "record_check_data",
    "record_committed_check_data",
]

CHECK_SEED = 12_345
CHECK_STEPS = 100
EPISODE_STEPS = 1000
LATER_EVERY = 10
_ARRAYS = {"observations": np.float64, "mean_actions": np.float32}


@dataclass(frozen=True)
class ExpertCheckData:
    """Recorded inputs and outputs of one expert's network.

    Attributes:
        observations: `N x O` observations (float64), as the env returned them.
        mean_actions: `N x A` unclipped network outputs on them (float32).
    """

    observations: np.ndarray
    mean_actions: np.ndarray


def check_data_path(expert_path: str | os.PathLike) -> Path:
    """``context-<label>.check.npz`` beside the expert's ``context-<label>.json``."""
    path = Path(expert_path)
    return path.with_name(f"{path.stem}.check.npz")


def _recorded_steps() -> np.ndarray:
    return np.concatenate(
        [np.arange(CHECK_STEPS), np.arange(CHECK_STEPS, EPISODE_STEPS, LATER_EVERY)]
    )


def _run_episodes(
    expert: MlpExpert, seeds: Sequence[int], num_steps: int, record_steps: Sequence[int] = ()
) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic episodes of ``expert`` on its own context, one per reset seed, batched.

    Returns the returns (`len(seeds)`) and the observations at ``record_steps`` (`len(seeds) *
    len(record_steps) x O`, episode by episode).
    """
    domain = get_domain(expert.config.domain, physics=expert.physics)
    context = domain.family.resolve(expert.context)
    batched = domain.make_batched_env([context] * len(seeds), horizon=num_steps)
    obs = batched.reset(list(seeds))
    wanted = set(record_steps)
    rows, total = [], np.zeros(len(seeds))
    for t in range(num_steps):
        if t in wanted:
            rows.append(obs.copy())
        obs, rewards, _, _ = batched.step(expert(obs, step=t))
        total += rewards
    width = expert.observation_dim
    recorded = np.stack(rows, axis=1).reshape(-1, width) if rows else np.zeros((0, width))
    return total, recorded


def closed_loop_returns(
    expert_path: str | os.PathLike, seeds: Sequence[int], *, num_steps: int = EPISODE_STEPS
) -> np.ndarray:
    """Returns of the expert's deterministic episodes on its own context, one per reset seed.

    With the seeds and length of ``evaluation["own_context"]`` in the expert's JSON these are the
    episodes of its recorded score; on another CPU they diverge from the recorded ones (see the
    module docstring), so only their statistics compare.
    """
    check_int("closed_loop_returns", "num_steps", num_steps, minimum=1)
    seeds = [check_seed(seed, "closed_loop_returns") for seed in seeds]
    if not seeds:
        raise ValueError("closed_loop_returns: seeds must not be empty")
    returns, _ = _run_episodes(load_expert(expert_path), seeds, num_steps)
    return returns


def measure_return_spread(
    seeds: Sequence[int], domains: Sequence[str] = ("HalfCheetah", "Swimmer")
) -> list[dict[str, float | int | str]]:
    """Spread of every committed expert's returns over the deterministic episodes of ``seeds``.

    A row per expert: the mean and std of the returns, how many episodes fell (a return below
    half the recorded own-context mean: the HalfCheetah flips over now and then) and the mean and
    relative std of the others. The bands of ``tests/envs/test_experts.py`` rest on it.
    """
    rows = []
    for domain in domains:
        for path in list_expert_paths(domain):
            recorded = load_expert(path).config.evaluation["own_context"]["mean_return"]
            returns = closed_loop_returns(path, seeds)
            fell = returns < 0.5 * recorded
            upright = returns[~fell]
            rows.append(
                {
                    "expert": f"{domain}/{path.stem}",
                    "recorded_mean": float(recorded),
                    "mean": float(returns.mean()),
                    "std": float(returns.std()),
                    "num_episodes": len(returns),
                    "num_fallen": int(fell.sum()),
                    "upright_mean": float(upright.mean()) if upright.size else float("nan"),
                    "upright_relative_std": (
                        float(upright.std() / upright.mean()) if upright.size else float("nan")
                    ),
                }
            )
    return rows


def record_check_data(expert_path: str | os.PathLike) -> Path:
    """Run the expert's check-seed episode and write its check data; returns the ``.npz`` path.

    Args:
        expert_path: the expert's ``.json`` (its ``.safetensors`` lies beside it).
    """
    expert = load_expert(expert_path)
    _, observations = _run_episodes(expert, [CHECK_SEED], EPISODE_STEPS, _recorded_steps())
    arrays = {
        "observations": observations,
        "mean_actions": expert.mean_actions(observations).astype(np.float32),
    }

    def write(tmp: str) -> None:
        with open(tmp, "wb") as fh:  # a file object: savez would append ".npz" to a name
            np.savez_compressed(fh, **arrays)

    return atomic_write(check_data_path(expert_path), write)


def record_committed_check_data(
    domains: tuple[str, ...] = ("HalfCheetah", "Swimmer"),
) -> list[Path]:
    """:func:`record_check_data` for every committed expert of ``domains``."""
    return [record_check_data(path) for domain in domains for path in list_expert_paths(domain)]


def load_check_data(expert_path: str | os.PathLike) -> ExpertCheckData:
    """Read the check data of the expert at ``expert_path`` (never unpickles).

    Raises:
        envs.errors.LoadError: the file is missing or damaged, or its arrays do not fit the
            expert's dimensions; the message names the file (a ``ValueError``).
    """
    expert_path = Path(expert_path)
    path = check_data_path(expert_path)
    config = load_expert(expert_path).config

    def refuse(problem: str) -> LoadError:
        return LoadError("load_check_data", path, problem)

    names: list[str] | None = None
    try:
        # The file is opened here: numpy leaves its own handle open when the zip is damaged.
        with open(path, "rb") as fh:
            archive = np.load(fh, allow_pickle=False)
            if isinstance(archive, np.lib.npyio.NpzFile):
                with archive:
                    names = sorted(archive.files)
                    arrays = {name: archive[name] for name in _ARRAYS if name in names}
    except FileNotFoundError:
        raise refuse("is missing (record it: envs.experts.check_data.record_check_data)") from None
    except (OSError, EOFError, ValueError, zipfile.BadZipFile) as err:
        # ValueError: numpy refusing pickled data or a truncated member.
        raise refuse(f"is not a readable .npz archive ({err})") from err
    if names is None:
        raise refuse("holds a single array, not an .npz archive")
    if names != sorted(_ARRAYS):
        raise refuse(f"holds {names}, not {sorted(_ARRAYS)}")
    for name, dtype in _ARRAYS.items():
        if arrays[name].dtype != dtype or arrays[name].ndim != 2:
            raise refuse(f"{name}: want a 2-D {np.dtype(dtype)} array")
    observations, mean_actions = arrays["observations"], arrays["mean_actions"]
    expected = (len(_recorded_steps()), config.observation_dim)
    if observations.shape != expected or mean_actions.shape != (expected[0], config.action_dim):
        raise refuse(
            f"shapes {observations.shape} and {mean_actions.shape} do not fit the expert "
            f"({expected[0]} rows, {config.observation_dim} -> {config.action_dim})"
        )
    if not (np.isfinite(observations).all() and np.isfinite(mean_actions).all()):
        raise refuse("contains NaN or inf")
    return ExpertCheckData(observations=observations, mean_actions=mean_actions)
