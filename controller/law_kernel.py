"""The ECU's control law of one period as pure functions over two float arrays, compiled by numba.

:meth:`controller.core.EcuCore._period` is, block for block of the drive
diagram: the safety supervisor's state machine, the encoder angle and the
current-model flux observer (Clarke/Park in the frame angle), the FDI
residual and its evaluation, the switching law, the flux controller, K1 and
K2 with tracking and anti-windup, the torque and current limits, the FDI
state update. The object path (``controller.foc``, ``speed_control``,
``fdi``, ``ftc``, ``safety``) keeps that in a dozen small objects; here the
same numbers live in two float64 arrays:

* ``P``, the parameters: fixed slots named ``P_*`` below, then the
  coefficient blocks of the LTI systems (K1, K2, the residual generator, its
  evaluation filter, the speed observer), each addressed by an offset kept
  in a fixed slot;
* ``S``, the state: fixed slots named ``S_*``, then the LTI states, the
  RMS window and two scratch areas.

:func:`build_law` fills both from the objects :class:`~controller.core.EcuCore`
builds from the preset (so the discretisation, the tracking gains and every
constant are computed once, by the object path's own code), and
:class:`LawLayout` says where the variable parts are.

One function per block, named as in the diagram (:func:`safety_supervisor_step`,
:func:`encoder_angle_update`, :func:`flux_observer_align`,
:func:`flux_observer_update`, :func:`fdi_evaluate`, :func:`switching_law_step`,
:func:`flux_controller_step`, :func:`speed_controllers_step`,
:func:`torque_limit`, :func:`current_limit`, :func:`fdi_update`), and
:func:`law_period` strings them together in the object path's order.

Bit for bit: every expression keeps the object path's operation order (the
LTI sums start at 0.0 and add ``C x`` by state, then ``D u`` by input, as
``LtiRunner``'s loops and its unrolled forms do; ``rest ** 0.5`` where the
core writes it (:func:`libm_pow`), ``math.sqrt`` where ``foc`` does; the RMS window's periodic
re-sum is CPython's ``math.fsum`` algorithm, ported, since numba has no
``fsum``). numba compiles without ``fastmath``, so it neither reassociates
nor contracts to FMA. ``tests/controller/test_law_kernel.py`` holds the
compiled kernel and its Python source (the same functions run by CPython)
to the object path with ``==`` on every signal.

Not in the kernel: the frame checks, the freshness and plausibility checks
of the feedback and the set-point handling (``EcuCore._receive``,
``_fresh``, ``_take_feedback``, ``_apply_setpoint``) stay in Python and hand
the kernel the held values; the frames are packed by ``EcuCore._frames``.

Simplified against the object path: nothing in the arithmetic. Enumerations
(state, fault, reason, active controller, mode) are stored as their integer
values, counters and flags as floats (exact below 2**53); the core turns
them back into its IntEnums only where they are read (the views in
:mod:`controller.core`). Two primitives are not plain Python under numba:
:func:`libm_pow` (the C library's ``pow``, which CPython's ``**`` calls and
numba's would not) and :func:`fmod` (numba has no ``math.fmod``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dbc.jit import compiled as _compiled


def libm_pow(x, y):
    """``x ** y`` as CPython computes it: the C library's ``pow`` (no shortcut to ``sqrt``).

    The core's torque limit writes ``rest ** 0.5``; glibc's ``pow(x, 0.5)``
    differs from the correctly rounded ``sqrt(x)`` in about 0.1 % of
    arguments by one unit in the last place, and numba lowers ``** 0.5`` to
    ``sqrt``. Compiled, this calls the process's ``pow`` itself (registered
    below under a name LLVM does not know, so that it cannot replace it).
    """
    return x ** y


def fmod(x, y):
    """``math.fmod`` (exact); compiled as ``np.fmod`` (LLVM's ``frem``), numba having no ``math.fmod``."""
    return math.fmod(x, y)


def _register_compiled_primitives() -> None:
    """Give :func:`libm_pow` and :func:`fmod` their numba implementations."""
    try:
        import ctypes
        import ctypes.util

        import llvmlite.binding as llvm
        from llvmlite import ir
        from numba import types
        from numba.extending import intrinsic, overload
    except ImportError:  # pragma: no cover - no numba: the Python function runs
        return
    name = ctypes.util.find_library("m")
    libm = ctypes.CDLL(name) if name else ctypes.CDLL(None)
    llvm.add_symbol("controller_libm_pow", ctypes.cast(libm.pow, ctypes.c_void_p).value)

    @intrinsic
    def _pow(typingctx, x, y):
        sig = types.float64(types.float64, types.float64)

        def codegen(context, builder, signature, args):
            fn = builder.module.globals.get("controller_libm_pow")
            if fn is None:
                fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType(), ir.DoubleType()])
                fn = ir.Function(builder.module, fnty, name="controller_libm_pow")
            return builder.call(fn, args)

        return sig, codegen

    @overload(fmod)
    def _fmod_impl(x, y):
        def impl(x, y):
            return np.fmod(x, y)
        return impl

    @overload(libm_pow)
    def _libm_pow_impl(x, y):
        def impl(x, y):
            return _pow(float(x), float(y))
        return impl


_register_compiled_primitives()

# --------------------------------------------------------------- P: parameters

(P_TS, P_K_T, P_TORQUE_MAX, P_CURRENT_MAX, P_PSI_MIN, P_THETA_WRAP,
 # current-model flux observer
 P_OBS_ALPHA, P_OBS_LM, P_OBS_GAIN_SLIP, P_OBS_P, P_OBS_PSI_MIN,
 # encoder angle (P_ENC_USED 0: the frame angle integrates the speed)
 P_ENC_USED, P_ENC_RAD_PER_COUNT, P_ENC_MODULUS, P_ENC_HALF, P_POLE_PAIRS,
 # flux PI
 P_FLUX_KP, P_FLUX_KI, P_FLUX_FF, P_FLUX_LM_INV,
 # K1/K2: offsets of their LTI blocks and tracking gains (-1: no tracking)
 P_ANTI_WINDUP, P_K1, P_K2, P_GAIN1, P_GAIN2,
 # FDI: generator block, filter block (-1: none), norm, window, threshold
 P_FDI_GEN, P_FDI_FILTER, P_FDI_RMS, P_FDI_WINDOW, P_FDI_THRESHOLD, P_FDI_ESTIMATED,
 P_RMS_BUF, P_FSUM_PARTIALS,
 # orientation by the speed observer in K2 mode
 P_ORIENT_BY_OBSERVER, P_SPEED_OBS,
 # switching law (clear -1: K2 latched)
 P_FTC_HOLD, P_FTC_CLEAR,
 # safety supervisor
 P_SAFE_TIMEOUT, P_SAFE_SPEED_MAX, P_SAFE_CURRENT_TRIP, P_SAFE_RAMP_STEP,
 # scratch area for an LTI update (offset into S)
 P_SCRATCH,
 P_FIXED) = range(43)

