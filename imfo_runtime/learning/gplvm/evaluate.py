"""Objective values and reconstruction error of a fitted GPLVM, defined as GPy reports them."""

from __future__ import annotations

from typing import Literal

import jax.numpy as jnp

from imfo_runtime.errors import InputError
from imfo_runtime.learning.gplvm.blas import blas_threads
from imfo_runtime.learning.gplvm.model import GPLVM, gplvm_params
from imfo_runtime.learning.gplvm.objectives import (
    GPLVMParams,
    exact_negative_log_likelihood,
    sparse_negative_bound,
)
from imfo_runtime.learning.gplvm.project import predict_standardised

__all__ = ["gplvm_nll", "reconstruction_rmse"]


@blas_threads(1)
def gplvm_nll(model: GPLVM, *, objective: Literal["auto", "exact", "sparse"] = "auto") -> float:
    """Negative log-likelihood on the model's standardised training data, as GPy reports it.

    Args:
        model: a fitted GPLVM.
        objective: "exact" (-log p(Y|X, beta), GPy's GPLVM objective), "sparse" (the negative
            Titsias bound, GPy's SparseGPLVM objective; needs inducing inputs) or "auto" (the
            model's own: sparse if it has inducing inputs).
    """
    if objective not in ("auto", "exact", "sparse"):
        raise InputError(f"objective: {objective!r} is not one of auto, exact, sparse")
    if objective == "auto":
        objective = "sparse" if model.is_sparse else "exact"
    if objective == "sparse":
        if not model.is_sparse:
            raise InputError(
                "objective: 'sparse' needs a model with inducing inputs; this one is exact"
            )
        return float(sparse_negative_bound(gplvm_params(model), model.data))
    params = GPLVMParams(model.latent, model.kernel, None)
    return float(exact_negative_log_likelihood(params, model.data))


@blas_threads(1)
def reconstruction_rmse(model: GPLVM) -> float:
    """RMSE, in standardised units, of decoding the training latents against the training data."""
    mean, _ = predict_standardised(model, model.latent)
    return float(jnp.sqrt(jnp.mean((mean - model.data) ** 2)))
