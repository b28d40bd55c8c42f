"""Registers the evaluation subcommands; each sub-package owns its own ``cli`` module."""

import importlib

_MODULES = ["evaluation.direction.cli", "evaluation.rotation.cli", "evaluation.tracking.cli",
            "evaluation.detection.cli"]


def register(subparsers, parents):
    for name in _MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(subparsers, parents)
