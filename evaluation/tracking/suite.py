"""The ``[[evaluation]]`` hook of ``vsaa benchmark`` (``entry = "evaluation.tracking.suite:evaluate"``).

``vsaa benchmark SUITE`` calls :func:`evaluate` once per rendered encounter (``docs/suite_format.md``); it
returns one row per (measurement source, run) of :func:`evaluation.tracking.encounters.evaluate_encounter`
-- the alert outcome and the headline errors. The full report (thresholds tuned on the tune encounters,
confusion tables, figures) is ``vsaa track-benchmark SUITE --bench-dir DIR``.
"""

from __future__ import annotations

from pathlib import Path

from vsaa.scenario import load_scenario

from .encounters import EncounterEvalOptions, SuiteEntry, encounter_table, evaluate_encounter

__all__ = ["evaluate"]


def evaluate(item, out_dir: Path) -> list[dict]:
    """Tracking rows of one suite item (``evaluation.detection.suite.SuiteItem``)."""
    sc = load_scenario(item.scenario_path)
    entry = SuiteEntry(item.name, item.role, tuple(item.tags), Path(item.scenario_path), sc)
    opts = EncounterEvalOptions(runs=5)
    steps, runs, notes = evaluate_encounter(entry, opts, dataset_dir=item.dataset_dir,
                                            detections=dict(item.detections or {}))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if len(steps):
        steps.to_csv(out_dir / f"{item.name}_steps.csv.gz", index=False, compression="gzip")
    rows = encounter_table(steps, runs, opts).to_dict("records") if len(steps) else []
    for n in notes:
        rows.append({"encounter": item.name, "source": n.split(":", 1)[0], "status": n})
    return rows
