"""Detection of the intruder in the image (issue 13): detectors, the detections file, AOT-style metrics,
the encounter suite and ``vsaa detect`` / ``vsaa benchmark``."""

from .base import Candidate, Detector, FrameContext, FrameDetections
from .registry import METHODS, make_detector

__all__ = ["METHODS", "Candidate", "Detector", "FrameContext", "FrameDetections", "make_detector"]
