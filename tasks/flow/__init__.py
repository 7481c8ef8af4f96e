"""Optical flow and event lifetime on event streams (thesis ch. 3; Mueggler et al., ICRA 2015).

Baselines (numba, one event at a time, state kept between chunks): ``PlaneFit`` / ``planefit_flow`` (local
plane fitting with lifetime, RANSAC, regulariser, edge thinning), ``Benosman`` (Benosman et al. 2014),
``LucasKanade`` (event-based Lucas-Kanade). The spiking network: ``SpikingFlow`` / ``spiking_flow`` and its
network ``build_network`` (Conv2d, Delay, IF only: time-difference encoders, n^2 - 1 directions x S speed
bands). Every estimator's ``process(chunk)`` returns ``FLOW_DTYPE`` rows (vx, vy px/s, lifetime s, cuts).
``render_lifetime`` draws the lifetime edge image; ``evaluate`` is the harness (rows as dicts), ``metrics``
the measures, ``imu`` the gyro ground truth for real recordings. docs/flow.md has the details.
"""
from .base import FLOW_DTYPE, FlowEstimator, apply_thinning, empty_flow, has_flow
from .benosman import Benosman, BenosmanParams, benosman_flow
from .harness import METHODS, evaluate, format_table, make_estimator
from .lifetime import lifetime_figure, render_lifetime, window_frame
from .lucas_kanade import LucasKanade, LucasKanadeParams, lk_flow
from .metrics import flow_errors, flow_scores, lifetime_scores, truth_mask
from .planefit import PlaneFit, PlaneFitParams, planefit_flow
from .spiking import SpikingFlow, SpikingFlowParams, build_network, default_thresholds, spiking_flow

__all__ = ["FLOW_DTYPE", "FlowEstimator", "apply_thinning", "empty_flow", "has_flow",
           "PlaneFit", "PlaneFitParams", "planefit_flow", "Benosman", "BenosmanParams", "benosman_flow",
           "LucasKanade", "LucasKanadeParams", "lk_flow", "SpikingFlow", "SpikingFlowParams", "build_network",
           "spiking_flow", "default_thresholds", "METHODS", "evaluate", "format_table", "make_estimator", "render_lifetime",
           "lifetime_figure", "window_frame", "flow_errors", "flow_scores", "lifetime_scores", "truth_mask"]