#: An LTI block in P at offset o: n, m, the offset of its state x in S, then
#: Ad (n x n, row by row), Bd (n x m), the first row of Cd (n), of Dd (m).
LTI_N, LTI_M, LTI_X, LTI_COEF = range(4)

# ------------------------------------------------------------------- S: state

(S_PSI_RD, S_THETA, S_OMEGA_FRAME, S_THETA_SLIP,
 S_ENC_THETA_M, S_ENC_RATE, S_ENC_COUNT, S_ENC_LAST, S_ENC_HAS_LAST, S_ENC_PERIODS,
 S_FLUX_INTEGRAL,
 S_K1_TORQUE, S_K1_UNSAT, S_K2_TORQUE, S_K2_UNSAT, S_PAIR_ACTIVE, S_BUMP,
 S_FDI_Y, S_FDI_U_PREV, S_RMS_I, S_RMS_SUMSQ, S_RMS_COUNT, S_RMS_SINCE,
 S_OBS_U_PREV,
 S_FTC_ACTIVE, S_FTC_ALARM_RUN, S_FTC_CLEAR_RUN, S_FTC_LATCHED,
 S_STATE, S_FAULT, S_ENC_MISSING, S_ENC_SEEN, S_CUR_MISSING, S_CUR_SEEN,
 S_RAMP_TORQUE, S_RAMP_DONE, S_ENTERED_SAFE, S_REFUSED_RESETS,
 S_TORQUE_REF, S_TORQUE_APPLIED, S_REASON,
 # the last EcuStatus decision (active, alarm, state, fault); valid after period 0
 S_DEC_VALID, S_DEC_ACTIVE, S_DEC_ALARM, S_DEC_STATE, S_DEC_FAULT,
 S_FIXED) = range(47)

#: Bits of law_period's ``flags``
F_ENCODER, F_CURRENTS, F_RESET, F_ENABLE, F_FDI_ENABLE = 1, 2, 4, 8, 16

#: The signals of one period in ``out``, in :class:`controller.core.EcuSignals` order.
N_SIGNALS = 25

# Integer values of the enumerations (controller.safety, controller.ftc); the
# tests hold them to the IntEnums.
INIT, MAGNETISING, RUN, SAFE_STATE, DISABLED = 0, 1, 2, 3, 4
FAULT_NONE, ENCODER_TIMEOUT, CURRENT_TIMEOUT, OVERSPEED, OVERCURRENT = 0, 1, 2, 3, 4
(R_NONE, R_BELOW, R_HOLDING, R_HOLD_ELAPSED, R_CLEAR_ELAPSED, R_FORCED,
 R_SAFE_STATE) = range(7)
MODE_FTC, MODE_FORCE_K1, MODE_FORCE_K2 = 0, 1, 2
STATUS_EVERY = 10
_TWO_PI = 2.0 * math.pi
_K_ALPHA = math.sqrt(2.0 / 3.0)
_K_BETA = 1.0 / math.sqrt(2.0)


# ------------------------------------------------------------ LTI primitives

@_compiled
def lti_output(P, o, S, xo, u0, u1):
    """First output ``Cd[0] x + Dd[0] u`` of the block at ``P[o]``, x at ``S[xo]``.

    Summed as ``LtiRunner.output1``: from 0.0, ``C x`` by state, then ``D u``
    by input (``u = (u0, u1)``; a one-input block ignores ``u1``).
    """
    n = int(P[o + LTI_N])
    m = int(P[o + LTI_M])
    c = o + LTI_COEF + n * n + n * m
    d = c + n
    y = 0.0
    for i in range(n):
        y += P[c + i] * S[xo + i]
    y += P[d] * u0
    if m > 1:
        y += P[d + 1] * u1
    return y


@_compiled
def lti_next_state(P, o, S, dst, u0, u1):
    """``Ad x + Bd u`` of the block at ``P[o]`` into ``S[dst:dst+n]`` (x unchanged).

    Row sums in ``LtiRunner.update``'s order: 0.0, ``A x`` by state, ``B u`` by input.
    """
    n = int(P[o + LTI_N])
    m = int(P[o + LTI_M])
    xo = int(P[o + LTI_X])
    a = o + LTI_COEF
    b = a + n * n
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += P[a + i * n + j] * S[xo + j]
        s += P[b + i * m] * u0
        if m > 1:
            s += P[b + i * m + 1] * u1
        S[dst + i] = s


@_compiled
def lti_update(P, o, S, u0, u1):
    """Advance the block at ``P[o]`` one period with ``u = (u0, u1)``."""
    n = int(P[o + LTI_N])
    xo = int(P[o + LTI_X])
    sc = int(P[P_SCRATCH])
    lti_next_state(P, o, S, sc, u0, u1)
    for i in range(n):
        S[xo + i] = S[sc + i]


@_compiled
def lti_reset(P, o, S):
    """Zero the state of the block at ``P[o]``."""
    n = int(P[o + LTI_N])
    xo = int(P[o + LTI_X])
    for i in range(n):
        S[xo + i] = 0.0


# ------------------------------------------------------------------ FOC blocks

@_compiled
def wrap_angle(theta):
    """Angle in [0, 2 pi) (rad), as ``controller.foc.wrap_angle``."""
    theta = fmod(theta, _TWO_PI)
    return theta + _TWO_PI if theta < 0.0 else theta


@_compiled
def clarke_park(i_a, i_b, i_c, theta):
    """Power-invariant Clarke, then Park by ``theta`` (rad) -> ``(i_sd, i_sq)`` (A)."""
    i_alpha = _K_ALPHA * (i_a - 0.5 * (i_b + i_c))
    i_beta = _K_BETA * (i_b - i_c)
    c = math.cos(theta)
    s = math.sin(theta)
    return c * i_alpha + s * i_beta, -s * i_alpha + c * i_beta


