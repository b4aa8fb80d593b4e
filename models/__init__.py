"""Probabilistic policies behind one predictive-distribution contract."""

from models.bbb import BBBConfig, BBBPolicy, bbb_paper_config
from models.ensemble import DeepEnsembleConfig, DeepEnsemblePolicy
from models.gp import ExactGPConfig, ExactGPPolicy, SparseGPConfig, SparseGPPolicy
from models.mc_dropout import MCDropoutConfig, MCDropoutPolicy
from models.policy import NotFittedError, Policy
from models.predictive import PredictiveDistribution
from models.protocol import Controller, PredictivePolicy
from models.seeding import seed_everything
from models.thakur2019 import Thakur2019Config, Thakur2019Policy

__all__ = [
    "BBBConfig",
    "BBBPolicy",
    "Controller",
    "DeepEnsembleConfig",
    "DeepEnsemblePolicy",
    "ExactGPConfig",
    "ExactGPPolicy",
    "MCDropoutConfig",
    "MCDropoutPolicy",
    "NotFittedError",
    "Policy",
    "PredictiveDistribution",
    "PredictivePolicy",
    "SparseGPConfig",
    "SparseGPPolicy",
    "Thakur2019Config",
    "Thakur2019Policy",
    "bbb_paper_config",
    "seed_everything",
]
