"""Uncertain speed-plant models, performance weights and generalized plants.

The speed loop of the paper (sections 4-5) is the first-order plant

.. math:: G(s) = \\frac{k}{s + a}, \\qquad k = 1/J, \\quad a = f_v/J,

with real parametric uncertainty :math:`k = k_0 (1 + e_k \\delta_k)`,
:math:`a = a_0 (1 + e_a \\delta_a)`, :math:`|\\delta| \\le 1`, and the
neglected delay as an input-multiplicative uncertainty
:math:`G_\\Omega = G (1 + W_p \\Delta_p)`,
:math:`W_p(s) = \\tau_m s / (1 + \\tau_m s / 2)` (eq. 9-10).

The generalized plants are built with :func:`control.interconnect` by
signal name; every block is named.  Channel order (also the order of the
block structure returned by :meth:`GeneralizedPlant.structure`):

====================  ==========================================
inputs                outputs
====================  ==========================================
``w_k``  (δk)         ``z_k``  (torque into the k-uncertainty)
``w_a``  (δa)         ``z_a``  (speed into the a-uncertainty)
``w_p``  (Δp)         ``z_p``  (``Wp`` times the torque reference)
``r``    reference    ``z_e``  (``We`` times the speed error)
``d``    load         ``z_u``  (``Wu`` times the torque reference)
``f``    sensor fault ``e``    (measured speed error, to K)
``u``    torque ref
====================  ==========================================

``f`` (additive speed-sensor fault weighted by ``Wfd``, eq. 16) is only
present in the K2 plant; there, as in eq. 16/19, ``z_e`` weights the
*measured* error (r - ω - Wfd f), otherwise the true error r - ω (a
sensor fault cannot be rejected by feedback, so weighting the true error
would put NP above We(0)·Wfd ≈ 2.1 for every controller).  The load torque enters at the plant input with
the sign of the mechanics, :math:`J \\dot\\omega = T_e - f_v\\omega - T_L`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

__all__ = [
    "SpeedPlantUncertainty",
    "PerformanceWeights",
    "GeneralizedPlant",
    "PAPER_K1_EQ22",
    "PAPER_K2_EQ23",
    "nominal_plant",
    "perturbed_plant",
    "generalized_plant",
    "tf_from_coeffs",
]

#: eq. 22 of the paper, labelled K_mu1 there (docs/findings.md finding 1: labels look swapped).
PAPER_K1_EQ22 = ((15.84, 116.0, 2.573), (1.0, 88.16, 3.604, 0.03654))
#: eq. 23 of the paper, labelled K_mu2 there.
PAPER_K2_EQ23 = ((8.478, 7.833e4, 5.761e5), (1.0, 890.5, 2.834e5, 5305.0))


def tf_from_coeffs(num, den):
    """Continuous-time :class:`control.TransferFunction` from coefficient lists.

    Parameters
    ----------
    num, den : sequence of float
        Coefficients in descending powers of s.

    Returns
    -------
    control.TransferFunction
    """
    import control

    return control.tf(list(map(float, num)), list(map(float, den)))


@dataclass(frozen=True)
class SpeedPlantUncertainty:
    """Nominal mechanics and uncertainty ranges of the speed plant.

    Parameters
    ----------
    J : float
        Nominal inertia (kg·m²), paper section 8.
    fv : float
        Nominal viscous friction (N·m·s/rad).
    e_k : float
        Relative range of k = 1/J.  Test 2 raises J by 20 %, which lowers k by
        16.7 %; the default 0.2 covers it.
    e_a : float
        Relative range of a = fv/J.  Test 2 (J +20 %, fv +30 %) raises a by
        8.3 %; the default 0.3 covers fv +30 % at nominal J as well.
    tau_m : float
        Largest neglected delay (s) in ``Wp``.  Default 2.5 ms: 1.5 control
        periods of 1 ms (sample-and-hold plus one period of computation) and
        about 1 ms of current-loop lag.
    """

    J: float = 0.01
    fv: float = 0.00027
    e_k: float = 0.2
    e_a: float = 0.3
    tau_m: float = 2.5e-3

    @property
    def k0(self) -> float:
        """Nominal gain k0 = 1/J (1/(kg·m²))."""
        return 1.0 / self.J

    @property
    def a0(self) -> float:
        """Nominal pole a0 = fv/J (1/s)."""
        return self.fv / self.J

    def Wp(self):
        """Multiplicative delay weight ``tau_m s / (1 + tau_m s / 2)`` (eq. 10)."""
        return tf_from_coeffs([self.tau_m, 0.0], [self.tau_m / 2.0, 1.0])


@dataclass(frozen=True)
class PerformanceWeights:
    """Performance weights of eq. 20/21 as coefficient tuples.

    Parameters
    ----------
    We : tuple of tuple
        Error weight (num, den).  Paper: (0.3326 s + 3.952)/(s + 0.01875).
    Wu : tuple of tuple
        Control weight (num, den).  Paper: (8e5 s + 9.032e6)/(s + 1.875e8).
    Wd : float
        Load disturbance scale (paper 0.31).
    Wfd : float
        Sensor-fault scale for K2 (paper 0.01).
    """

    We: tuple = ((0.3326, 3.952), (1.0, 0.01875))
    Wu: tuple = ((8e5, 9.032e6), (1.0, 1.875e8))
    Wd: float = 0.31
    Wfd: float = 0.01

    def tf(self, name: str):
        """The named weight as a transfer function (``"We"``, ``"Wu"``, ``"Wd"``, ``"Wfd"``)."""
        value = getattr(self, name)
        if isinstance(value, tuple):
            return tf_from_coeffs(*value)
        return tf_from_coeffs([float(value)], [1.0])

    def with_changes(self, **changes) -> "PerformanceWeights":
        """A copy with some weights replaced."""
        return replace(self, **changes)


@dataclass(frozen=True)
class GeneralizedPlant:
    """Generalized plant P with its channel partition.

    Attributes
    ----------
    P : control.StateSpace
        Inputs ``[w_k, w_a, w_p, r, d, (f), u]``, outputs ``[z_k, z_a, z_p, z_e, z_u, e]``.
    n_delta : int
        Number of uncertainty channels (3: δk, δa, Δp).
    n_perf_in, n_perf_out : int
        Exogenous inputs (r, d[, f]) and performance outputs (z_e, z_u).
    real_params : bool
        Whether δk, δa are real (True) in the analysis structure.
    parametric : int
        How many of the uncertainty channels are the parameters δk, δa
        (scalar, real when ``real_params``), counted from the first; the rest
        are complex scalars (Δp). 2 for the speed plants; the FDI plant of
        :mod:`controller.design.fdi` has δk, δa only.
    """

    P: object
    n_delta: int
    n_perf_in: int
    n_perf_out: int
    nmeas: int = 1
    ncon: int = 1
    real_params: bool = True
    input_names: tuple = field(default=())
    parametric: int = 2
    output_names: tuple = field(default=())

    def structure(self, kind: str = "RP", complex_only: bool = False):
        """The block structure for robust stability, nominal or robust performance.

        Parameters
        ----------
        kind : {"RS", "NP", "RP"}
            RS: diag(δk, δa, Δp); NP: the full performance block only;
            RP: both.
        complex_only : bool
            Treat δk, δa as complex (the D-K synthesis structure).

        Returns
        -------
        BlockStructure
        """
        from .mu import Block, BlockStructure

        real = self.real_params and not complex_only
        unc = [Block(1, 1, real=real and b < self.parametric) for b in range(self.n_delta)]
        perf = [Block(self.n_perf_in, self.n_perf_out, real=False)]
        if kind == "RS":
            return BlockStructure(tuple(unc))
        if kind == "NP":
            return BlockStructure(tuple(perf))
        if kind == "RP":
            return BlockStructure(tuple(unc + perf))
        raise ValueError(f"unknown structure kind {kind!r} (RS, NP or RP)")

    def closed_loop(self, K):
        """Lower LFT N = F_l(P, K) (inputs w, exogenous; outputs z, performance).

        Parameters
        ----------
        K : control.LTI
            Controller from speed error (rad/s) to torque (N·m).

        Returns
        -------
        control.StateSpace
        """
        import control

        Kss = control.ss(K)
        N = self.P.lft(Kss, nu=self.ncon, ny=self.nmeas)
        return N

    def channels(self, kind: str):
        """Input and output indices of N for a structure kind."""
        nd, ni, no = self.n_delta, self.n_perf_in, self.n_perf_out
        if kind == "RS":
            return list(range(nd)), list(range(nd))
        if kind == "NP":
            return list(range(nd, nd + ni)), list(range(nd, nd + no))
        if kind == "RP":
            return list(range(nd + ni)), list(range(nd + no))
        raise ValueError(f"unknown structure kind {kind!r}")


def nominal_plant(unc: SpeedPlantUncertainty = SpeedPlantUncertainty()):
    """Nominal speed plant G(s) = k0/(s + a0) (eq. 6), torque (N·m) to speed (rad/s)."""
    return tf_from_coeffs([unc.k0], [1.0, unc.a0])


def perturbed_plant(unc: SpeedPlantUncertainty, delta_k: float, delta_a: float):
    """G(s) with k = k0(1 + e_k δk) and a = a0(1 + e_a δa) (eq. 7)."""
    k = unc.k0 * (1.0 + unc.e_k * delta_k)
    a = unc.a0 * (1.0 + unc.e_a * delta_a)
    return tf_from_coeffs([k], [1.0, a])


def _mechanics_lft(unc: SpeedPlantUncertainty):
    """The mechanics with the δk, δa channels pulled out, as a named state-space block.

    State ω; inputs [tq (net torque), w_k, w_a]; outputs [omega, z_k, z_a]::

        dω/dt = k0 tq + k0 e_k w_k - a0 ω - a0 e_a w_a
        z_k = tq,  z_a = ω
    """
    import control

    k0, a0 = unc.k0, unc.a0
    A = [[-a0]]
    B = [[k0, k0 * unc.e_k, -a0 * unc.e_a]]
    C = [[1.0], [0.0], [1.0]]
    D = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    return control.ss(A, B, C, D, inputs=["tq", "w_k", "w_a"],
                      outputs=["omega", "z_k", "z_a"], name="G")


def generalized_plant(unc: SpeedPlantUncertainty = SpeedPlantUncertainty(),
                      weights: PerformanceWeights = PerformanceWeights(),
                      with_fault: bool = False) -> GeneralizedPlant:
    """Generalized plant for K1 (Fig. 3, eq. 3) or K2 (Fig. 5, eq. 16).

    Parameters
    ----------
    unc : SpeedPlantUncertainty
        Nominal values and uncertainty ranges.
    weights : PerformanceWeights
        We, Wu, Wd, Wfd.
    with_fault : bool
        Add the additive speed-sensor fault ``f`` weighted by ``Wfd`` (K2).

    Returns
    -------
    GeneralizedPlant
    """
    import control

    G = _mechanics_lft(unc)
    Wp = control.ss(unc.Wp(), inputs="u", outputs="z_p", name="Wp")
    We = control.ss(weights.tf("We"), inputs="e_true", outputs="z_e", name="We")
    Wu = control.ss(weights.tf("Wu"), inputs="u", outputs="z_u", name="Wu")
    Wd = control.ss(weights.tf("Wd"), inputs="d", outputs="tl", name="Wd")
    # actual torque = u + w_p (delay uncertainty); net torque = that - load
    torque = control.summing_junction(inputs=["u", "w_p", "-tl"], output="tq", name="torque_sum")
    err_true = control.summing_junction(inputs=["r", "-omega"], output="e_true", name="err_true")
    blocks = [G, Wp, We, Wu, Wd, torque, err_true]
    if with_fault:
        Wfd = control.ss(weights.tf("Wfd"), inputs="f", outputs="fs", name="Wfd")
        meas = control.summing_junction(inputs=["r", "-omega", "-fs"], output="e", name="meas")
        # eq. 16/19: K2's error weight acts on the measured error (-We S Wfd from f)
        We = control.ss(weights.tf("We"), inputs="e", outputs="z_e", name="We")
        blocks = [G, Wp, We, Wu, Wd, torque, Wfd, meas]
        inputs = ["w_k", "w_a", "w_p", "r", "d", "f", "u"]
    else:
        meas = control.summing_junction(inputs=["r", "-omega"], output="e", name="meas")
        blocks += [meas]
        inputs = ["w_k", "w_a", "w_p", "r", "d", "u"]
    outputs = ["z_k", "z_a", "z_p", "z_e", "z_u", "e"]
    P = control.interconnect(blocks, inplist=inputs, outlist=outputs,
                             inputs=inputs, outputs=outputs, name="P_K2" if with_fault else "P_K1")
    P = control.ss(P)
    n_perf_in = 3 if with_fault else 2
    return GeneralizedPlant(P=P, n_delta=3, n_perf_in=n_perf_in, n_perf_out=2,
                            input_names=tuple(inputs), output_names=tuple(outputs))