@_compiled
def encoder_angle_update(P, S, fresh, count):
    """Rotor mechanical angle (rad) from the position count (``EncoderAngle.update``).

    ``fresh`` false: no sample this period (the angle advances at the last rate).
    """
    rpc = P[P_ENC_RAD_PER_COUNT]
    Ts = P[P_TS]
    if not fresh:
        if S[S_ENC_HAS_LAST] != 0.0:
            S[S_ENC_THETA_M] = (S[S_ENC_COUNT] * rpc
                                + S[S_ENC_RATE] * S[S_ENC_PERIODS] * Ts)
            S[S_ENC_PERIODS] += 1.0
        return S[S_ENC_THETA_M]
    c = int(count)
    if S[S_ENC_HAS_LAST] == 0.0:
        S[S_ENC_COUNT] = float(c)
        S[S_ENC_RATE] = 0.0
    else:
        modulus = int(P[P_ENC_MODULUS])
        half = int(P[P_ENC_HALF])
        step = (c - int(S[S_ENC_LAST]) + half) % modulus - half
        S[S_ENC_COUNT] = float(int(S[S_ENC_COUNT]) + step)
        S[S_ENC_RATE] = step * rpc / (S[S_ENC_PERIODS] * Ts)
    S[S_ENC_LAST] = float(c)
    S[S_ENC_HAS_LAST] = 1.0
    S[S_ENC_PERIODS] = 1.0
    S[S_ENC_THETA_M] = S[S_ENC_COUNT] * rpc
    return S[S_ENC_THETA_M]


@_compiled
def flux_observer_align(S, theta_rotor):
    """Frame angle of this period from the rotor's electrical angle: ``theta_rotor + theta_slip``."""
    th = theta_rotor + S[S_THETA_SLIP]
    if th >= _TWO_PI or th < 0.0:
        th = wrap_angle(th)
    S[S_THETA] = th


@_compiled
def flux_observer_update(P, S, i_sd, i_sq, omega_mech):
    """Current model one period (``CurrentModelFluxObserver.update``); returns omega_frame (rad/s)."""
    psi = S[S_PSI_RD]
    psi_min = P[P_OBS_PSI_MIN]
    omega_slip = P[P_OBS_GAIN_SLIP] * i_sq / (psi if psi > psi_min else psi_min)
    omega_frame = P[P_OBS_P] * omega_mech + omega_slip
    a = P[P_OBS_ALPHA]
    Ts = P[P_TS]
    S[S_PSI_RD] = a * psi + (1.0 - a) * P[P_OBS_LM] * i_sd
    th = S[S_THETA] + omega_frame * Ts
    if th >= _TWO_PI or th < 0.0:
        th = wrap_angle(th)
    S[S_THETA] = th
    ts = S[S_THETA_SLIP] + omega_slip * Ts
    if ts >= _TWO_PI or ts < 0.0:
        ts = wrap_angle(ts)
    S[S_THETA_SLIP] = ts
    S[S_OMEGA_FRAME] = omega_frame
    return omega_frame


@_compiled
def flux_controller_step(P, S, psi_ref, psi_rd, i_sd_max):
    """Flux PI with clamping anti-windup -> ``i_sd_ref`` (A) in ``[0, i_sd_max]``."""
    e = psi_ref - psi_rd
    base = (psi_ref * P[P_FLUX_LM_INV] if P[P_FLUX_FF] != 0.0 else 0.0) + P[P_FLUX_KP] * e
    i_unsat = base + S[S_FLUX_INTEGRAL]
    if i_unsat > i_sd_max:
        out = i_sd_max
    elif i_unsat < 0.0:
        out = 0.0
    else:
        out = i_unsat
    if not ((i_unsat >= i_sd_max and e > 0.0) or (i_unsat <= 0.0 and e < 0.0)):
        S[S_FLUX_INTEGRAL] += P[P_FLUX_KI] * e * P[P_TS]
    return out


@_compiled
def torque_limit(P, psi, i_sd_ref):
    """Torque available (N m): ``min(torque_max, k_t psi sqrt(I_max^2 - i_sd^2))`` (the core's form)."""
    current_max = P[P_CURRENT_MAX]
    psi_min = P[P_PSI_MIN]
    psi_eff = psi if psi > psi_min else psi_min
    rest = current_max * current_max - i_sd_ref * i_sd_ref
    t_avail = P[P_K_T] * psi_eff * (libm_pow(rest, 0.5) if rest > 0.0 else 0.0)
    t_max = P[P_TORQUE_MAX]
    return t_max if t_max < t_avail else t_avail


@_compiled
def current_limit(P, torque_ref, i_sd_ref, psi_rd):
    """q-current (A) for ``torque_ref`` within the current circle (``foc.limit_torque_current``)."""
    current_max = P[P_CURRENT_MAX]
    psi_min = P[P_PSI_MIN]
    psi = psi_rd if psi_rd > psi_min else psi_min
    rest = current_max * current_max - i_sd_ref * i_sd_ref
    i_sq_max = math.sqrt(rest) if rest > 0.0 else 0.0
    i_sq = torque_ref / (P[P_K_T] * psi)
    if i_sq > i_sq_max:
        i_sq = i_sq_max
    elif i_sq < -i_sq_max:
        i_sq = -i_sq_max
    return i_sq


# --------------------------------------------------------------- speed control

@_compiled
def speed_controller_step(P, S, o, torque_slot, unsat_slot, e, limit):
    """One controller (``SpeedController.step``): limited torque (N m), state held by anti-windup."""
    n = int(P[o + LTI_N])
    xo = int(P[o + LTI_X])
    sc = int(P[P_SCRATCH])
    y = lti_output(P, o, S, xo, e, 0.0)
    lti_next_state(P, o, S, sc, e, 0.0)
    lim = limit
    if y > lim:
        ys = lim
    elif y < -lim:
        ys = -lim
    else:
        ys = y
    keep = True
    if ys != y and P[P_ANTI_WINDUP] != 0.0:
        y_next = lti_output(P, o, S, sc, e, 0.0)
        if (y > lim and y_next > y) or (y < -lim and y_next < y):
            keep = False
    if keep:
        for i in range(n):
            S[xo + i] = S[sc + i]
    S[unsat_slot] = y
    S[torque_slot] = ys
    return ys


