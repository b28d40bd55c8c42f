"""Detector names for the command line and the benchmark."""

from __future__ import annotations

import dataclasses

from .baseline import BaselineDetector, BaselineOptions
from .cmo_hmm import CmoHmmDetector, CmoHmmOptions
from .sztaki import SztakiDetector, SztakiOptions

__all__ = ["METHODS", "make_detector", "options_class"]

METHODS = {
    "baseline": (BaselineDetector, BaselineOptions),
    "sztaki": (SztakiDetector, SztakiOptions),
    "cmo_hmm": (CmoHmmDetector, CmoHmmOptions),
    "cmo_viterbi": (CmoHmmDetector, CmoHmmOptions),
}


def options_class(method: str):
    if method not in METHODS:
        raise ValueError(f"method: {method!r} is not known; allowed: {sorted(METHODS)}")
    return METHODS[method][1]


def make_detector(method: str, **options):
    """A fresh detector ``method`` with its options dataclass built from ``options`` (unknown keys raise).

    ``cmo_viterbi`` is ``cmo_hmm`` with ``viterbi=True``.
    """
    cls, opt_cls = METHODS[method] if method in METHODS else (None, options_class(method))
    if method == "cmo_viterbi":
        options = {"viterbi": True, **options}
    names = {f.name for f in dataclasses.fields(opt_cls)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise ValueError(f"options for {method}: unknown keys {unknown}; allowed: {sorted(names)}")
    det = cls(opt_cls(**options))
    if method == "cmo_viterbi":
        det.name = "cmo_viterbi"
    return det
