"""Notebook widgets for IMFO Workbench; they only call imfo_runtime.

Names are imported on first use, so ``import workbench`` stays light (the trainer pulls in JAX).
"""

from __future__ import annotations

import importlib
from typing import Any

from imfo_runtime import enable_float64

# The notebooks' entry point: their first cell imports workbench, so JAX is switched to float64
# here, before any cell makes an array (importing imfo_runtime itself switches nothing).
enable_float64()

_EXPORTS = {
    "SpeedLabeller": "workbench.labeller",
    "GPLVMTrainer": "workbench.trainer",
    "DeadlineTuner": "workbench.deadlines",
    "PAPER_EXAMPLE": "workbench.deadlines",
    "ReplayViewer": "workbench.replay",
    "TrayScenarioView": "workbench.scenario",
    "TrainSettings": "workbench.trainer",
    "NOTEBOOK_SETTINGS": "workbench.trainer",
    "load_or_train_model": "workbench.trainer",
    "ModelSource": "workbench.model_source",
    "ModelPicker": "workbench.model_picker",
    "StaleBadge": "workbench.stale",
    "LatentFiguresView": "workbench.latent_figures",
    "ImportStaleness": "workbench.import_staleness",
    "ImportPanel": "workbench.import_panel",
    "FleetReplay": "workbench.fleet_replay",
    "MoveObjectView": "workbench.move_object",
    "MoveRequest": "workbench.move_object",
    "ProgressPanel": "workbench.progress",
    "PlotView": "workbench.plot_view",
    "Player": "workbench.playback",
    "MeshcatScene": "workbench.meshcat_scene",
    "scene_visuals": "workbench.meshcat_scene",
    "shared_visualizer": "workbench.meshcat_scene",
    "stop_visualizer": "workbench.meshcat_scene",
    "CalibrationWidget": "workbench.calibration",
    "SegmentationWidget": "workbench.segmentation",
    "synthetic_recording_file": "workbench.recording",
    "import_table": "workbench.recording",
    "train_on_import": "workbench.recording",
    "reproduce_imported": "workbench.recording",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'workbench' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