@_compiled
def speed_controllers_step(P, S, e, limit, active):
    """K1 and K2 on the speed error ``e`` (rad/s) within +-``limit`` (N m); the torque of ``active`` (1|2).

    The idle controller tracks the applied torque when the preset asks for
    it (``SpeedControllerPair``); ``bump`` is the step at a switch.
    """
    t1 = speed_controller_step(P, S, int(P[P_K1]), S_K1_TORQUE, S_K1_UNSAT, e, limit)
    t2 = speed_controller_step(P, S, int(P[P_K2]), S_K2_TORQUE, S_K2_UNSAT, e, limit)
    if active != int(S[S_PAIR_ACTIVE]):
        S[S_BUMP] = (t2 - t1) if active == 2 else (t1 - t2)
        S[S_PAIR_ACTIVE] = float(active)
    if active == 1:
        applied = t1
        idle = int(P[P_K2])
        idle_unsat = S[S_K2_UNSAT]
        gain = int(P[P_GAIN2])
    else:
        applied = t2
        idle = int(P[P_K1])
        idle_unsat = S[S_K1_UNSAT]
        gain = int(P[P_GAIN1])
    if gain >= 0:
        # observer-based bumpless transfer: x += L (T_applied - y_idle)
        k = applied - idle_unsat
        n = int(P[idle + LTI_N])
        xo = int(P[idle + LTI_X])
        for i in range(n):
            S[xo + i] = S[xo + i] + P[gain + i] * k
    return applied


@_compiled
def speed_controllers_reset(P, S):
    """Both controllers' states and outputs to zero (active and bump are kept)."""
    lti_reset(P, int(P[P_K1]), S)
    lti_reset(P, int(P[P_K2]), S)
    S[S_K1_TORQUE] = 0.0
    S[S_K1_UNSAT] = 0.0
    S[S_K2_TORQUE] = 0.0
    S[S_K2_UNSAT] = 0.0


# ------------------------------------------------------------------------ FDI

@_compiled
def fsum_window(P, S):
    """CPython's ``math.fsum`` (Shewchuk's exact partials, its half-even fix) of the RMS window."""
    buf = int(P[P_RMS_BUF])
    n_items = int(P[P_FDI_WINDOW])
    ps = int(P[P_FSUM_PARTIALS])
    n = 0
    special_sum = 0.0
    for k in range(n_items):
        x = S[buf + k]
        xsave = x
        i = 0
        for j in range(n):
            y = S[ps + j]
            if abs(x) < abs(y):
                x, y = y, x
            hi = x + y
            yr = hi - x
            lo = y - yr
            if lo != 0.0:
                S[ps + i] = lo
                i += 1
            x = hi
        n = i
        if x != 0.0:
            if not math.isfinite(x):
                if math.isfinite(xsave):
                    raise OverflowError("intermediate overflow in fsum")
                special_sum += xsave
                n = 0
            else:
                S[ps + n] = x
                n += 1
    if special_sum != 0.0:
        return special_sum
    hi = 0.0
    lo = 0.0
    if n > 0:
        n -= 1
        hi = S[ps + n]
        while n > 0:
            x = hi
            n -= 1
            y = S[ps + n]
            hi = x + y
            yr = hi - x
            lo = y - yr
            if lo != 0.0:
                break
        if n > 0 and ((lo < 0.0 and S[ps + n - 1] < 0.0) or (lo > 0.0 and S[ps + n - 1] > 0.0)):
            y = lo * 2.0
            x = hi + y
            yr = x - hi
            if y == yr:
                hi = x
    return hi


@_compiled
def residual_evaluate(P, S, r):
    """Evaluated level of the residual sample ``r``: filter, then abs or moving RMS."""
    fo = int(P[P_FDI_FILTER])
    if fo >= 0:
        f = lti_output(P, fo, S, int(P[fo + LTI_X]), r, 0.0)
        lti_update(P, fo, S, r, 0.0)
    else:
        f = r
    if P[P_FDI_RMS] == 0.0:
        return abs(f)
    sq = f * f
    i = int(S[S_RMS_I])
    n = int(P[P_FDI_WINDOW])
    buf = int(P[P_RMS_BUF])
    S[S_RMS_SUMSQ] += sq - S[buf + i]
    S[buf + i] = sq
    S[S_RMS_I] = float(i + 1 if i + 1 < n else 0)
    if S[S_RMS_COUNT] < n:
        S[S_RMS_COUNT] += 1.0
    since = int(S[S_RMS_SINCE]) + 1
    # a running sum drifts by rounding: re-summed exactly once per window
    if since >= n:
        S[S_RMS_SUMSQ] = fsum_window(P, S)
        since = 0
    S[S_RMS_SINCE] = float(since)
    s = S[S_RMS_SUMSQ]
    return math.sqrt((0.0 if s < 0.0 else s) / n)


@_compiled
def fdi_evaluate(P, S, speed_meas, enabled):
    """Residual, level and alarm from the speed of t_k (``Fdi.evaluate``); alarm as 1.0/0.0."""
    S[S_FDI_Y] = speed_meas
    g = int(P[P_FDI_GEN])
    r = lti_output(P, g, S, int(P[g + LTI_X]), speed_meas, S[S_FDI_U_PREV])
    level = residual_evaluate(P, S, r)
    alarm = enabled and level >= P[P_FDI_THRESHOLD]
    return r, level, alarm


@_compiled
def fdi_update(P, S, torque):
    """Advance the residual generator with the torque (N m) applied over the period."""
    lti_update(P, int(P[P_FDI_GEN]), S, S[S_FDI_Y], torque)
    S[S_FDI_U_PREV] = torque


@_compiled
def fdi_reset(P, S):
    """Generator and evaluator to zero (``Fdi.reset``: the re-sum phase is kept, as there)."""
    lti_reset(P, int(P[P_FDI_GEN]), S)
    fo = int(P[P_FDI_FILTER])
    if fo >= 0:
        lti_reset(P, fo, S)
    buf = int(P[P_RMS_BUF])
    for i in range(int(P[P_FDI_WINDOW])):
        S[buf + i] = 0.0
    S[S_RMS_I] = 0.0
    S[S_RMS_SUMSQ] = 0.0
    S[S_RMS_COUNT] = 0.0
    S[S_FDI_Y] = 0.0
    S[S_FDI_U_PREV] = 0.0


# --------------------------------------------------------------- switching law

@_compiled
def switching_law_step(P, S, alarm, mode):
    """Eq. (1) with hold and clear delays (``SwitchingLaw.step_reason``); returns the reason."""
    if alarm:
        S[S_FTC_ALARM_RUN] += 1.0
        S[S_FTC_CLEAR_RUN] = 0.0
    else:
        S[S_FTC_ALARM_RUN] = 0.0
        S[S_FTC_CLEAR_RUN] += 1.0
    if mode != MODE_FTC:
        S[S_FTC_ACTIVE] = 1.0 if mode == MODE_FORCE_K1 else 2.0
        return R_FORCED
    if S[S_FTC_LATCHED] != 0.0:
        clear = P[P_FTC_CLEAR]
        if clear >= 0.0 and S[S_FTC_CLEAR_RUN] >= clear:
            S[S_FTC_LATCHED] = 0.0
            S[S_FTC_ACTIVE] = 1.0
            return R_CLEAR_ELAPSED
        S[S_FTC_ACTIVE] = 2.0
        return R_HOLD_ELAPSED
    if alarm:
        if S[S_FTC_ALARM_RUN] > P[P_FTC_HOLD]:
            S[S_FTC_LATCHED] = 1.0
            S[S_FTC_ACTIVE] = 2.0
            return R_HOLD_ELAPSED
        S[S_FTC_ACTIVE] = 1.0
        return R_HOLDING
    S[S_FTC_ACTIVE] = 1.0
    return R_BELOW


