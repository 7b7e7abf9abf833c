"""The observer of the closed loop from the ``[observer]`` config: (Φ, Γ, L) in predictor form.

Model: ``x' = A x + B u`` (p states) or, with ``disturbance = true``, the input-disturbance
model ``x' = A x + B (u + d)``, ``d' = 0`` (p + 1 states); x1 measured. The gain L is

* ``kind = "luenberger"`` (default, the paper's): poles by
  :func:`mptsc.observer.default_observer_poles` at ``speed`` times the model's; with
  ``disturbance_speed`` set, the disturbance pole is placed at ``disturbance_speed`` times the
  slowest non-zero model pole magnitude instead (today's rule uses ``speed`` for it too);
* ``kind = "kalman"``: the steady-state Kalman predictor gain (:mod:`mptsc.kalman`) for white
  measurement noise of std ``measurement_std`` (% stroke), white process noise entering with
  the input (std ``input_noise_std`` in % of input, through Γ) and a random-walk disturbance
  (std ``disturbance_noise_std`` in % of input per sample).
"""

from __future__ import annotations

import numpy as np

from mptsc.discretize import zoh
from mptsc.kalman import kalman_predictor_gain
from mptsc.observer import LuenbergerObserver, default_observer_poles
from tuning.sim.config import ObserverConfig


def observer_model(A: np.ndarray, B: np.ndarray, disturbance: bool) -> tuple[np.ndarray, np.ndarray]:
    """The observer's continuous model (A_o, B_o): the model, or with the input disturbance."""
    p = A.shape[0]
    if not disturbance:
        return A, B
    A_o = np.zeros((p + 1, p + 1))
    A_o[:p, :p] = A
    A_o[:p, p] = B
    return A_o, np.append(B, 0.0)


def observer_poles(A: np.ndarray, dt: float, speed: float, disturbance_speed: float | None,
                   disturbance: bool) -> np.ndarray:
    """Discrete Luenberger poles of the observer model of ``A`` (p, p); (p,) or (p + 1,)."""
    A_o, _ = observer_model(A, np.zeros(A.shape[0]), disturbance)
    poles = default_observer_poles(A_o, dt, speed)
    if not disturbance or disturbance_speed is None:
        return poles
    model = default_observer_poles(A, dt, speed)  # the model states' poles, as today
    magnitudes = np.abs(np.linalg.eigvals(A))
    slowest = float(np.min(magnitudes[magnitudes > 0], initial=1.0 / (100.0 * dt)))
    s = -disturbance_speed * slowest
    while np.any(np.abs(np.exp(s * dt) - model) < 1e-9):
        s *= 1.05
    return np.append(model, np.exp(s * dt))


def build_observer(obs_cfg: ObserverConfig, A: np.ndarray, B: np.ndarray,
                   dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Φ (po, po), Γ (po,), L (po,)) of the observer described by ``obs_cfg``
    (:class:`tuning.sim.config.ObserverConfig`) for the continuous model A (p, p), B (p,)."""
    A_o, B_o = observer_model(A, B, obs_cfg.disturbance)
    if obs_cfg.kind == "luenberger":
        poles = observer_poles(A, dt, obs_cfg.speed, obs_cfg.disturbance_speed, obs_cfg.disturbance)
        obs = LuenbergerObserver(A_o, B_o, dt, poles)
        return obs.Phi, obs.Gamma, obs.L
    Phi, Gamma = zoh(A_o, B_o, dt)
    po = Phi.shape[0]
    p = A.shape[0]
    _, gamma_model = zoh(A, B, dt)
    g = np.zeros(po)
    g[:p] = gamma_model
    Q = obs_cfg.input_noise_std**2 * np.outer(g, g)
    if obs_cfg.disturbance:
        Q[p, p] += obs_cfg.disturbance_noise_std**2
    Q += 1e-12 * np.eye(po) * max(1.0, float(np.max(np.abs(Q))))  # keeps the DARE well posed
    C = np.zeros(po)
    C[0] = 1.0
    L, _ = kalman_predictor_gain(Phi, C, Q, obs_cfg.measurement_std**2)
    return Phi, Gamma, L
