"""The driver's output head: per stick axis, "hold", "release" or a censored Gaussian mixture.

Per axis the driver emits ``2 + 3 M`` numbers (``M = cfg.components``):

* ``M + 2`` logits: class 0 holds the previous deflection exactly (what a
  laggy hand or a resting stick does), class 1 releases the stick (exactly
  0: a joystick springs back to its centre), class ``m + 2`` draws from
  component ``m``;
* ``M`` component means, in deflection units (absolute, not a change from
  ``prev``: a head that adds a change to the previous deflection learns to
  extrapolate the stick's own history, the "copycat" that is accurate one
  step ahead and unstable in the loop; measured on the tiny configuration:
  one-step error 0.002 but 1.8 m off a straight path);
* ``M`` raw scales: ``sigma = sigma_min + softplus(raw - 3)`` (``sigma_min``: the
  configuration's floor, default :data:`SIGMA_MIN`).

A draw from a component is a real number clipped to [-1, 1], so the
likelihood of a deflection at a stop of the stick is the component's mass
beyond it (a censored Gaussian). Sampling is continuous: a steady person
gets the small spread the data shows, a tremor the large one, and a laggy
person's "hold" survives as a class of its own. Without the release class
the users crept up to the goal for ~10 s with the stick a few percent off
centre, where the synthetic persons let go (measured on the shipped data). The previous head (64 bins,
a draw in the current bin held the stick) made every person piecewise
constant, which is the laggy person's signature (docs/style-model.md).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: The default floor of the component sigmas (the shipped model's is ``LordConfig.sigma_min``).
SIGMA_MIN = 2e-3
#: Component means lie in (-MU_RANGE, MU_RANGE): a little past the stops, so +-1 stays reachable.
MU_RANGE = 1.1
#: A target this close to the previous deflection counts as held exactly.
HOLD_TOL = 1e-9
#: A target this close to +-1 sits at the stop of the stick (censored).
EDGE_TOL = 1e-6


def width(components: int) -> int:
    """Numbers per stick axis the driver emits."""
    return 2 + 3 * components


def parts(out: Any, components: int, sigma_min: float = SIGMA_MIN) -> tuple[Any, Any, Any]:
    """Logits (..., 2 + M), means (..., M) and sigmas (..., M) of raw outputs (..., 2 + 3M).

    Works on torch tensors (training) and numpy arrays (the loop).
    """
    M = components
    logits = out[..., : 2 + M]
    raw_mu = out[..., 2 + M : 2 + 2 * M]
    raw = out[..., 2 + 2 * M :]
    if isinstance(out, np.ndarray):
        mu = MU_RANGE * np.tanh(raw_mu)
        sigma = sigma_min + np.logaddexp(0.0, raw - 3.0)
    else:
        import torch

        mu = MU_RANGE * torch.tanh(raw_mu)
        sigma = sigma_min + torch.nn.functional.softplus(raw - 3.0)
    return logits, mu, sigma


def nll(out: Any, target: Any, prev: Any, components: int, sigma_min: float = SIGMA_MIN) -> Any:
    """Negative log-likelihood (B, 2) of deflections ``target`` (B, 2) after ``prev`` (B, 2), torch.

    Held deflections score the hold class's probability, a release to
    exactly 0 the release class's, others the mixture's density (or, at +-1, its mass beyond the stop) times the
    probability of not holding. Mixing a mass and densities is consistent
    across persons and codes, which is all the comparisons need.
    """
    import torch

    logits, mu, sigma = parts(out, components, sigma_min)
    logp = torch.log_softmax(logits, dim=-1)
    t = target[..., None]
    z = (t - mu) / sigma
    dens = -0.5 * z**2 - torch.log(sigma) - 0.5 * math.log(2 * math.pi)
    upper = torch.special.log_ndtr(-(1.0 - mu) / sigma)  # P(x >= 1)
    lower = torch.special.log_ndtr((-1.0 - mu) / sigma)  # P(x <= -1)
    comp = torch.where(t >= 1.0 - EDGE_TOL, upper, torch.where(t <= -1.0 + EDGE_TOL, lower, dens))
    moved = torch.logsumexp(logp[..., 2:] + comp, dim=-1)
    held = (target - prev).abs() < HOLD_TOL
    released = target.abs() < HOLD_TOL
    return -torch.where(held, logp[..., 0], torch.where(released, logp[..., 1], moved))


def mean(out: np.ndarray, prev: np.ndarray, components: int, sigma_min: float = SIGMA_MIN) -> np.ndarray:
    """Expected deflection (B, 2) (components unclipped), numpy."""
    logits, mu, _ = parts(out, components, sigma_min)
    p = np.exp(logits - logits.max(-1, keepdims=True))
    p /= p.sum(-1, keepdims=True)
    return p[..., 0] * prev + (p[..., 2:] * mu).sum(-1)


def sample(out: np.ndarray, prev: np.ndarray, rng: np.random.Generator, components: int,
           temperature: float = 1.0, sigma_min: float = SIGMA_MIN, joint: bool = False,
           floor: float | None = None) -> np.ndarray:
    """One deflection per axis from raw outputs ``out`` (2, 2 + 3M) after ``prev`` (2,).

    Four draws from ``rng`` per call (two uniforms, two normals), always the
    same four, so a run is reproducible from its seed. ``temperature``
    divides the logits and multiplies the sigmas.

    The head scores each axis on its own, so it says nothing of how the two
    axes' classes go together. Drawn apart (``joint=False``, one uniform per
    axis), a hand that holds the stick 80% of the time holds one axis and
    moves the other in 32% of the steps, which no hand does (the laggy
    person: 0% in its recordings, the LORD user 28%; docs/style-model-experiments.md,
    "Holding the stick, not an axis"). ``joint=True`` draws the release /
    hold / move decision of both axes from one uniform, in that order: both
    let go when it falls under both release probabilities, both hold when it
    falls in both hold bands (all but the difference of the two when their
    release probabilities are small, as in a laggy hand's steps), and each
    axis keeps its own probabilities exactly (the likelihood the driver was
    trained on is untouched). The component of a moving axis is then drawn
    from what is left of that uniform (first axis) or from the second
    uniform (second axis), so the two components stay independent.

    Each deflection is clipped to the stick's [-1, 1], the speed axis to
    [``floor``, 1] when one is given (a user's ``speed_floor``: a person who
    never backs up has 0).
    """
    logits, mu, sigma = parts(np.asarray(out, dtype=np.float64), components, sigma_min)
    logits = logits / temperature
    p = np.exp(logits - logits.max(-1, keepdims=True))
    c = np.cumsum(p, -1)
    r = rng.random(2)
    z = rng.standard_normal(2)
    j = np.empty(2)
    for a in range(2):
        if joint:
            u = r[0] * c[a, -1]
            if u < c[a, 1]:  # release first (both let go together when both may), then hold
                k = 1 if u < p[a, 1] else 0
            else:  # moving: the component from the uniform left over (axis 0) or the second one (axis 1)
                x = u if a == 0 else c[a, 1] + r[1] * (c[a, -1] - c[a, 1])
                k = min(int(np.searchsorted(c[a], x, side="right")), c.shape[1] - 1)
        else:
            k = min(int(np.searchsorted(c[a], r[a] * c[a, -1])), c.shape[1] - 1)
        j[a] = prev[a] if k == 0 else 0.0 if k == 1 else mu[a, k - 2] + temperature * sigma[a, k - 2] * z[a]
    np.clip(j, -1.0, 1.0, out=j)
    if floor is not None:
        j[0] = max(j[0], floor)
    return j