# ------------------------------------------------------------- safety supervisor

@_compiled
def watchdog_update(P, S, missing_slot, seen_slot, got_usable):
    """One period of a feedback watchdog; True when its timeout is reached."""
    if got_usable:
        S[missing_slot] = 0.0
        S[seen_slot] = 1.0
        return False
    S[missing_slot] += 1.0
    return S[seen_slot] != 0.0 and S[missing_slot] >= P[P_SAFE_TIMEOUT]


@_compiled
def safety_supervisor_step(P, S, t, enable, encoder_ok, currents_ok, speed_meas, i_phase_max,
                           reset_edge):
    """The ECU state machine one period (``SafetySupervisor.step_values``); returns the state."""
    enc_timeout = watchdog_update(P, S, S_ENC_MISSING, S_ENC_SEEN, encoder_ok)
    cur_timeout = watchdog_update(P, S, S_CUR_MISSING, S_CUR_SEEN, currents_ok)
    S[S_ENTERED_SAFE] = 0.0
    state = int(S[S_STATE])
    speed_max = P[P_SAFE_SPEED_MAX]
    current_trip = P[P_SAFE_CURRENT_TRIP]
    if state == SAFE_STATE:
        if not reset_edge:
            return state
        if (S[S_ENC_MISSING] != 0.0 or S[S_CUR_MISSING] != 0.0 or abs(speed_meas) > speed_max
                or i_phase_max > current_trip):
            S[S_REFUSED_RESETS] += 1.0
            return state
        S[S_FAULT] = float(FAULT_NONE)
        state = INIT
        S[S_STATE] = float(INIT)
    if state == INIT:
        if not (S[S_ENC_SEEN] != 0.0 and S[S_CUR_SEEN] != 0.0):
            return state
    fault = FAULT_NONE
    if enc_timeout:
        fault = ENCODER_TIMEOUT
    elif cur_timeout:
        fault = CURRENT_TIMEOUT
    elif abs(speed_meas) > speed_max:
        fault = OVERSPEED
    elif i_phase_max > current_trip:
        fault = OVERCURRENT
    if fault != FAULT_NONE:
        S[S_FAULT] = float(fault)
        S[S_STATE] = float(SAFE_STATE)
        S[S_ENTERED_SAFE] = 1.0
        S[S_RAMP_DONE] = 0.0
        return SAFE_STATE
    if not enable:
        state = DISABLED
    elif t < 0.0:
        state = MAGNETISING
    else:
        state = RUN
    S[S_STATE] = float(state)
    return state


@_compiled
def safety_ramp(P, S):
    """Next torque (N m) of the safe-state ramp towards zero."""
    tq = S[S_RAMP_TORQUE]
    step = P[P_SAFE_RAMP_STEP]
    if tq > step:
        tq -= step
    elif tq < -step:
        tq += step
    else:
        tq = 0.0
        S[S_RAMP_DONE] = 1.0
    S[S_RAMP_TORQUE] = tq
    return tq


@_compiled
def law_restart(P, S):
    """Leaving the safe state: controllers, FDI, observer and switching law start afresh."""
    speed_controllers_reset(P, S)
    S[S_PAIR_ACTIVE] = 1.0
    S[S_FLUX_INTEGRAL] = 0.0
    fdi_reset(P, S)
    lti_reset(P, int(P[P_SPEED_OBS]), S)
    S[S_OBS_U_PREV] = 0.0
    S[S_FTC_ACTIVE] = 1.0
    S[S_FTC_ALARM_RUN] = 0.0
    S[S_FTC_CLEAR_RUN] = 0.0
    S[S_FTC_LATCHED] = 0.0
    S[S_TORQUE_REF] = 0.0
    S[S_TORQUE_APPLIED] = 0.0


# ------------------------------------------------------------------ one period

