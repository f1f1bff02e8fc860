"""Payload-scheduled controllers for FlexArm-v1, all stable-baselines3 predictors.

``controllers.make(spec, dt=env.dt)`` with ``spec`` one of :func:`available`:
``open_loop``, ``fixed``, ``oracle`` and ``adaptive:<estimator>``; :func:`register` adds
families (e.g. ``rl:PATH``). See :mod:`controllers.two_loop` for the controller and
:mod:`controllers.design` / :mod:`controllers.schedule` for its gains.
"""

from controllers.design import DesignParams, closed_loop_matrix, design_gain, spectral_radius, tip_model
from controllers.oracle_info import OracleInfo
from controllers.registry import Predictor, available, make, parse, register
from controllers.schedule import DEFAULT_GRID, GainSchedule
from controllers.two_loop import PAYLOAD_SOURCES, TwoLoopController, TwoLoopParams

__all__ = [
    "DEFAULT_GRID",
    "PAYLOAD_SOURCES",
    "DesignParams",
    "GainSchedule",
    "OracleInfo",
    "Predictor",
    "TwoLoopController",
    "TwoLoopParams",
    "available",
    "closed_loop_matrix",
    "design_gain",
    "make",
    "parse",
    "register",
    "spectral_radius",
    "tip_model",
]
