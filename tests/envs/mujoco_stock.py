"""Reference MuJoCo models built independently of the code under test (shared by the tests)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import gymnasium as gym
import mujoco

ASSETS = Path(gym.__file__).resolve().parent / "envs" / "mujoco" / "assets"
HALF_CHEETAH_BODIES = {"torso_mass": "torso", "bthigh_mass": "bthigh", "bshin_mass": "bshin",
                       "fthigh_mass": "fthigh"}  # fmt: skip

# Gymnasium's checker warns about the infinite bounds of these observation spaces. Unbounded is
# the truth for MuJoCo positions and velocities (the stock v5 envs declare the same bounds and
# Gymnasium's own env tests ignore exactly these two messages); inventing finite bounds would be
# wrong, so only these two messages are ignored.
INFINITE_BOUNDS = "ignore:.*Box observation space (minimum|maximum) value is -?infinity"


def stock_half_cheetah() -> mujoco.MjModel:
    """The stock model as MuJoCo recommends instead of the deprecated settotalmass attribute.

    Independent of the code under test: parse without the attribute, then ``mj_setTotalmass``
    and ``mj_setConst`` (which recomputes the constants derived from the masses).
    """
    root = ET.fromstring((ASSETS / "half_cheetah.xml").read_text())
    compiler = root.find("compiler")
    total = float(compiler.attrib.pop("settotalmass"))
    model = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    mujoco.mj_setTotalmass(model, total)
    mujoco.mj_setConst(model, mujoco.MjData(model))
    return model


def stock_swimmer() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(ASSETS / "swimmer.xml"))


def capsule_mass(length: float, radius: float = 0.1, density: float = 1000.0) -> float:
    """MuJoCo's capsule volume: a cylinder plus a sphere."""
    return density * (math.pi * radius**2 * length + 4.0 / 3.0 * math.pi * radius**3)