@_compiled
def law_period(P, S, out, t, flags, ia, ib, ic, speed_meas, position, mode, speed_ref_in,
               flux_ref, e2e_errors, k):
    """The control law of period k on the held inputs; signals into ``out``; returns status_due.

    Parameters
    ----------
    P, S : float64 arrays
        Parameters and state (:func:`build_law`); S is advanced.
    out : float64 array of N_SIGNALS
        The period's :class:`controller.core.EcuSignals`, in field order.
    t : float
        Scenario time (s).
    flags : int
        The period's booleans as bits (:data:`F_ENCODER` ...): a plausible
        EncoderFeedback / PhaseCurrents was taken, a confirmed reset request,
        the bench's enable and FDI enable. One int, because numba types a
        bool argument several times slower than an int or a float.
    ia, ib, ic : float
        Held phase currents (A).
    speed_meas, position : float
        Held speed (rad/s) and position count.
    mode : int
        ControllerMode value.
    speed_ref_in, flux_ref : float
        Set-points (rad/s, Wb).
    e2e_errors : int
        Frames dropped by the checks so far.
    k : int
        Period index (EcuStatus cycle).
    """
    enc = (flags & F_ENCODER) != 0
    cur = (flags & F_CURRENTS) != 0
    reset_edge = (flags & F_RESET) != 0
    enable = (flags & F_ENABLE) != 0
    fdi_enable = (flags & F_FDI_ENABLE) != 0
    i_peak = max(abs(ia), abs(ib), abs(ic))
    prev_state = int(S[S_STATE])
    state = safety_supervisor_step(P, S, t, enable, enc, cur, speed_meas, i_peak, reset_edge)
    if S[S_ENTERED_SAFE] != 0.0:
        S[S_RAMP_TORQUE] = S[S_TORQUE_REF]
        S[S_RAMP_DONE] = 1.0 if S[S_TORQUE_REF] == 0.0 else 0.0
    if prev_state == SAFE_STATE and state != SAFE_STATE:
        law_restart(P, S)
    running = state == RUN
    safe = state == SAFE_STATE

    # field orientation (encoder angle if used), Clarke/Park, current model
    use_encoder = P[P_ENC_USED] != 0.0
    if use_encoder:
        flux_observer_align(S, P[P_POLE_PAIRS] * encoder_angle_update(P, S, enc, position))
    theta = S[S_THETA]
    psi = S[S_PSI_RD]
    i_sd, i_sq = clarke_park(ia, ib, ic, theta)
    omega_orient = S[S_ENC_RATE] if use_encoder else speed_meas
    if P[P_ORIENT_BY_OBSERVER] != 0.0:
        so = int(P[P_SPEED_OBS])
        omega_hat = lti_output(P, so, S, int(P[so + LTI_X]), speed_meas, S[S_OBS_U_PREV])
        if int(S[S_FTC_ACTIVE]) == 2 and running:
            omega_orient = omega_hat
    omega_frame = flux_observer_update(P, S, i_sd, i_sq, omega_orient)

    # FDI output, switching law
    residual, level, alarm = fdi_evaluate(P, S, speed_meas, fdi_enable and running)
    speed_ref = speed_ref_in if running or safe else 0.0
    if running or state == MAGNETISING:
        S[S_REASON] = float(switching_law_step(P, S, alarm, mode))
    elif safe:
        S[S_REASON] = float(R_SAFE_STATE)
    active = int(S[S_FTC_ACTIVE])

    # flux PI, K1/K2, limits
    enable_out = True
    if running or state == MAGNETISING or (safe and S[S_RAMP_DONE] == 0.0):
        i_sd_ref = flux_controller_step(P, S, flux_ref, psi, P[P_CURRENT_MAX])
        t_lim = torque_limit(P, psi, i_sd_ref)
        torque = speed_controllers_step(P, S, speed_ref - speed_meas, t_lim, active)
        if safe:
            torque = safety_ramp(P, S)
        i_sq_ref = current_limit(P, torque, i_sd_ref, psi)
    else:
        # INIT, DISABLED, or the safe state after its ramp: pulses off, controllers cleared
        enable_out = False
        torque = 0.0
        i_sd_ref = 0.0
        i_sq_ref = 0.0
        speed_controllers_reset(P, S)
        S[S_FLUX_INTEGRAL] = 0.0
    S[S_TORQUE_REF] = torque
    torque_applied = P[P_K_T] * psi * i_sq if P[P_FDI_ESTIMATED] != 0.0 else torque
    S[S_TORQUE_APPLIED] = torque_applied
    fdi_update(P, S, torque_applied)
    if P[P_ORIENT_BY_OBSERVER] != 0.0:
        lti_update(P, int(P[P_SPEED_OBS]), S, speed_meas, torque_applied)
        S[S_OBS_U_PREV] = torque_applied

    # signals, and whether EcuStatus is due (cyclic or a changed decision)
    fault = int(S[S_FAULT])
    alarm_f = 1.0 if alarm else 0.0
    due = k % STATUS_EVERY == 0
    if not (S[S_DEC_VALID] != 0.0 and S[S_DEC_ACTIVE] == active and S[S_DEC_ALARM] == alarm_f
            and S[S_DEC_STATE] == state and S[S_DEC_FAULT] == fault):
        due = True
    S[S_DEC_VALID] = 1.0
    S[S_DEC_ACTIVE] = float(active)
    S[S_DEC_ALARM] = alarm_f
    S[S_DEC_STATE] = float(state)
    S[S_DEC_FAULT] = float(fault)
    out[0] = t
    out[1] = speed_ref
    out[2] = speed_meas
    out[3] = torque
    out[4] = S[S_K1_TORQUE]
    out[5] = S[S_K2_TORQUE]
    out[6] = i_sd_ref
    out[7] = i_sq_ref
    out[8] = i_sd
    out[9] = i_sq
    out[10] = flux_ref
    out[11] = psi
    out[12] = 0.0 if theta >= P[P_THETA_WRAP] else theta
    out[13] = omega_frame
    out[14] = residual
    out[15] = level
    out[16] = P[P_FDI_THRESHOLD]
    out[17] = alarm_f
    out[18] = float(active)
    out[19] = float(state)
    out[20] = float(fault)
    out[21] = S[S_REASON]
    out[22] = S[S_BUMP]
    out[23] = float(e2e_errors)
    out[24] = 1.0 if enable_out else 0.0
    return due


def warm_up(P: np.ndarray, S: np.ndarray) -> None:
    """Compile (or load from numba's cache) :func:`law_period` now, outside any timed loop.

    numba compiles at the first call (about 10 s without a cache); the core
    calls this when it is built, so that its first period does not pay it.
    The call runs on copies: the types, not the values, select the code
    (those of :meth:`controller.core.EcuCore._period`'s call).
    """
    law_period(P, S.copy(), np.zeros(N_SIGNALS), 0.0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0.0, 0.0,
               0, 0)


#: every compiled function of the kernel, by name (the tests swap in their Python source)
KERNELS = ("lti_output", "lti_next_state", "lti_update", "lti_reset", "wrap_angle", "clarke_park",
           "encoder_angle_update", "flux_observer_align", "flux_observer_update",
           "flux_controller_step", "torque_limit", "current_limit", "speed_controller_step",
           "speed_controllers_step", "speed_controllers_reset", "fsum_window",
           "residual_evaluate", "fdi_evaluate", "fdi_update", "fdi_reset", "switching_law_step",
           "watchdog_update", "safety_supervisor_step", "safety_ramp", "law_restart",
           "law_period")

#: whether numba compiled the kernel (False: the Python source runs)
COMPILED = hasattr(law_period, "py_func")


# ------------------------------------------------------------------ building

@dataclass(frozen=True)
class LawLayout:
    """Where the preset-sized parts of P and S are (offsets; -1 for an absent part).

    Attributes
    ----------
    k1, k2, fdi_generator, fdi_filter, speed_observer : int
        Offsets in P of the LTI blocks (:data:`LTI_N` ...).
    gain1, gain2 : int
        Offsets in P of K1's and K2's tracking gains.
    rms_buffer, fsum_partials, scratch : int
        Offsets in S of the RMS window, the fsum partials, the LTI scratch.
    n_params, n_state : int
        Sizes of P and S.
    """

    k1: int
    k2: int
    gain1: int
    gain2: int
    fdi_generator: int
    fdi_filter: int
    speed_observer: int
    rms_buffer: int
    fsum_partials: int
    scratch: int
    n_params: int
    n_state: int


