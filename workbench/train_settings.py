"""The GPLVM trainer's settings: validated values, the notebooks' small defaults, the stages.

`TrainSettings` is what `train_imfo` and `evaluate_model` take; `training_stages` lists every
stage a training goes through (the fit(s) with the steps their callback will report, INV_Tr and
G_T, Table I) so that a progress bar's total is right from the start.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from workbench.progress import Stage

__all__ = ["LAYOUTS", "NOTEBOOK_SETTINGS", "SETTING_LABELS", "TRAINERS", "TrainSettings",
           "fit_stages", "training_stages"]

TRAINERS = ("sparse", "exact", "algorithm1")
LAYOUTS = ("auto", "joint", "hls", "pca", "sector")
"""Layouts the trainer offers; "auto" (default) trains "sector" where the demonstrations can be
laid out in speed sectors, else "joint" (`imfo_runtime.learning.model.choose_latent`)."""
_FIT_LABELS = {"joint": "joint GPLVM fit (human and robot share one latent space)",
               "hls": "human GPLVM fit (HAS -> HLS)", "rls": "robot GPLVM fit (RAS -> RLS)",
               "sector": "sector-layout GPLVM fit (one shared latent space, a sector per "
                         "speed)"}
# How the settings are named on screen (messages use these, not the field names).
SETTING_LABELS = {"trainer": "trainer", "rls_latent": "latent layout", "num_steps": "steps",
                  "num_inducing": "inducing points", "seed": "seed",
                  "inverse_samples": "INV samples", "inverse_heldout": "INV held out",
                  "eval_perturbations": "Table I: M", "eval_seed": "eval seed"}


class TrainSettings:
    """Validated training settings (keyword-only; what `train_imfo` and `evaluate_model` take)."""

    def __init__(self, *, trainer: str = "sparse", rls_latent: str = "auto",
                 num_steps: int = 300, num_inducing: int = 100, seed: int = 0,
                 inverse_samples: int = 2000, inverse_heldout: int = 500,
                 eval_perturbations: int = 10, eval_seed: int = 1) -> None:
        if trainer not in TRAINERS:
            raise ValueError(f"trainer: {trainer!r} is not one of {', '.join(TRAINERS)}")
        if rls_latent not in LAYOUTS:
            raise ValueError(f"rls_latent: {rls_latent!r} is not one of {', '.join(LAYOUTS)}")
        for name, value, low in (("num_steps", num_steps, 1), ("num_inducing", num_inducing, 2),
                                 ("inverse_samples", inverse_samples, 10),
                                 ("inverse_heldout", inverse_heldout, 2),
                                 ("eval_perturbations", eval_perturbations, 0)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
                raise ValueError(f"{name}: value {value!r} is not an integer >= {low}")
        if eval_perturbations == 1:
            raise ValueError("eval_perturbations: value 1 is not 0 (skip Table I) or >= 2")
        self.trainer, self.rls_latent = trainer, rls_latent
        self.num_steps, self.num_inducing = int(num_steps), int(num_inducing)
        self.seed, self.inverse_samples = int(seed), int(inverse_samples)
        self.inverse_heldout, self.eval_perturbations = int(inverse_heldout), int(eval_perturbations)
        self.eval_seed = int(eval_seed)

    def train_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for `train_imfo`."""
        return {"seed": self.seed, "trainer": self.trainer, "rls_latent": self.rls_latent,
                "num_steps": self.num_steps, "num_inducing": self.num_inducing,
                "inverse_samples": self.inverse_samples, "inverse_heldout": self.inverse_heldout}


# Small settings for the notebooks (02 trains with them, 04 and 05 reuse or retrain that model):
# about half a minute on two quiet cores. The paper's figures want more steps and M = 50.
# 100 inducing points, not fewer: with the duration column, 40-60 points gave models whose
# reproductions missed the tray scenario's grasps (measured with 150-300 steps). 300 steps, the
# default layout's (sector, issue 30) own: at 150 its G_T(HLS) decoded held-out actions 47.5 mm
# from the truth (imfo evaluate's robot_decoding allows 40), at 300 32.0 mm (seed 0).
NOTEBOOK_SETTINGS = TrainSettings(trainer="sparse", num_steps=300, num_inducing=100,
                                  inverse_samples=500, inverse_heldout=100, eval_perturbations=2)


def fit_stages(settings: TrainSettings, frames: int, demos: Any = None) -> list[Stage]:
    """The GPLVM fit stage(s) of a training, each with the steps its callback will report.

    Layout "auto" is resolved on ``demos`` by `choose_latent`, as `train_imfo` will."""
    import dataclasses

    from imfo_runtime.learning.gplvm import SectorLayoutConfig, planned_sector_steps, planned_steps
    from imfo_runtime.learning.model import choose_latent

    def steps(*, warm: bool = False) -> int:
        return planned_steps(frames, trainer=settings.trainer, num_steps=settings.num_steps,
                             warm_start=warm)

    layout = settings.rls_latent
    if layout == "auto":
        if demos is None:
            raise TypeError("fit_stages: layout 'auto' needs the demonstrations (demos=)")
        layout = choose_latent(demos, trainer=settings.trainer)[0]
    if layout == "sector":  # the layout's steps, then its decoder's, reported chunk by chunk
        config = dataclasses.replace(SectorLayoutConfig(), steps=int(settings.num_steps))
        return [Stage("joint", _FIT_LABELS["sector"],
                      total=planned_sector_steps(config, exact=settings.trainer == "exact"))]
    if layout == "joint":
        return [Stage("joint", _FIT_LABELS["joint"], total=steps())]
    return [Stage("hls", _FIT_LABELS["hls"], total=steps()),
            Stage("rls", _FIT_LABELS["rls"], total=steps(warm=settings.rls_latent == "hls"))]


def training_stages(settings: TrainSettings, frames: int, demos: Any = None) -> list[Stage]:
    """Every stage of a training: the fit(s), INV_Tr and G_T, then Table I (when M >= 2)."""
    stages = fit_stages(settings, frames, demos)
    stages.append(Stage("inverse", "INV_Tr, G_T and the inverse map's check"))
    if settings.eval_perturbations >= 2:
        stages.append(Stage("evaluation",
                            f"Table I (M = {settings.eval_perturbations}) and speed accuracy"))
    return stages
