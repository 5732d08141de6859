"""Silhouette and step ratio (issue 30's latent-space figures) against hand-computed values."""

import numpy as np
import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.learning.gplvm.latent_quality import silhouette, step_ratio, step_ratios


def _silhouette_by_definition(points, labels):
    scores = []
    for i, p in enumerate(points):
        d = np.linalg.norm(points - p, axis=1)
        own = (labels == labels[i])
        if own.sum() == 1:
            scores.append(0.0)
            continue
        a = d[own].sum() / (own.sum() - 1)
        b = min(d[labels == g].mean() for g in set(labels) if g != labels[i])
        scores.append((b - a) / max(a, b))
    return float(np.mean(scores))


def test_silhouette_matches_the_definition_with_blocks_and_a_singleton(monkeypatch):
    import imfo_runtime.learning.gplvm.latent_quality as quality

    monkeypatch.setattr(quality, "_BLOCK", 7)  # several blocks, the last one partial
    rng = np.random.default_rng(0)
    points = rng.normal(size=(23, 2))
    labels = np.array(["a"] * 10 + ["b"] * 12 + ["c"])  # "c" alone: counts 0
    assert silhouette(points, labels) == pytest.approx(_silhouette_by_definition(points, labels),
                                                       abs=1e-12)


def test_silhouette_boundaries():
    tight = np.array([[0.0, 0.0], [0.0, 1e-3], [10.0, 0.0], [10.0, 1e-3]])
    assert silhouette(tight, np.array([0, 0, 1, 1])) > 0.999
    # labels crossing the clusters: a = 10, b = (1e-3 + 10) / 2, s = -0.5
    assert silhouette(tight, np.array([0, 1, 0, 1])) == pytest.approx(-0.5, abs=1e-3)
    with pytest.raises(InputError, match="at least 2"):
        silhouette(tight, np.zeros(4))
    with pytest.raises(InputError, match="shapes"):
        silhouette(tight, np.zeros(3))


def test_step_ratio_sees_one_tear():
    line = np.stack([np.linspace(0, 1, 11), np.zeros(11)], axis=1)
    assert step_ratio(line) == pytest.approx(1.0)
    torn = line.copy()
    torn[6:, 1] += 0.5  # one step of sqrt(0.1^2 + 0.5^2) among steps of 0.1
    assert step_ratio(torn) == pytest.approx(np.hypot(0.1, 0.5) / 0.1)
    assert step_ratio(np.zeros((4, 2))) == 0.0
    with pytest.raises(InputError, match="T >= 3"):
        step_ratio(line[:2])
    ratios = step_ratios(np.vstack([torn, line]), np.array([5] * 11 + [2] * 11))
    assert ratios.tolist() == pytest.approx([np.hypot(0.1, 0.5) / 0.1, 1.0])  # first-seen order
