"""Dodging a thrown ball (Mueggler et al., ECMR 2015): the world of ``mahowald/BallDodge-v0`` and the
perception and decision that run in it.

World: ``rig`` (the stereo DVS128 pair: intrinsics, baseline, projection, triangulation), ``throws`` (the
seeded throw distribution and its exact closest approach), ``quadrotor`` (point mass with thrust limits
and lag; discrete dodges), ``sensor`` (both cameras rendered and simulated by ``encoders.simulator``),
``usb`` (packet timing). The environment itself is ``tasks.envs.ball_dodge``. See docs/tasks.md.
"""
from .quadrotor import DODGE_NAMES, DODGES, QuadParams, QuadState
from .rig import CAMERAS, StereoRig
from .throws import Throw, ThrowParams, closest_approach, sample_throws
from .usb import UsbLink, UsbParams

__all__ = ["StereoRig", "CAMERAS", "Throw", "ThrowParams", "closest_approach", "sample_throws", "QuadParams",
           "QuadState", "DODGES", "DODGE_NAMES", "UsbParams", "UsbLink"]
