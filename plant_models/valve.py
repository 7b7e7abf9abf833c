"""Compiled simulation kernel of a direct-operated proportional valve (4WRPEH6-like).

Physics (all in :func:`_rhs`, SI inside, positions exposed in % of stroke):

* **current loop** - the position controller output ``u`` in [-100, 100] % maps
  linearly to a coil-current set point ``i_set`` in [I_lo, I_hi]; an analogue PI
  current controller (back-calculation anti-windup) drives the coil voltage,
  limited to +/- the supply voltage; coil ``L di/dt = V - R i - K_emf v``.
* **solenoid** - ``F_mag = K i_e^2 / (i_k + |i_e|) * (1 + c x1/100)``, with
  ``i_e = i - z_h`` and ``z_h`` a Bouc-Wen (n = 1, beta = gamma) hysteresis state,
  i.e. a smoothed play operator of half width ``w`` in current.
* **mechanics** - mass, viscous damping, spring with preload pushing towards the
  negative end stop, LuGre friction with Stribeck curve, steady flow force
  ``-c p x``, one-sided penalty contact at both end stops.
* **safe state** - coil current 0 (``valve_set_safe(state, True)`` or a non-finite
  ``u``): the spring preload drives the spool onto the negative end stop, the
  fail-safe position (default -120 %, beyond the working range -100 %).
* **sensor** - first-order lag, seeded Gaussian noise (counter-based splitmix64 +
  Box-Muller, state carried in the state vector), ADC quantisation.

One call of :func:`valve_step` is one controller sample (default 100 us) made of
``P_SUBSTEPS`` fixed RK4 steps with ``u`` held constant (zero-order hold).
Everything is deterministic: a trace depends only on (params, initial state, inputs).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from plant_models.errors import PlantModelError
from plant_models.valve_config import ValveConfig, load_valve_config
from plant_models.valve_params import (
    N_ODE,
    N_PARAMS,
    N_STATE,
    P_ADC_LSB_PCT,
    P_ADC_RANGE_PCT,
    P_C_FLOW,
    P_C_POS,
    P_D_CONTACT,
    P_DAMP,
    P_DELAY,
    P_DT,
    P_F_COULOMB,
    P_F_PRELOAD,
    P_F_STATIC,
    P_HYST_W,
    P_I_HI,
    P_I_KNEE,
    P_I_LO,
    P_K_CONTACT,
    P_K_EMF,
    P_K_FORCE,
    P_K_SPRING,
    P_KI_I,
    P_KP_I,
    P_L,
    P_MASS,
    P_NOISE_PCT,
    P_PRESSURE,
    P_R,
    P_SIGMA0,
    P_SIGMA1,
    P_STROKE,
    P_SUBSTEPS,
    P_TAU_SENSOR,
    P_V_EPS,
    P_V_STRIBECK,
    P_V_SUPPLY,
    P_XSTOP_NEG,
    P_XSTOP_POS,
    S_I,
    S_K,
    S_RNG_CTR,
    S_RNG_KEY,
    S_SAFE,
    S_UDEL,
    S_V,
    S_X,
    S_XI,
    S_XS,
    S_Y,
    valve_param_vector,
)

__all__ = [
    "ValveConfig",
    "load_valve_config",
    "valve_param_vector",
    "N_STATE",
    "N_ODE",
    "N_PARAMS",
    "valve_initial_state",
    "valve_step",
    "valve_rhs",
    "valve_position",
    "valve_velocity",
    "valve_coil_current",
    "valve_measured_position",
    "valve_last_input",
    "valve_set_safe",
    "valve_is_safe",
    "valve_hold_current",
    "valve_fail_safe_position",
    "simulate_open_loop",
]

_SPLITMIX_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_MASK53 = (1 << 53) - 1


# ------------------------------------------------------------------ noise
@njit(cache=True)
def _splitmix64(x: np.uint64) -> np.uint64:
    z = x + _SPLITMIX_GAMMA
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True)
def _uniform_open(key: np.uint64, n: np.uint64) -> float:
    """Counter-based uniform variate in (0, 1]: the n-th output of stream ``key``."""
    h = _splitmix64(key + n * _SPLITMIX_GAMMA)
    return (float(h >> np.uint64(11)) + 1.0) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def _gauss(state: np.ndarray) -> float:
    """Standard normal variate from the generator carried in ``state`` (advances it)."""
    key = np.uint64(state[S_RNG_KEY])
    c = state[S_RNG_CTR]
    n = np.uint64(c) * np.uint64(2)
    u1 = _uniform_open(key, n)
    u2 = _uniform_open(key, n + np.uint64(1))
    state[S_RNG_CTR] = c + 1.0
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def _seed_key(seed: int) -> float:
    """Map an integer seed to a generator key < 2**53 (exact in float64)."""
    x = (int(seed) + 0x9E3779B97F4A7C15) & 0xFFFFFFFFFFFFFFFF
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & 0xFFFFFFFFFFFFFFFF
    x ^= x >> 31
    return float(x & _MASK53)


# ------------------------------------------------------------------ physics
@njit(cache=True)
def _current_setpoint(p: np.ndarray, u: float) -> float:
    if u > 100.0:
        u = 100.0
    elif u < -100.0:
        u = -100.0
    return p[P_I_LO] + (u + 100.0) * 0.005 * (p[P_I_HI] - p[P_I_LO])


@njit(cache=True)
def _solenoid_force(p: np.ndarray, i_e: float, x_pct: float) -> float:
    ai = abs(i_e)
    fac = 1.0 + p[P_C_POS] * x_pct * 0.01
    if fac < 0.0:
        fac = 0.0
    return p[P_K_FORCE] * i_e * i_e / (p[P_I_KNEE] + ai) * fac


@njit(cache=True, inline="always")
def _rhs(p, x_pct, v_pct, i, xi, zh, zb, xs, u, safe, inv):
    """Right-hand side dz/dt of the 7-state ODE as a tuple (scalars only: no allocation).

    z = [x1 %, v %/s, i A, xi V, z_h A, z_b m, x_s %]; u in %, held constant; ``inv`` the
    constant reciprocals of :func:`_reciprocals` (multiplications instead of divisions).
    """
    inv_l, inv_mass, inv_tau, inv_stribeck, pct_per_m, ki_per_kp = inv
    stroke = p[P_STROKE]
    x = x_pct * 0.01 * stroke
    v = v_pct * 0.01 * stroke

    # --- amplifier + PI current controller
    kp = p[P_KP_I]
    vs = p[P_V_SUPPLY]
    if safe:
        v_un = -kp * i
        dxi = 0.0
        volt = v_un
        if volt > vs:
            volt = vs
        elif volt < -vs:
            volt = -vs
    else:
        e = _current_setpoint(p, u) - i
        v_un = kp * e + xi
        volt = v_un
        if volt > vs:
            volt = vs
        elif volt < -vs:
            volt = -vs
        ki = p[P_KI_I]
        dxi = ki * e + (volt - v_un) * ki_per_kp
    di = (volt - p[P_R] * i - p[P_K_EMF] * v) * inv_l

    # --- magnetic hysteresis: Bouc-Wen, n = 1, A = 1, beta = gamma = 1/(2w)
    w = p[P_HYST_W]
    if w > 0.0:
        if di * zh > 0.0:
            dzh = di * (1.0 - abs(zh) / w)
        else:
            dzh = di
    else:
        dzh = 0.0
    f_mag = _solenoid_force(p, i - zh, x_pct)

    # --- spring (preload at the negative stop), flow force
    f_spring = -(p[P_F_PRELOAD] + p[P_K_SPRING] * (x - p[P_XSTOP_NEG]))
    f_flow = -p[P_C_FLOW] * p[P_PRESSURE] * x

    # --- LuGre friction with Stribeck curve
    veps = p[P_V_EPS]
    av = math.sqrt(v * v + veps * veps)
    fc = p[P_F_COULOMB]
    vs_rel = v * inv_stribeck
    g = fc + (p[P_F_STATIC] - fc) * math.exp(-(vs_rel * vs_rel))
    sigma0 = p[P_SIGMA0]
    if g > 0.0:
        dzb = v - sigma0 * av * zb / g
    else:
        dzb = -sigma0 * av * zb / 1e-12
    f_fric = -(sigma0 * zb + p[P_SIGMA1] * dzb + p[P_DAMP] * v)

    # --- end stops (one-sided penalty contact)
    f_stop = 0.0
    pen = p[P_XSTOP_NEG] - x
    if pen > 0.0:
        f = p[P_K_CONTACT] * pen - p[P_D_CONTACT] * v
        if f > 0.0:
            f_stop = f
    pen = x - p[P_XSTOP_POS]
    if pen > 0.0:
        f = p[P_K_CONTACT] * pen + p[P_D_CONTACT] * v
        if f > 0.0:
            f_stop = -f

    acc = (f_mag + f_spring + f_flow + f_fric + f_stop) * inv_mass
    return (v_pct, acc * pct_per_m, di, dxi, dzh, dzb, (x_pct - xs) * inv_tau)


@njit(cache=True, inline="always")
def _reciprocals(p):
    """Constant factors of :func:`_rhs`: 1/L, 1/m, 1/tau_sensor, 1/v_Stribeck, 100/stroke, ki/kp."""
    return (1.0 / p[P_L], 1.0 / p[P_MASS], 1.0 / p[P_TAU_SENSOR], 1.0 / p[P_V_STRIBECK],
            100.0 / p[P_STROKE], p[P_KI_I] / p[P_KP_I])


@njit(cache=True)
def valve_rhs(params: np.ndarray, z: np.ndarray, u: float, safe: bool) -> np.ndarray:
    """Compiled right-hand side dz/dt, float64 ``(N_ODE,)`` (same as :func:`valve_rhs_numpy`)."""
    d = _rhs(params, z[0], z[1], z[2], z[3], z[4], z[5], z[6], u, safe, _reciprocals(params))
    dz = np.empty(N_ODE)
    for j in range(N_ODE):
        dz[j] = d[j]
    return dz


@njit(cache=True, inline="always")
def _rk4_substep(p, z0, z1, z2, z3, z4, z5, z6, u, safe, inv, h):
    """One classic RK4 step of ``h`` s from z = (z0 .. z6): the new state as a tuple (the stages
    live in registers). Shared by :func:`_rk4_sample` and the lane loop of
    :mod:`plant_models.valve_lanes`, so both perform the same operations in the same order."""
    hh = 0.5 * h
    a0, a1, a2, a3, a4, a5, a6 = _rhs(p, z0, z1, z2, z3, z4, z5, z6, u, safe, inv)
    b0, b1, b2, b3, b4, b5, b6 = _rhs(
        p, z0 + hh * a0, z1 + hh * a1, z2 + hh * a2, z3 + hh * a3, z4 + hh * a4,
        z5 + hh * a5, z6 + hh * a6, u, safe, inv,
    )
    c0, c1, c2, c3, c4, c5, c6 = _rhs(
        p, z0 + hh * b0, z1 + hh * b1, z2 + hh * b2, z3 + hh * b3, z4 + hh * b4,
        z5 + hh * b5, z6 + hh * b6, u, safe, inv,
    )
    d0, d1, d2, d3, d4, d5, d6 = _rhs(
        p, z0 + h * c0, z1 + h * c1, z2 + h * c2, z3 + h * c3, z4 + h * c4,
        z5 + h * c5, z6 + h * c6, u, safe, inv,
    )
    s = h / 6.0
    return (
        z0 + s * (a0 + 2.0 * b0 + 2.0 * c0 + d0),
        z1 + s * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
        z2 + s * (a2 + 2.0 * b2 + 2.0 * c2 + d2),
        z3 + s * (a3 + 2.0 * b3 + 2.0 * c3 + d3),
        z4 + s * (a4 + 2.0 * b4 + 2.0 * c4 + d4),
        z5 + s * (a5 + 2.0 * b5 + 2.0 * c5 + d5),
        z6 + s * (a6 + 2.0 * b6 + 2.0 * c6 + d6),
    )


@njit(cache=True)
def _rk4_sample(p: np.ndarray, z: np.ndarray, u: float, safe: bool, n_sub: int, h: float) -> None:
    """``n_sub`` classic RK4 steps of ``h`` s on z[:N_ODE] in place (:func:`_rk4_substep`)."""
    z0, z1, z2, z3, z4, z5, z6 = z[0], z[1], z[2], z[3], z[4], z[5], z[6]
    inv = _reciprocals(p)
    for _ in range(n_sub):
        z0, z1, z2, z3, z4, z5, z6 = _rk4_substep(p, z0, z1, z2, z3, z4, z5, z6, u, safe, inv, h)
    z[0], z[1], z[2], z[3], z[4], z[5], z[6] = z0, z1, z2, z3, z4, z5, z6


@njit(cache=True)
def _measure(p: np.ndarray, state: np.ndarray) -> float:
    y = state[S_XS]
    sd = p[P_NOISE_PCT]
    if sd > 0.0:
        y += sd * _gauss(state)
    lsb = p[P_ADC_LSB_PCT]
    rng = p[P_ADC_RANGE_PCT]
    code = math.floor(y / lsb + 0.5)
    cmax = math.floor(rng / lsb + 0.5)
    if code > cmax - 1.0:
        code = cmax - 1.0
    elif code < -cmax:
        code = -cmax
    return code * lsb


@njit(cache=True, inline="always")
def _applied_input(params: np.ndarray, state: np.ndarray, u_percent: float) -> float:
    """The input this sample applies [%]: latch the safe state on a non-finite ``u_percent``,
    clip to [-100, 100], pass through the one-sample delay (updates ``state``)."""
    if not math.isfinite(u_percent):
        if state[S_SAFE] == 0.0:
            state[S_SAFE] = 1.0
            state[S_XI] = 0.0
        u_percent = 0.0
    if u_percent > 100.0:
        u_percent = 100.0
    elif u_percent < -100.0:
        u_percent = -100.0
    if params[P_DELAY] != 0.0:
        u_app = state[S_UDEL]
    else:
        u_app = u_percent
    state[S_UDEL] = u_percent
    return u_app


@njit(cache=True, inline="always")
def _end_sample(params: np.ndarray, state: np.ndarray) -> float:
    """Measure after the substeps and count the sample: the position y [% stroke]."""
    y = _measure(params, state)
    state[S_Y] = y
    state[S_K] += 1.0
    return y


@njit(cache=True)
def valve_step(params: np.ndarray, state: np.ndarray, u_percent: float) -> float:
    """Advance ``state`` in place by one controller sample.

    Parameters
    ----------
    params:
        float64 ``(N_PARAMS,)`` from :func:`valve_param_vector`.
    state:
        float64 ``(N_STATE,)`` from :func:`valve_initial_state`; modified in place.
    u_percent:
        position-controller output [%], clipped to [-100, 100].  A non-finite
        value is treated as a fault and latches the safe state (coil current 0).

    Returns
    -------
    float
        measured position y [% stroke] at the end of the sample (sensor lag,
        noise, ADC quantisation).
    """
    u_app = _applied_input(params, state, u_percent)
    n_sub = int(params[P_SUBSTEPS])
    h = params[P_DT] / n_sub
    _rk4_sample(params, state[:N_ODE], u_app, state[S_SAFE] != 0.0, n_sub, h)
    return _end_sample(params, state)


# ------------------------------------------------------------------ accessors
@njit(cache=True)
def valve_position(state: np.ndarray) -> float:
    """True spool position x1 [% stroke]."""
    return state[S_X]


@njit(cache=True)
def valve_velocity(state: np.ndarray) -> float:
    """True spool velocity [% stroke / s]."""
    return state[S_V]


@njit(cache=True)
def valve_coil_current(state: np.ndarray) -> float:
    """Coil current [A]."""
    return state[S_I]


@njit(cache=True)
def valve_measured_position(state: np.ndarray) -> float:
    """Last measured position returned by :func:`valve_step` [% stroke]."""
    return state[S_Y]


@njit(cache=True)
def valve_last_input(state: np.ndarray) -> float:
    """Controller output of the last sample, clipped [%] (with the delay on: applied in the next sample)."""
    return state[S_UDEL]


@njit(cache=True)
def valve_set_safe(state: np.ndarray, safe: bool) -> None:
    """Command (``True``) or release (``False``) the safe state: coil current set point 0.

    Entering the safe state resets the current-controller integrator; the
    amplifier then drives the current to 0 and the spring moves the spool to
    the fail-safe position (negative end stop).
    """
    if safe:
        if state[S_SAFE] == 0.0:
            state[S_XI] = 0.0
        state[S_SAFE] = 1.0
    else:
        if state[S_SAFE] != 0.0:
            state[S_XI] = 0.0
        state[S_SAFE] = 0.0


@njit(cache=True)
def valve_is_safe(state: np.ndarray) -> bool:
    """True while the safe state is commanded."""
    return state[S_SAFE] != 0.0


# ------------------------------------------------------------------ statics
def valve_fail_safe_position(params: np.ndarray) -> float:
    """Rest position at zero coil current [% stroke] (negative end stop, spring preloaded).

    The contact penetration is included (a few thousandths of a percent).
    """
    p = _check_params(params)
    x_stop = p[P_XSTOP_NEG]
    f_net = p[P_F_PRELOAD] + p[P_C_FLOW] * p[P_PRESSURE] * x_stop  # pushing negative
    x = x_stop - max(f_net, 0.0) / p[P_K_CONTACT]
    return float(100.0 * x / p[P_STROKE])


def valve_hold_current(params: np.ndarray, x1_percent: float) -> float:
    """Coil current [A] whose solenoid force (hysteresis state 0) holds the spool at rest at ``x1_percent``.

    Returns 0.0 when the spring and flow forces alone already hold it there
    (never the case inside the working range with the default parameters).
    """
    p = _check_params(params)
    x = x1_percent * 0.01 * p[P_STROKE]
    f_req = p[P_F_PRELOAD] + p[P_K_SPRING] * (x - p[P_XSTOP_NEG]) + p[P_C_FLOW] * p[P_PRESSURE] * x
    fac = max(1.0 + p[P_C_POS] * x1_percent * 0.01, 0.0)
    if f_req <= 0.0:
        return 0.0
    if fac == 0.0:
        raise PlantModelError("x1_percent: solenoid has no force at this position")
    a = f_req / (p[P_K_FORCE] * fac)
    return float(0.5 * (a + math.sqrt(a * a + 4.0 * a * p[P_I_KNEE])))


def _check_params(params: np.ndarray) -> np.ndarray:
    p = np.asarray(params)
    if p.dtype != np.float64 or p.shape != (N_PARAMS,):
        raise PlantModelError(f"params must be float64 of shape ({N_PARAMS},), got {p.dtype} {p.shape}")
    return p


def valve_initial_state(params: np.ndarray, x1_percent: float, seed: int) -> np.ndarray:
    """Plant state at rest at ``x1_percent``.

    The coil carries the current that holds the spool there, the current
    controller integrator the matching voltage ``R i``, the delayed ``u`` the
    matching command; hysteresis and bristle states are 0 (demagnetised, no
    friction load), the sensor output equals ``x1``.  A position at or below the
    negative end stop returns the fail-safe rest state (current 0, spool on
    the stop, safe state *not* commanded: ``u`` = the command for I_lo).

    Parameters
    ----------
    params:
        float64 ``(N_PARAMS,)`` from :func:`valve_param_vector`.
    x1_percent:
        rest position [% stroke], between the negative and positive end stops.
    seed:
        integer seed of the sensor-noise generator (its state lives in the
        returned vector, entries ``S_RNG_KEY``/``S_RNG_CTR``).

    Returns
    -------
    numpy.ndarray
        float64 ``(N_STATE,)``.
    """
    p = _check_params(params)
    if not math.isfinite(x1_percent):
        raise PlantModelError(f"x1_percent must be finite, got {x1_percent!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise PlantModelError(f"seed must be an integer, got {seed!r}")
    lo = 100.0 * p[P_XSTOP_NEG] / p[P_STROKE]
    hi = 100.0 * p[P_XSTOP_POS] / p[P_STROKE]
    if not lo - 1e-9 <= x1_percent <= hi + 1e-9:
        raise PlantModelError(f"x1_percent must lie within the end stops [{lo:.1f}, {hi:.1f}] %, got {x1_percent}")
    s = np.zeros(N_STATE, dtype=np.float64)
    if x1_percent <= lo + 1e-9:
        x1 = valve_fail_safe_position(p)
        i = p[P_I_LO]  # the command u = -100 % asks for I_lo; at the stop any i below the lift-off current rests
    else:
        x1 = float(x1_percent)
        i = valve_hold_current(p, x1)
    u = -100.0 + 200.0 * (i - p[P_I_LO]) / (p[P_I_HI] - p[P_I_LO])
    if not -100.0 - 1e-9 <= u <= 100.0 + 1e-9:
        raise PlantModelError(f"x1_percent={x1_percent}: holding current {i:.3f} A is outside the set-point range")
    if p[P_R] * i > p[P_V_SUPPLY]:
        raise PlantModelError(f"x1_percent={x1_percent}: holding current needs more than the supply voltage")
    s[S_X] = x1
    s[S_I] = i
    s[S_XI] = p[P_R] * i
    s[S_XS] = x1
    s[S_UDEL] = u
    s[S_RNG_KEY] = _seed_key(int(seed))
    s[S_RNG_CTR] = 0.0
    lsb = p[P_ADC_LSB_PCT]
    s[S_Y] = math.floor(x1 / lsb + 0.5) * lsb
    return s


# ------------------------------------------------------------------ open loop
@njit(cache=True)
def _open_loop(params: np.ndarray, state: np.ndarray, u: np.ndarray, y: np.ndarray, x1: np.ndarray,
               i_coil: np.ndarray) -> None:
    for k in range(u.shape[0]):
        y[k] = valve_step(params, state, u[k])
        x1[k] = state[S_X]
        i_coil[k] = state[S_I]


def simulate_open_loop(params: np.ndarray, u: np.ndarray, x1_0: float, seed: int) -> dict[str, np.ndarray]:
    """Simulate the valve driven by a controller-output sequence (compiled loop).

    Parameters
    ----------
    params:
        float64 ``(N_PARAMS,)``.
    u:
        controller output per sample [%], shape ``(n,)``.
    x1_0:
        initial rest position [% stroke] (see :func:`valve_initial_state`).
    seed:
        sensor-noise seed.

    Returns
    -------
    dict
        ``t`` [s] (end of each sample, shape ``(n,)``), ``u`` [%] (as commanded,
        clipped), ``y`` measured [%], ``x1`` true position [%], ``i_coil`` [A].
    """
    p = _check_params(params)
    uu = np.ascontiguousarray(np.asarray(u, dtype=np.float64))
    if uu.ndim != 1:
        raise PlantModelError(f"u must be 1-D, got shape {uu.shape}")
    state = valve_initial_state(p, x1_0, seed)
    n = uu.shape[0]
    y = np.empty(n)
    x1 = np.empty(n)
    ic = np.empty(n)
    _open_loop(p, state, uu, y, x1, ic)
    t = (np.arange(n) + 1.0) * p[P_DT]
    return {"t": t, "u": np.clip(uu, -100.0, 100.0), "y": y, "x1": x1, "i_coil": ic}
