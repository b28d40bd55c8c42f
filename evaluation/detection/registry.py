"""Detector names for the command line and the benchmark."""

from __future__ import annotations

import dataclasses

from .baseline import BaselineDetector, BaselineOptions
from .cmo_hmm import CmoHmmDetector, CmoHmmOptions
from .confirm import ConfirmedDetector, ConfirmOptions
from .sense import SenseDetector, SenseOptions
from .stabilised import StabilisedDetector, StabilisedOptions
from .sztaki import SztakiDetector, SztakiOptions
from .terrain_change import TerrainChangeDetector, TerrainChangeOptions

__all__ = ["METHODS", "make_detector", "options_class"]

METHODS = {
    "baseline": (BaselineDetector, BaselineOptions),
    "sztaki": (SztakiDetector, SztakiOptions),
    "cmo_hmm": (CmoHmmDetector, CmoHmmOptions),
    "cmo_viterbi": (CmoHmmDetector, CmoHmmOptions),
    "stabilised": (StabilisedDetector, StabilisedOptions),
    # below the horizon: whitened change against a multi-frame ground-stabilised background
    "terrain_change": (TerrainChangeDetector, TerrainChangeOptions),
    # M-of-N persistence over the base's candidates (evaluation/detection/confirm.py)
    "sztaki_confirmed": (ConfirmedDetector, ConfirmOptions),
    "stabilised_confirmed": (ConfirmedDetector, ConfirmOptions),
    # the fused sensing stage: sztaki_confirmed above the horizon line, terrain_change's change below (.sense)
    "sense": (SenseDetector, SenseOptions),
}


def options_class(method: str):
    if method not in METHODS:
        raise ValueError(f"method: {method!r} is not known; allowed: {sorted(METHODS)}")
    return METHODS[method][1]


def make_detector(method: str, **options):
    """A fresh detector ``method`` with its options dataclass built from ``options`` (unknown keys raise).

    ``cmo_viterbi`` is ``cmo_hmm`` with ``viterbi=True``; ``<base>_confirmed`` is the confirmation stage
    (:mod:`.confirm`) over ``<base>``.
    """
    cls, opt_cls = METHODS[method] if method in METHODS else (None, options_class(method))
    if method == "cmo_viterbi":
        options = {"viterbi": True, **options}
    if method.endswith("_confirmed"):
        options = {"base": method[: -len("_confirmed")], **options}
    names = {f.name for f in dataclasses.fields(opt_cls)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise ValueError(f"options for {method}: unknown keys {unknown}; allowed: {sorted(names)}")
    det = cls(opt_cls(**options))
    if method == "cmo_viterbi":
        det.name = "cmo_viterbi"
    return det