def _lti_block(sys) -> list[float]:
    """The coefficients of a ``DiscreteLti`` as an LTI block (state offset filled in later)."""
    n = len(sys.Ad)
    m = len(sys.Dd[0])
    block = [float(n), float(m), -1.0]
    for i in range(n):
        block.extend(float(v) for v in sys.Ad[i])
    for i in range(n):
        block.extend(float(v) for v in sys.Bd[i])
    if n:
        block.extend(float(v) for v in sys.Cd[0])
    block.extend(float(v) for v in sys.Dd[0])
    return block


def build_law(*, Ts, k_t, torque_max, current_max, psi_min, theta_wrap, flux_observer,
              encoder_angle, pole_pairs, flux_controller, speed, fdi, fdi_estimated,
              orient_by_observer, speed_observer, ftc, safety):
    """P, S and the layout from the object path's blocks (their present state included).

    Parameters
    ----------
    Ts : float
        Control period (s).
    k_t, torque_max, current_max, psi_min, theta_wrap : float
        ``p Lm/Lr`` (N m/(Wb A)), limits (N m, A, Wb), the largest angle sent (rad).
    flux_observer : controller.foc.CurrentModelFluxObserver
    encoder_angle : controller.foc.EncoderAngle or None
    pole_pairs : int
    flux_controller : controller.foc.FluxController
    speed : controller.speed_control.SpeedControllerPair
    fdi : controller.fdi.Fdi
    fdi_estimated, orient_by_observer : bool
    speed_observer : controller.speed_control.LtiRunner
    ftc : controller.ftc.SwitchingLaw
    safety : controller.safety.SafetySupervisor

    Returns
    -------
    P, S : numpy.ndarray (float64)
    layout : LawLayout
    """
    P = [0.0] * P_FIXED
    s_len = S_FIXED
    x_slots = []  # (block offset in P, runner) whose states go into S

    def add_lti(runner) -> int:
        nonlocal s_len
        o = len(P)
        P.extend(_lti_block(runner.sys))
        P[o + LTI_X] = float(s_len)
        x_slots.append((s_len, runner))
        s_len += int(P[o + LTI_N])
        return o

    k1 = add_lti(speed.k1.runner)
    k2 = add_lti(speed.k2.runner)
    gain1 = gain2 = -1
    if speed._gain is not None:
        gain1 = len(P)
        P.extend(float(v) for v in speed._gain[0])
        gain2 = len(P)
        P.extend(float(v) for v in speed._gain[1])
    gen = add_lti(fdi.generator)
    ev = fdi.evaluator
    filt = add_lti(ev._filter) if ev._filter is not None else -1
    obs = add_lti(speed_observer)
    rms_buf = s_len
    s_len += ev._n
    partials = s_len
    s_len += ev._n + 2
    scratch = s_len
    s_len += max(int(P[o + LTI_N]) for o in (k1, k2, gen, obs) + ((filt,) if filt >= 0 else ()))
    s_len += 1

    fo = flux_observer
    fc = flux_controller
    P[P_TS] = Ts
    P[P_K_T] = k_t
    P[P_TORQUE_MAX] = torque_max
    P[P_CURRENT_MAX] = current_max
    P[P_PSI_MIN] = psi_min
    P[P_THETA_WRAP] = theta_wrap
    P[P_OBS_ALPHA] = fo._alpha
    P[P_OBS_LM] = fo._Lm
    P[P_OBS_GAIN_SLIP] = fo._gain_slip
    P[P_OBS_P] = float(fo._p)
    P[P_OBS_PSI_MIN] = fo._psi_min
    if encoder_angle is not None:
        P[P_ENC_USED] = 1.0
        P[P_ENC_RAD_PER_COUNT] = encoder_angle._rad_per_count
        P[P_ENC_MODULUS] = float(encoder_angle._modulus)
        P[P_ENC_HALF] = float(encoder_angle._half)
    P[P_POLE_PAIRS] = float(pole_pairs)
    P[P_FLUX_KP] = fc.Kp
    P[P_FLUX_KI] = fc.Ki
    P[P_FLUX_FF] = 1.0 if fc._ff else 0.0
    P[P_FLUX_LM_INV] = fc._Lm_inv
    P[P_ANTI_WINDUP] = 1.0 if speed.k1.anti_windup else 0.0
    P[P_K1] = float(k1)
    P[P_K2] = float(k2)
    P[P_GAIN1] = float(gain1)
    P[P_GAIN2] = float(gain2)
    P[P_FDI_GEN] = float(gen)
    P[P_FDI_FILTER] = float(filt)
    P[P_FDI_RMS] = 1.0 if ev._rms else 0.0
    P[P_FDI_WINDOW] = float(ev._n)
    P[P_FDI_THRESHOLD] = fdi.threshold
    P[P_FDI_ESTIMATED] = 1.0 if fdi_estimated else 0.0
    P[P_RMS_BUF] = float(rms_buf)
    P[P_FSUM_PARTIALS] = float(partials)
    P[P_ORIENT_BY_OBSERVER] = 1.0 if orient_by_observer else 0.0
    P[P_SPEED_OBS] = float(obs)
    P[P_FTC_HOLD] = float(ftc.hold_periods)
    P[P_FTC_CLEAR] = -1.0 if ftc.clear_periods is None else float(ftc.clear_periods)
    sp = safety.spec
    P[P_SAFE_TIMEOUT] = float(sp.feedback_timeout_periods)
    P[P_SAFE_SPEED_MAX] = sp.speed_max
    P[P_SAFE_CURRENT_TRIP] = sp.current_trip
    P[P_SAFE_RAMP_STEP] = safety._ramp_step
    P[P_SCRATCH] = float(scratch)

    S = np.zeros(s_len)
    for xo, runner in x_slots:
        S[xo:xo + len(runner.x)] = runner.x
    S[rms_buf:rms_buf + ev._n] = ev._buf
    S[S_PSI_RD] = fo.psi_rd
    S[S_THETA] = fo.theta
    S[S_OMEGA_FRAME] = fo.omega_frame
    S[S_THETA_SLIP] = fo.theta_slip
    if encoder_angle is not None:
        ea = encoder_angle
        S[S_ENC_THETA_M] = ea.theta_m
        S[S_ENC_RATE] = ea.rate
        S[S_ENC_COUNT] = float(ea._count)
        S[S_ENC_HAS_LAST] = 0.0 if ea._last is None else 1.0
        S[S_ENC_LAST] = 0.0 if ea._last is None else float(ea._last)
        S[S_ENC_PERIODS] = float(ea._periods)
    S[S_FLUX_INTEGRAL] = fc.integral
    S[S_K1_TORQUE] = speed.k1.torque
    S[S_K1_UNSAT] = speed.k1.torque_unsat
    S[S_K2_TORQUE] = speed.k2.torque
    S[S_K2_UNSAT] = speed.k2.torque_unsat
    S[S_PAIR_ACTIVE] = float(speed.active)
    S[S_BUMP] = speed.bump
    S[S_FDI_Y] = fdi._y
    S[S_FDI_U_PREV] = fdi._u_prev
    S[S_RMS_I] = float(ev._i)
    S[S_RMS_SUMSQ] = ev._sumsq
    S[S_RMS_COUNT] = float(ev._count)
    S[S_RMS_SINCE] = float(ev._since_resum)
    S[S_FTC_ACTIVE] = float(int(ftc.active))
    S[S_FTC_ALARM_RUN] = float(ftc._alarm_run)
    S[S_FTC_CLEAR_RUN] = float(ftc._clear_run)
    S[S_FTC_LATCHED] = 1.0 if ftc.latched else 0.0
    S[S_STATE] = float(int(safety.state))
    S[S_FAULT] = float(int(safety.fault))
    S[S_ENC_MISSING] = float(safety.encoder.missing)
    S[S_ENC_SEEN] = 1.0 if safety.encoder.seen else 0.0
    S[S_CUR_MISSING] = float(safety.currents.missing)
    S[S_CUR_SEEN] = 1.0 if safety.currents.seen else 0.0
    S[S_RAMP_TORQUE] = safety.ramp_torque
    S[S_RAMP_DONE] = 1.0 if safety.ramp_done else 0.0
    S[S_ENTERED_SAFE] = 1.0 if safety.entered_safe else 0.0
    S[S_REFUSED_RESETS] = float(safety.refused_resets)
    layout = LawLayout(k1=k1, k2=k2, gain1=gain1, gain2=gain2, fdi_generator=gen,
                       fdi_filter=filt, speed_observer=obs, rms_buffer=rms_buf,
                       fsum_partials=partials, scratch=scratch, n_params=len(P),
                       n_state=s_len)
    return np.array(P, dtype=np.float64), S, layout


