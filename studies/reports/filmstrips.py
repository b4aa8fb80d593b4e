"""Filmstrips in a report: a policy's frames in a trained and an untrained context, each above its
sigma_t trace, the smoothed trace the detector compares, and the threshold c * Omega.

A study writes a ``filmstrip.npz`` artifact per chosen trial (the uncertainty-versus-reward study:
:func:`studies.uncertainty_reward.trial.record_filmstrips`); this module finds them in a run
directory and draws them. Artifacts are read with ``allow_pickle=False``; one that is damaged or
lacks a field becomes a note in the report instead of an error.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure as MatplotlibFigure

from studies.reports.model import Figure

__all__ = [
    "ROLE_TITLES",
    "FilmstripArtifact",
    "draw_filmstrip",
    "find_filmstrips",
    "pick_filmstrip",
]

ARTIFACT_NAME = "filmstrip.npz"
ROLES = ("trained", "untrained")
ROLE_TITLES = {"trained": "training context", "untrained": "untrained context"}
_PER_ROLE = ("context", "frames", "frame_steps", "sigma", "smoothed", "fire_step", "threshold")


@dataclass(frozen=True)
class FilmstripArtifact:
    """One trial's filmstrip artifact.

    Attributes:
        key: the trial's key (``domain``, ``family``, ...).
        arrays: the artifact's arrays by name (``trained_frames``, ``untrained_sigma``, ...).
    """

    key: dict[str, Any]
    arrays: dict[str, np.ndarray]


def find_filmstrips(run_path: Path | str) -> tuple[list[FilmstripArtifact], list[str]]:
    """Every trial's filmstrip under ``run_path/trials``, sorted by trial directory.

    Returns:
        ``(artifacts, problems)``: the artifacts that read back whole, and one line per artifact
        that did not (named by its trial directory).
    """
    found, problems = [], []
    for path in sorted(Path(run_path, "trials").glob(f"*/*/artifacts/{ARTIFACT_NAME}")):
        trial_dir = path.parent.parent
        try:
            key = json.loads((trial_dir / "trial.json").read_text())["key"]
            with np.load(path, allow_pickle=False) as data:
                arrays = {name: data[name] for name in data.files}
        except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as err:
            problems.append(f"{trial_dir.name}: unreadable {ARTIFACT_NAME} ({err})")
            continue
        missing = [f"{r}_{n}" for r in ROLES for n in _PER_ROLE if f"{r}_{n}" not in arrays]
        if missing:
            problems.append(f"{trial_dir.name}: {ARTIFACT_NAME} lacks {', '.join(missing)}")
            continue
        found.append(FilmstripArtifact(key=key, arrays=arrays))
    return found, problems


def draw_filmstrip(name: str, title: str, artifact: FilmstripArtifact, caption: str) -> Figure:
    """Both episodes of ``artifact``: a row of frames over its trace, trained context first.

    Each trace shows sigma_t (thin), the smoothed sigma_t the detector compares (thick), the
    threshold (dashed), the step where the detector would fire (a red cross) and, as grey
    ticks, the steps the frames above show.
    """
    arrays = artifact.arrays
    num_frames = max(len(arrays[f"{role}_frame_steps"]) for role in ROLES)
    # Subfigures (one per episode) need the figure itself, not new_figure's axes grid.
    figure = MatplotlibFigure(figsize=(1.55 * num_frames + 0.6, 6.2), layout="constrained")
    rows = figure.subfigures(len(ROLES), 1)
    for row, role in zip(np.atleast_1d(rows), ROLES, strict=True):
        _draw_role(row, arrays, role, num_frames)
    figure.suptitle(title, fontsize="medium")
    return Figure(name, figure, caption)


def _draw_role(subfigure: Any, arrays: dict[str, np.ndarray], role: str, width: int) -> None:
    frames = arrays[f"{role}_frames"]
    steps = arrays[f"{role}_frame_steps"]
    sigma = np.asarray(arrays[f"{role}_sigma"], dtype=float)
    smoothed = np.asarray(arrays[f"{role}_smoothed"], dtype=float)[: len(sigma)]
    threshold = float(arrays[f"{role}_threshold"])
    fire = int(arrays[f"{role}_fire_step"])
    context = str(arrays[f"{role}_context"])
    grid = subfigure.add_gridspec(2, width, height_ratios=(1.0, 1.1))
    for i in range(len(frames)):
        ax = subfigure.add_subplot(grid[0, i])
        ax.imshow(frames[i], interpolation="nearest")
        ax.set_axis_off()
        ax.set_title(f"t = {int(steps[i])}", fontsize="x-small")
    trace = subfigure.add_subplot(grid[1, :])
    t = np.arange(len(sigma))
    trace.plot(t, sigma, color="#9ecae1", lw=0.8, label="sigma_t")
    trace.plot(t, smoothed, color="#08519c", lw=1.6, label="smoothed sigma_t")
    trace.axhline(threshold, color="#d62728", ls="--", lw=1.0, label="threshold c * Omega")
    t_start = int(arrays["t_start"]) if "t_start" in arrays else 0
    if t_start > 0:
        trace.axvline(t_start - 1, color="#636363", ls=":", lw=0.8, label="t_start")
    if fire >= 0 and fire < len(smoothed):
        trace.plot([fire], [smoothed[fire]], "x", color="#d62728", ms=9, mew=2, label="fires")
    for step in steps:
        trace.axvline(int(step), color="#bdbdbd", lw=0.6, zorder=0)
    positive = np.concatenate([sigma[sigma > 0], smoothed[smoothed > 0], [threshold]])
    if positive.size and positive.max() / max(positive.min(), 1e-300) > 50:
        trace.set_yscale("log")
    trace.set_xlabel("step t", fontsize="small")
    trace.set_ylabel("sigma_t", fontsize="small")
    trace.tick_params(labelsize="x-small")
    trace.legend(fontsize="xx-small", loc="upper left", ncols=5)
    verdict = f"fires at t = {fire}" if fire >= 0 else "never fires"
    subfigure.suptitle(
        f"{ROLE_TITLES[role]} {context}: reward {np.sum(arrays[f'{role}_rewards']):.4g}, "
        f"detector {verdict}",
        fontsize="small",
    )


def pick_filmstrip(
    artifacts: Sequence[FilmstripArtifact], domain: str, families: Sequence[str]
) -> FilmstripArtifact | None:
    """The first of ``families`` (in that order) with a filmstrip on ``domain``."""
    for family in families:
        for artifact in artifacts:
            if artifact.key.get("domain") == domain and artifact.key.get("family") == family:
                return artifact
    return None
