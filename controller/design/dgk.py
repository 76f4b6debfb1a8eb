"""DG-K iteration: mu-synthesis that treats δk and δa as real (D and G scalings).

The complex D-K iteration (:mod:`controller.design.dk`) bounds mu as if δk,
δa could be complex, which is conservative where the real parameters bind.
The mixed upper bound of Fan, Tits and Doyle has, for scalar blocks, the
LMI form (Young's "multiplier" form)

.. math:: M^H X_z M + j (E M - M^H E^T) - \\beta^2 X_w \\preceq 0,

``X = diag(x_i) > 0`` on every block, ``E`` holding a real ``y_i`` for each
real scalar block. Per block this reads
``x_i |z_i|^2 - 2 y_i Im(conj(w_i) z_i) - beta^2 x_i |w_i|^2``, which is
``|a_i z_i + b_i w_i|^2 - |d_i w_i|^2`` with

.. math:: |a_i|^2 = x_i, \\quad b_i = -j (y_i / x_i) a_i, \\quad
          |d_i|^2 = \\beta^2 x_i + y_i^2 / x_i,

so the mixed condition is ``||(A M + B) D^{-1}|| <= 1``: an H∞ condition on
the plant scaled by ``ẑ = A z + B w``, ``ŵ = D w`` (a J-spectral factor of the
multiplier written out per scalar block). The K step is ``hinfsyn`` on that
plant.

Steps of one iteration:

1. closed loop of the present K; AB13MD mixed bound on the grid;
2. per frequency, the (x, y) that minimise beta in the LMI form
   (:func:`lmi_scalings`, Nelder-Mead from AB13MD's D scales; the beta it
   reaches equals AB13MD's bound, a check of both, see the tests);
3. fits: ``a_i``, ``d_i`` stable minimum-phase magnitude fits
   (:func:`controller.design.dk.fit_magnitude`); ``b_i`` a stable rational
   fit of the complex data ``-j (y_i/x_i) a_i(jω)`` with fixed real poles
   (:func:`fit_stable`);
4. K step on the scaled plant, then the new K's mixed peak.

Simplification, stated: ``-j y/x`` is an imaginary, odd function of ω,
which no stable rational function matches exactly (its real part is zero on
the whole axis), so ``b_i`` is a band-limited least-squares approximation;
where the fit is off the K step optimises a slightly different bound. Every
iterate is therefore judged by the exact mixed bound of its closed loop
(AB13MD), never by the H∞ level, and the best iterate is returned (the
starting complex D-K controller included), so the iteration cannot report a
gain it did not make.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DGKStep", "DGKResult", "lmi_scalings", "fit_stable", "dg_scaled_plant",
           "dgk_iteration", "performance_floor"]


@dataclass(frozen=True)
class DGKStep:
    """One DG-K iteration: H∞ level of the scaled plant, mixed mu peak of the closed loop."""

    iteration: int
    gamma: float
    mu_peak_mixed: float
    mu_peak_complex: float
    omega_peak: float
    controller_order: int


@dataclass(frozen=True)
class DGKResult:
    """Result of :func:`dgk_iteration`.

    Attributes
    ----------
    K : control.StateSpace
        Controller with the lowest mixed mu peak (possibly the start).
    log : tuple of DGKStep
        Iteration 0 is the starting controller.
    best : DGKStep
    """

    K: object
    log: tuple
    best: DGKStep


def _block_index(structure):
    """Per block: its z rows, its w columns (slices) and whether it is real."""
    return list(zip(structure.row_slices(), structure.col_slices(),
                    [b.real for b in structure.blocks]))


def _beta2(M, x, y, blocks):
    """Smallest beta**2 with the LMI form feasible for these x (all blocks) and y (real blocks)."""
    nz, nw = M.shape
    xz = np.empty(nz)
    xw = np.empty(nw)
    E = np.zeros((nw, nz))
    yi = iter(y)
    for (rs, cs, real), xb in zip(blocks, x):
        xz[rs] = xb
        xw[cs] = xb
        if real:
            E[cs.start, rs.start] = next(yi)
    H = M.conj().T @ (xz[:, None] * M) + 1j * (E @ M - M.conj().T @ E.T)
    s = 1.0 / np.sqrt(xw)
    return float(np.linalg.eigvalsh(s[:, None] * H * s[None, :])[-1])


def lmi_scalings(M, structure, d0=None, gamma_max: float = 50.0):
    """Mixed-mu scalings (x, y) of one matrix in the LMI form, and the beta they give.

    Parameters
    ----------
    M : (n_z, n_w) ndarray
        Complex matrix (closed loop at one frequency, RP channels).
    structure : BlockStructure
        Scalar real blocks, scalar or full complex blocks; the last block is
        the normalising one (``x = 1``).
    d0 : ndarray, optional
        Start: D scales per block (AB13MD's), ``x = d**2``.
    gamma_max : float
        Bound on ``|y_i/x_i|`` in units of ``||M||_2``: a real block with no
        coupling has an undetermined ratio that would run away.

    Returns
    -------
    beta : float
        Upper bound of mu reached (equals AB13MD's bound at convergence).
    x : ndarray
        Per block, ``x[-1] = 1``.
    y : ndarray
        Per real block.
    """
    from scipy.optimize import minimize

    blocks = _block_index(structure)
    nb = len(blocks)
    nr = sum(1 for b in blocks if b[2])
    real_idx = [k for k, b in enumerate(blocks) if b[2]]
    d0 = np.ones(nb) if d0 is None else np.maximum(np.asarray(d0, float), 1e-6)
    scale = max(float(np.linalg.norm(M, 2)), 1e-12)

    def unpack(v):
        x = np.r_[np.exp(np.clip(v[:nb - 1], -30, 30)), 1.0]
        g = gamma_max * np.tanh(v[nb - 1:] / gamma_max)
        return x, g * x[real_idx] * scale

    def f(v):
        x, y = unpack(v)
        return _beta2(M, x, y, blocks)

    v = np.r_[np.log(d0[:-1] ** 2), np.zeros(nr)]
    for tol in (1e-6, 1e-9):
        res = minimize(f, v, method="Nelder-Mead",
                       options={"xatol": tol, "fatol": tol * scale * scale, "maxiter": 6000,
                                "maxfev": 12000})
        v = res.x
    x, y = unpack(v)
    return float(np.sqrt(max(res.fun, 0.0))), x, y


def fit_stable(omega, values, poles):
    """Least-squares fit ``r0 + sum r_k/(s + p_k)`` of complex data, real residues, fixed poles.

    Parameters
    ----------
    omega : array_like
        Frequencies (rad/s), positive.
    values : array_like
        Complex values at ``s = jω``.
    poles : array_like
        Positive reals p_k (poles at -p_k): the fit is stable by construction.

    Returns
    -------
    control.TransferFunction
    """
    import control

    s = 1j * np.asarray(omega, float)
    v = np.asarray(values, complex)
    p = np.asarray(poles, float)
    basis = np.column_stack([np.ones_like(s)] + [1.0 / (s + pk) for pk in p])
    # relative weighting: every decade counts, not only where |v| is large
    w = 1.0 / np.maximum(np.abs(v), 1e-3 * np.max(np.abs(v)) + 1e-300)
    A = np.vstack([(basis * w[:, None]).real, (basis * w[:, None]).imag])
    rhs = np.r_[(v * w).real, (v * w).imag]
    r, *_ = np.linalg.lstsq(A, rhs, rcond=None)
    sys = control.tf([r[0]], [1.0])
    for rk, pk in zip(r[1:], p):
        sys = sys + control.tf([rk], [1.0, pk])
    return sys


def _response(sys, omega):
    """Complex frequency response of a SISO system on *omega* (rad/s)."""
    return np.array([complex(np.squeeze(sys(1j * w))) for w in omega])


def _diag(systems):
    import control

    return control.append(*[control.ss(s) for s in systems])


def dg_scaled_plant(gp, a, b, d, beta):
    """The scaled plant ``ẑ = A z + B w``, ``ŵ = D w`` for the RP channels of *gp*.

    Parameters
    ----------
    gp : GeneralizedPlant
    a, d : sequence of LTI
        SISO scalings of the uncertainty blocks (δk, δa, Δp).
    b : sequence of LTI
        SISO cross terms of the real blocks (δk, δa).
    beta : float
        Level: the performance block gets ``a = 1``, ``d = beta``.

    Returns
    -------
    control.StateSpace
        Inputs ``[ŵ, u]``, outputs ``[ẑ, y]``; ``||F_l(P̂, K)||∞ <= 1``
        means the mixed condition at *beta* holds on the fitted scalings.
    """
    import control

    structure = gp.structure("RP")
    unc_blocks = structure.blocks[:gp.n_delta]
    real = [k for k, blk in enumerate(unc_blocks) if blk.real]
    if any((blk.n_w, blk.n_z) != (1, 1) for blk in unc_blocks) or real != list(range(len(real))):
        raise ValueError("dg_scaled_plant needs scalar uncertainty blocks with the real ones first "
                         "(the channel order of controller/design/models.py)")
    if len(b) != len(real):
        raise ValueError(f"{len(real)} real blocks but {len(b)} cross terms b")
    P = control.ss(gp.P)
    nd, npi, npo = gp.n_delta, gp.n_perf_in, gp.n_perf_out
    nw, nz = nd + npi, nd + npo
    ny, nu = gp.nmeas, gp.ncon
    A, B, C, D = (np.asarray(m, float) for m in (P.A, P.B, P.C, P.D))
    # [w; u] -> [z; w; y]
    C_aug = np.vstack([C[:nz], np.zeros((nw, A.shape[0])), C[nz:]])
    D_aug = np.vstack([D[:nz], np.hstack([np.eye(nw), np.zeros((nw, nu))]), D[nz:]])
    P_aug = control.ss(A, B, C_aug, D_aug)
    one = control.tf([1.0], [1.0])
    A_blk = _diag(list(a) + [one] * npo)
    nr = len(b)
    S_w = np.zeros((nr, nw))
    S_z = np.zeros((nz, nr))
    for k in range(nr):  # real blocks are the first ones, 1x1 each (models.py channel order)
        S_w[k, k] = 1.0
        S_z[k, k] = 1.0
    if nr:
        B_blk = control.ss([], [], [], S_z) * _diag(b) * control.ss([], [], [], S_w)
    else:  # no real block: plain D-K scaling
        B_blk = control.ss([], [], [], np.zeros((nz, nw)))
    left = _diag([A_blk, B_blk, control.ss([], [], [], np.eye(ny))])
    sum_ = control.ss([], [], [], np.block([
        [np.eye(nz), np.eye(nz), np.zeros((nz, ny))],
        [np.zeros((ny, 2 * nz)), np.eye(ny)]]))
    D_inv = _diag([1 / di for di in d] + [control.tf([1.0 / beta], [1.0])] * npi)
    right = _diag([D_inv, control.ss([], [], [], np.eye(nu))])
    Phat = sum_ * left * P_aug * right
    return control.minreal(Phat, verbose=False)


def dgk_iteration(gp, K0, omega=None, max_iter: int = 4, d_order: int = 2, n_poles: int = 8,
                  rel_tol: float = 0.002, progress=None) -> DGKResult:
    """DG-K iteration from a starting controller (the complex D-K result).

    Parameters
    ----------
    gp : GeneralizedPlant
        With ``real_params`` (δk, δa real in the analysis structure).
    K0 : control.LTI
        Starting controller.
    omega : array_like, optional
        Grid (default 60 points 1e-3 .. 1e5 rad/s).
    max_iter : int
    d_order : int
        Order of the magnitude fits a_i, d_i.
    n_poles : int
        Fixed real poles of the b_i fits, log-spaced over the grid.
    rel_tol : float
        Stop when the mixed peak improved by less than this fraction.
    progress : callable, optional
        Called with each :class:`DGKStep`.

    Returns
    -------
    DGKResult
    """
    import control

    from .dk import fit_magnitude
    from .mu import frequency_response, mu_sweep

    omega = np.geomspace(1e-3, 1e5, 60) if omega is None else np.asarray(omega, float)
    st_m = gp.structure("RP")
    st_c = gp.structure("RP", complex_only=True)
    i, o = gp.channels("RP")
    real_blocks = [k for k, blk in enumerate(st_m.blocks) if blk.real]
    poles = np.geomspace(omega[0], omega[-1], n_poles)

    def judge(K, it, gamma):
        H = frequency_response(gp.closed_loop(K), omega)[:, o][:, :, i]
        sw = mu_sweep(H, st_m, omega, lower=False)
        swc = mu_sweep(H, st_c, omega, lower=False)
        step = DGKStep(iteration=it, gamma=float(gamma), mu_peak_mixed=sw.peak_upper,
                       mu_peak_complex=swc.peak_upper, omega_peak=sw.omega_peak,
                       controller_order=int(control.ss(K).nstates))
        if progress is not None:
            progress(step)
        return step, H, sw

    step, H, sw = judge(K0, 0, float("nan"))
    log, best, bestK = [step], step, K0
    for it in range(1, max_iter + 1):
        beta = sw.peak_upper
        xs, ys = [], []
        for k in range(len(omega)):
            _, x, y = lmi_scalings(H[k], st_m, d0=sw.d[k])
            xs.append(x)
            ys.append(y)
        xs, ys = np.array(xs), np.array(ys)
        xs = np.clip(xs, 1e-4, 1e4)  # as in D-K: an uncoupled channel's scale is undetermined
        a = [fit_magnitude(omega, np.sqrt(xs[:, blk]), d_order) for blk in range(gp.n_delta)]
        # Tried and not kept: d from the fitted a and b (|d|^2 = beta^2 |a|^2 +
        # |b|^2) instead of its own fit; the first K step got worse (K1 mixed
        # peak 1.043 instead of 0.978, K2 0.932 instead of 0.637).
        d = []
        for blk in range(gp.n_delta):
            mag2 = beta ** 2 * xs[:, blk]
            if blk in real_blocks:
                mag2 = mag2 + ys[:, real_blocks.index(blk)] ** 2 / xs[:, blk]
            d.append(fit_magnitude(omega, np.sqrt(mag2), d_order))
        b = []
        for r, blk in enumerate(real_blocks):
            a_resp = _response(a[blk], omega)
            b.append(fit_stable(omega, -1j * ys[:, r] / xs[:, blk] * a_resp, poles))
        Phat = dg_scaled_plant(gp, a, b, d, beta)
        try:
            K, _, gamma, _ = control.hinfsyn(Phat, gp.nmeas, gp.ncon)
        except Exception as exc:  # slycot refuses ill-posed scaled plants
            if progress is not None:
                progress(f"DG-K {it}: hinfsyn failed on the scaled plant ({exc}); stopping")
            break
        step, H_new, sw_new = judge(K, it, gamma)
        log.append(step)
        if step.mu_peak_mixed < best.mu_peak_mixed:
            improved = best.mu_peak_mixed - step.mu_peak_mixed
            best, bestK = step, K
            H, sw = H_new, sw_new
            if improved < rel_tol * log[0].mu_peak_mixed:
                break
        else:
            break
    return DGKResult(K=bestK, log=tuple(log), best=best)


def performance_floor(gp) -> float:
    """The lowest RP mu peak any controller can reach: the nominal H∞ optimum.

    RP mu at each frequency is at least the NP mu, which for the full
    performance block is σ̄ of the performance channels, so every K has
    ``peak RP mu >= ||N_perf||∞ >= gamma_opt`` of the H∞ problem with the
    uncertainty channels removed; no scaling, complex or real, gets below it.
    Two approximations, both small: ``hinfsyn`` returns a γ at or just above
    the optimum (its bisection tolerance), and a peak read on a grid can sit
    just below the true norm.
    """
    import control

    P = control.ss(gp.P)
    nd = gp.n_delta
    ins = list(range(nd, P.ninputs))
    outs = list(range(nd, P.noutputs))
    A, B, C, D = (np.asarray(m, float) for m in (P.A, P.B, P.C, P.D))
    Pn = control.ss(A, B[:, ins], C[outs, :], D[np.ix_(outs, ins)])
    _, _, gamma, _ = control.hinfsyn(Pn, gp.nmeas, gp.ncon)
    return float(gamma)