# ------------------------------------------------------------------ views

class WatchdogView:
    """``FeedbackWatchdog``'s reading side over the kernel state (``missing``, ``seen``)."""

    __slots__ = ("_S", "_missing", "_seen", "n_periods")

    def __init__(self, S: np.ndarray, missing: int, seen: int, n_periods: int) -> None:
        self._S = S
        self._missing = missing
        self._seen = seen
        self.n_periods = n_periods

    @property
    def missing(self) -> int:
        """Consecutive periods without a usable frame."""
        return int(self._S[self._missing])

    @property
    def seen(self) -> bool:
        """A usable frame has been received once."""
        return bool(self._S[self._seen])

    @property
    def holding(self) -> bool:
        """True while a held (not fresh) value is in use."""
        return self.missing > 0


class SafetyView:
    """``SafetySupervisor``'s reading side over the kernel state (state, fault, watchdogs, ramp)."""

    __slots__ = ("_S", "spec", "encoder", "currents")

    def __init__(self, S: np.ndarray, spec) -> None:
        self._S = S
        self.spec = spec
        n = spec.feedback_timeout_periods
        self.encoder = WatchdogView(S, S_ENC_MISSING, S_ENC_SEEN, n)
        self.currents = WatchdogView(S, S_CUR_MISSING, S_CUR_SEEN, n)

    @property
    def state(self):
        """The ECU state (``controller.safety.EcuState``)."""
        from controller.safety import EcuState

        return EcuState(int(self._S[S_STATE]))

    @property
    def fault(self):
        """The fault code (``controller.safety.FaultCode``)."""
        from controller.safety import FaultCode

        return FaultCode(int(self._S[S_FAULT]))

    @property
    def refused_resets(self) -> int:
        """Reset requests refused because the cause was still there."""
        return int(self._S[S_REFUSED_RESETS])

    @property
    def ramp_torque(self) -> float:
        """The safe-state ramp's present torque (N m)."""
        return float(self._S[S_RAMP_TORQUE])

    @property
    def ramp_done(self) -> bool:
        """The safe-state ramp has reached zero."""
        return bool(self._S[S_RAMP_DONE])

    @property
    def entered_safe(self) -> bool:
        """The safe state was entered in the latest period."""
        return bool(self._S[S_ENTERED_SAFE])


class SwitchingLawView:
    """``SwitchingLaw``'s reading side over the kernel state."""

    __slots__ = ("_S", "hold_periods", "clear_periods")

    def __init__(self, S: np.ndarray, hold_periods: int, clear_periods: int | None) -> None:
        self._S = S
        self.hold_periods = hold_periods
        self.clear_periods = clear_periods

    @property
    def active(self):
        """The active controller (``controller.ftc.ActiveController``)."""
        from controller.ftc import ActiveController

        return ActiveController(int(self._S[S_FTC_ACTIVE]))

    @property
    def latched(self) -> bool:
        """K2 selected by the law (not by the bench)."""
        return bool(self._S[S_FTC_LATCHED])


class SpeedControllerView:
    """One speed controller's outputs in the kernel state (``torque``, ``torque_unsat``)."""

    __slots__ = ("_S", "_torque", "_unsat", "_o", "_P")

    def __init__(self, P: np.ndarray, S: np.ndarray, block: int, torque: int, unsat: int) -> None:
        self._P = P
        self._S = S
        self._o = block
        self._torque = torque
        self._unsat = unsat

    @property
    def torque(self) -> float:
        """Limited output of the latest period (N m)."""
        return float(self._S[self._torque])

    @property
    def torque_unsat(self) -> float:
        """Unlimited output of the latest period (N m)."""
        return float(self._S[self._unsat])

    @property
    def x(self) -> list[float]:
        """The controller's state."""
        n = int(self._P[self._o + LTI_N])
        xo = int(self._P[self._o + LTI_X])
        return self._S[xo:xo + n].tolist()


class SpeedPairView:
    """``SpeedControllerPair``'s reading side over the kernel state (k1, k2, active, bump)."""

    __slots__ = ("_S", "k1", "k2")

    def __init__(self, P: np.ndarray, S: np.ndarray) -> None:
        self._S = S
        self.k1 = SpeedControllerView(P, S, int(P[P_K1]), S_K1_TORQUE, S_K1_UNSAT)
        self.k2 = SpeedControllerView(P, S, int(P[P_K2]), S_K2_TORQUE, S_K2_UNSAT)

    @property
    def active(self) -> int:
        """The controller whose torque was applied last (1|2)."""
        return int(self._S[S_PAIR_ACTIVE])

    @property
    def bump(self) -> float:
        """Torque step at the latest switch (N m)."""
        return float(self._S[S_BUMP])
