"""Isometric MVC: emulation through the FMU and the fit of eq. (13).

:func:`emulate_mvc` runs the LumbarExtensor FMU in its isometric mode
(``mode = 2``, trunk locked, activation 1) and samples the measured moment,
optionally with Gaussian sensor noise. :func:`fit_mvc` estimates the
fatigue parameters theta = (M_max, T_s, fit_min, T_fat) from a recording by
bounded least squares (eq. 14) with scipy's trust-region-reflective
Levenberg-Marquardt-type solver.
"""

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.special import stdtrit

from nrm.formulas.analytic import (
    mvc_moment, mvc_moment_exact_lag, mvc_moment_exact_lag_jacobian, mvc_moment_jacobian,
)
from nrm.fmi.session import shared_session
from nrm.limits import limit

PARAMETERS = ("M_max", "T_s", "fit_min", "T_fat")
UNITS = {"M_max": "N.m", "T_s": "s", "fit_min": "1", "T_fat": "s"}
#: Physiologically meaningful bounds of theta (the paper's fit_min floor is
#: 0.05): the table's fit_* entries (nrm.limits), inside the FMU's ranges.
BOUNDS = {name: (limit(f"fit_{name}").lo, limit(f"fit_{name}").hi) for name in PARAMETERS}
#: Models that can be fitted: the paper's eq. (13), or eq. (12) solved exactly.
MODELS = ("eq13", "exact-lag")
#: Lag-1 autocorrelation of the residuals above which the fit warns (the
#: effective number of samples is then below a third of the recorded ones),
#: unless the residual RMS is below RESOLUTION_FRACTION of M_max (a sensor's
#: resolution: a noise-free curve's tiny misfit is correlated but immaterial).
CORRELATION_WARNING = 0.5
RESOLUTION_FRACTION = 1e-3


def residual_autocorrelation(resid, starts=(0,)):
    """Lag-1 autocorrelation of the residuals [1], within each recording.

    ``rho = sum r_t r_(t-1) / sum r_t^2`` over consecutive samples of the
    same recording (``starts``: index of each recording's first sample in
    the stacked residuals), clipped to [0, 0.999]: a negative value (rare
    for a sensor, whose filter correlates neighbours positively) is read as
    independent noise, so it never narrows the intervals.
    """
    r = np.asarray(resid, dtype=float)
    den = float(r @ r)
    if den <= 0 or r.size < 3:
        return 0.0
    edges = list(starts) + [r.size]
    num = sum(float(r[a + 1:b] @ r[a:b - 1]) for a, b in zip(edges[:-1], edges[1:]) if b - a > 1)
    return float(min(max(num / den, 0.0), 0.999))


#: Samples per block of :func:`ar1_filter`.
AR1_BLOCK = 32


def ar1_filter(x, rho, block=AR1_BLOCK):
    """``y[0] = x[0]``, ``y[i] = x[i] + rho y[i-1]`` along the first axis of
    ``x`` (shape (n, p)), the first-order recursive filter 1 / (1 - rho z^-1),
    for ``|rho| <= 1``.

    In blocks of ``block`` samples: within each block a lower-triangular
    matrix of powers of rho (one product for all blocks), then what each
    block carries into the next, ``rho^(i+1)`` times the previous block's
    last output; those last outputs are the same filter with rho^block
    over the blocks' own last values, solved the same way. O(n block p) in
    numpy, no loop over the samples (scipy.signal.lfilter does the same in
    C, but importing scipy.signal, which imports scipy.stats, takes about
    half a second of every command that fits a recording). Agrees with the
    sample-by-sample recursion to rounding (tests/test_uncertainty.py).
    A NaN or inf spreads over its whole block (forwards and backwards),
    where the recursion spreads it forwards only: finite input only.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"x has shape {x.shape}; allowed: (n, p), samples along the first axis")
    n = x.shape[0]
    size = min(n, block)
    i = np.arange(size)
    lag = i[:, None] - i[None, :]
    powers = np.where(lag >= 0, rho ** np.maximum(lag, 0), 0.0)
    if n <= block:
        return powers @ x
    count = -(-n // block)
    padded = np.zeros((count * block,) + x.shape[1:])
    padded[:n] = x
    local = np.matmul(powers, padded.reshape((count, block) + x.shape[1:]))
    carried = ar1_filter(local[:, -1], rho ** block, block)
    local[1:] += (rho ** np.arange(1, block + 1))[None, :, None] * carried[:-1, None, :]
    return local.reshape((count * block,) + x.shape[1:])[:n]


def serial_covariance(jac, resid, dof, starts=(0,)):
    """Covariance of least-squares estimates under AR(1) residuals.

    The sandwich ``(J'J)^-1 J' S J (J'J)^-1`` with ``S = s2 R``,
    ``R_ij = rho^|i-j|`` within a recording (0 between recordings), s2 =
    r'r / dof the residuals' variance and rho their lag-1 autocorrelation
    (:func:`residual_autocorrelation`). For independent noise (rho = 0) it
    is the usual ``s2 (J'J)^-1``; for noise correlated over many samples
    and regressors that vary slowly over that span it tends to
    ``(1 + rho) / (1 - rho)`` times it, the effective-sample-size scaling
    n_eff = n (1 - rho) / (1 + rho), but it is exact for AR(1) noise also
    where a column of J varies fast (the sensor's rise, T_s), where the
    plain scaling would overstate the variance. A filtered dynamometer
    signal (first-order low-pass of white sensor noise, sampled) is an
    AR(1) process, which is why this parametric form is chosen over a
    Newey-West kernel estimate, whose bandwidth would have to reach tens
    of samples for rho = 0.95 and which is biased low at such bandwidths.
    ``R J`` is two first-order recursive filters (O(n)).

    Parameters
    ----------
    jac : ndarray, shape (n, 4)
        Jacobian of the model at the estimate [N.m per unit of theta].
    resid : ndarray, shape (n,)
        Residuals [N.m].
    dof : int
        Degrees of freedom of s2 (n - 4).
    starts : sequence of int
        First sample of each recording in the stacked samples.

    Returns
    -------
    cov : ndarray, shape (4, 4)
    rho : float
    """
    jac = np.asarray(jac, dtype=float)
    resid = np.asarray(resid, dtype=float)
    s2 = float(resid @ resid) / max(dof, 1)
    rho = residual_autocorrelation(resid, starts)
    A = np.linalg.inv(jac.T @ jac)
    if rho == 0.0:
        return s2 * A, rho
    edges = list(starts) + [jac.shape[0]]
    rj = np.empty_like(jac)
    for a, b in zip(edges[:-1], edges[1:]):
        seg = jac[a:b]
        fwd = ar1_filter(seg, rho)
        bwd = ar1_filter(seg[::-1], rho)[::-1]
        rj[a:b] = fwd + bwd - seg
    middle = jac.T @ rj
    cov = s2 * (A @ middle @ A)
    return 0.5 * (cov + cov.T), rho


def effective_dof(n, rho, p=4):
    """Degrees of freedom n (1 - rho) / (1 + rho) - p, at least 1."""
    return max(int(math.floor(n * (1.0 - rho) / (1.0 + rho))) - p, 1)


def correlation_warning(rho, n, residual_rms=math.inf, m_max=0.0):
    """The warning for strongly correlated residuals, or None (see
    :data:`CORRELATION_WARNING`; ``residual_rms`` and ``m_max`` in N.m)."""
    if rho <= CORRELATION_WARNING or residual_rms <= RESOLUTION_FRACTION * abs(m_max):
        return None
    n_eff = n * (1.0 - rho) / (1.0 + rho)
    return (CORRELATION_NOTE + f" (lag-1 autocorrelation {rho:.2f}: about {n_eff:.0f} "
            f"independent samples of {n}), as after a device's low-pass filter; the standard "
            "errors and intervals are widened for it (AR(1) covariance)")


#: How the correlation message starts: a note, not a reason to distrust the
#: fit (a curve that does not fit is judged after whitening,
#: nrm.experiments.adequacy.residual_pattern).
CORRELATION_NOTE = "the fit's residuals are correlated from sample to sample"


def is_correlation_note(text):
    """True for the message of :func:`correlation_warning` (also prefixed, as
    a joint fit's ``"joint fit: ..."``)."""
    return CORRELATION_NOTE in text


def set_samples(record, what, stamps):
    """Store ``record.time`` [s] and ``record.moment`` [N.m] of a frozen
    recording as float arrays and check them: 1-D, equal length, at least
    8 samples, finite, time stamps strictly increasing. ``what`` and
    ``stamps`` start the messages (e.g. "an MVC recording")."""
    t = np.asarray(record.time, dtype=float)
    m = np.asarray(record.moment, dtype=float)
    object.__setattr__(record, "time", t)
    object.__setattr__(record, "moment", m)
    if t.ndim != 1 or t.shape != m.shape:
        raise ValueError("time and moment must be 1-D arrays of the same length")
    if t.size < 8:
        raise ValueError(f"{what} needs at least 8 samples; got {t.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(m))):
        raise ValueError(f"{what} contains non-finite values")
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0))
        raise ValueError(f"{stamps} must increase strictly; sample {i + 2} "
                         f"({t[i + 1]:g} s) does not follow {t[i]:g} s")


@dataclass(frozen=True)
class MvcRecording:
    """A sampled MVC moment curve: ``time`` [s] and ``moment`` [N.m]."""

    time: np.ndarray
    moment: np.ndarray

    def __post_init__(self):
        set_samples(self, "an MVC recording", "MVC time stamps")

    def to_csv(self, path):
        """Write ``time_s,moment_Nm`` with a header line to a file name or an
        open text stream (e.g. ``sys.stdout``)."""
        if hasattr(path, "write"):
            self._write_rows(path)
            return
        with open(path, "w", newline="") as f:
            self._write_rows(f)

    def _write_rows(self, f):
        writer = csv.writer(f)
        writer.writerow(["time_s", "moment_Nm"])
        for t, m in zip(self.time, self.moment):
            writer.writerow([repr(float(t)), repr(float(m))])

    @classmethod
    def from_csv(cls, path):
        """Read a ``time_s,moment_Nm`` CSV (header required)."""
        path = Path(path)
        try:
            with open(path, newline="", encoding="utf-8-sig") as f:   # a BOM is dropped
                rows = list(csv.reader(f))
        except FileNotFoundError:
            raise ValueError(f"cannot read {path}: no such file") from None
        except UnicodeDecodeError as e:
            raise ValueError(f"{path}: not UTF-8 text (byte {e.object[e.start]:#04x} at "
                             f"offset {e.start}); save the recording as UTF-8 CSV") from None
        except csv.Error as e:
            raise ValueError(f"{path}: {e}") from None
        if not rows or [c.strip() for c in rows[0]][:2] != ["time_s", "moment_Nm"]:
            raise ValueError(f"{path}: the first line must be the header time_s,moment_Nm")
        try:
            data = np.array([[float(r[0]), float(r[1])] for r in rows[1:] if r], dtype=float)
        except (ValueError, IndexError):
            raise ValueError(f"{path}: every row must hold two numbers (time_s, moment_Nm)") from None
        if data.size == 0:
            raise ValueError(f"{path}: no samples")
        return cls(data[:, 0], data[:, 1])


def emulate_mvc(subject, duration=20.0, rate=100.0, noise=0.0, seed=None, session=None):
    """Emulate an isometric MVC of ``subject`` with the FMU (mode 2).

    Parameters
    ----------
    subject : nrm.subject.Subject
        The person; its theta and T_rec are used.
    duration : float
        Length of the recording [s] (the paper: 20 s).
    rate : float
        Sampling rate [Hz]; ``duration * rate`` must be a whole number.
    noise : float
        Standard deviation of additive Gaussian sensor noise [N.m].
    seed : int, optional
        Seed of the noise generator.

    Returns
    -------
    MvcRecording
        Samples from t = 1/rate to ``duration`` (the sample at t = 0 is the
        sensor's zero and carries no information).
    """
    _positive("duration", duration, "s")
    _positive("rate", rate, "Hz")
    if not (isinstance(noise, (int, float)) and math.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise = {noise!r} is out of range; allowed: [0, inf) N.m")
    n = duration * rate
    if abs(n - round(n)) > 1e-6 or round(n) < 8:
        raise ValueError(f"duration * rate = {n:g} must be a whole number of samples >= 8")
    session = session or shared_session()
    params = dict(subject.fmu_parameters(), mode=2)
    traj = session.simulate(params, duration, 1.0 / rate, ["M_meas"], inputs={"a": 1.0})
    t, moment = traj.time[1:], traj["M_meas"][1:]
    if noise > 0:
        moment = moment + np.random.default_rng(seed).normal(0.0, noise, moment.size)
    return MvcRecording(t, moment)


@dataclass(frozen=True)
class MvcFit:
    """Result of the eq. (13) fit.

    Attributes
    ----------
    M_max, T_s, fit_min, T_fat : float
        Estimates [N.m, s, 1, s].
    stderr : dict
        Standard errors from the Jacobian at the solution, same keys,
        allowing for serially correlated residuals (:func:`serial_covariance`).
    ci95 : dict
        95 % confidence intervals ``(low, high)``, same keys (Student's t
        on the effective number of samples, :func:`effective_dof`).
    covariance : tuple of tuple of float
        4 x 4 covariance of the estimates, rows and columns in the order
        (M_max, T_s, fit_min, T_fat) [SI units of each pair's product];
        infinite where the Jacobian is singular.
    residual_correlation : float
        Lag-1 autocorrelation of the residuals, in [0, 0.999]
        (:func:`residual_autocorrelation`).
    residual_rms : float
        Root-mean-square residual [N.m].
    model : str
        The fitted curve, ``"eq13"`` or ``"exact-lag"``.
    warnings : list of str
        One message per parameter that ended at a bound, and others.
    """

    M_max: float
    T_s: float
    fit_min: float
    T_fat: float
    stderr: dict
    ci95: dict
    residual_rms: float
    n_samples: int
    covariance: tuple = ()
    model: str = "eq13"
    warnings: list = field(default_factory=list)
    residual_correlation: float = 0.0

    @property
    def theta(self):
        """``(M_max, T_s, fit_min, T_fat)``."""
        return (self.M_max, self.T_s, self.fit_min, self.T_fat)

    @property
    def model_bias(self):
        """Relative bias of M_max (up) and fit_min (down) that the model has
        against a first-order sensor: (1 - fit_min) (T_s/T_fat) / (1 - T_s/T_fat)
        for eq. (13) (its product form), 0 for the exact lag."""
        if self.model != "eq13":
            return 0.0
        ratio = self.T_s / self.T_fat
        return (1.0 - self.fit_min) * ratio / abs(1.0 - ratio) if ratio != 1.0 else math.inf

    def as_dict(self):
        return {"M_max": self.M_max, "T_s": self.T_s, "fit_min": self.fit_min,
                "T_fat": self.T_fat, "model_bias": self.model_bias, "stderr": dict(self.stderr),
                "ci95": {k: list(v) for k, v in self.ci95.items()},
                "covariance": [list(r) for r in self.covariance],
                "residual_rms": self.residual_rms, "n_samples": self.n_samples,
                "model": self.model, "residual_correlation": self.residual_correlation,
                "warnings": list(self.warnings)}


def initial_guess(t, m):
    """Starting point of the fit from the curve itself: peak, 63 % times."""
    peak = float(np.max(m))
    i_peak = int(np.argmax(m))
    # Sensor: time to 63 % of the peak.
    above = np.nonzero(m >= 0.632 * peak)[0]
    T_s = float(t[above[0]]) if above.size else 0.1
    tail = m[i_peak:]
    end = float(np.mean(m[-max(3, m.size // 20):]))
    fit_min = min(max(end / peak, 0.1), 0.95)
    # Fatigue: time to fall 63 % of the way from the peak to the end level.
    target = end + 0.368 * (peak - end)
    below = np.nonzero(tail <= target)[0]
    T_fat = float(t[i_peak + below[0]] - t[i_peak]) if below.size else float(t[-1])
    lo, hi = zip(*BOUNDS.values())
    x0 = np.clip([peak, T_s, fit_min, max(T_fat, 0.5)], lo, hi)
    return x0


def fit_mvc(recording, model="eq13"):
    """Fit eq. (13) to an MVC recording (eq. 14), with bounds.

    Parameters
    ----------
    recording : MvcRecording
        Time [s] from the start of the contraction and moment [N.m].
    model : {"eq13", "exact-lag"}
        ``"eq13"`` (default) is the paper's product form, as its Table 1
        was fitted; against a first-order sensor it biases M_max up and
        fit_min down by about (1 - fit_min) (T_s/T_fat) / (1 - T_s/T_fat)
        (:attr:`MvcFit.model_bias`; about 0.7 % for the paper's person 2).
        ``"exact-lag"`` solves the sensor lag of eq. (12) exactly, as the
        FMU's isometric mode emulates it, and has no such bias; its curve
        has a twin with T_s and T_fat exchanged, which is warned about when
        it lies within the bounds (the fit returns the one with T_s < T_fat).

    Returns
    -------
    MvcFit
    """
    t, m = recording.time, recording.moment
    return fit_samples(t, m, model=model)


def fit_samples(t, m, model="eq13", x0=None):
    """Fit eq. (13) (or the exact lag) to samples ``(t, m)`` by bounded least squares.

    The core of :func:`fit_mvc`, also used for several trials fitted
    jointly (their samples stacked, so ``t`` need not increase).

    Parameters
    ----------
    t : array_like
        Time since the onset of the contraction [s], each sample.
    m : array_like
        Measured moment [N.m], same length.
    model : {"eq13", "exact-lag"}
    x0 : sequence of 4 float, optional
        Starting point (M_max [N.m], T_s [s], fit_min, T_fat [s]); default
        from the curve itself (:func:`initial_guess`, needs increasing ``t``).

    Returns
    -------
    MvcFit
    """
    if model not in MODELS:
        raise ValueError(f"model = {model!r} is unknown; allowed: {', '.join(MODELS)}")
    t = np.asarray(t, dtype=float)
    m = np.asarray(m, dtype=float)
    if np.max(m) <= 0:
        raise ValueError("the MVC recording has no positive moment")
    lo, hi = (np.array(b, dtype=float) for b in zip(*BOUNDS.values()))
    x0 = initial_guess(t, m) if x0 is None else np.clip(np.asarray(x0, dtype=float), lo, hi)
    curve = mvc_moment if model == "eq13" else mvc_moment_exact_lag
    model_jacobian = mvc_moment_jacobian if model == "eq13" else mvc_moment_exact_lag_jacobian

    def jacobian(x):
        return model_jacobian(t, *x)

    def solve(start):
        return least_squares(
            lambda x: curve(t, *x) - m, start, jac=jacobian,
            bounds=(lo, hi), method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    result = solve(x0)
    twin_warning = None
    if model == "exact-lag":
        # The exact-lag curve has a twin with T_s and T_fat exchanged: start
        # also from the swapped guess, from a guess for a sensor slower than
        # the fatigue and from the twin of the solution; keep the lowest cost
        # (on a tie the usual ordering T_s < T_fat).
        starts = [_swapped_start(x0, lo, hi), _slow_sensor_start(x0, lo, hi)]
        twin = exact_lag_twin(result.x)
        if twin is not None and _inside(twin, lo, hi):
            starts.append(np.array(twin))
        for start in starts:
            other = solve(np.clip(start, lo, hi))
            if _better(other, result):
                result = other
        twin = exact_lag_twin(result.x)
        if twin is not None and _inside(twin, lo, hi):
            if twin[1] < twin[3] and result.x[1] > result.x[3]:
                # The twin reproduces the same curve: prefer T_s < T_fat.
                result = solve(np.array(twin))
                twin = exact_lag_twin(result.x)
            if twin is not None:
                twin_warning = (
                    "T_s and T_fat cannot be told apart: the exact-lag curve with T_s and "
                    "T_fat exchanged, M_max = {:.4g} N.m, T_s = {:.4g} s, fit_min = {:.4g}, "
                    "T_fat = {:.4g} s, is the same curve and lies within the bounds; the fit "
                    "gives the one with T_s < T_fat (check the sensor's time constant "
                    "separately)".format(*twin))
    x = result.x
    n, p = t.size, 4
    resid = result.fun
    dof = max(n - p, 1)
    jac = model_jacobian(t, *x)
    # Recordings stacked for a joint fit start where the time goes back.
    starts = [0] + [int(i) + 1 for i in np.nonzero(np.diff(t) <= 0)[0]]
    rho = 0.0
    try:
        cov, rho = serial_covariance(jac, resid, dof, starts)
        se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        cov = np.full((p, p), np.inf)
        se = np.full(p, np.inf)
    # Student's t quantile (as scipy.stats.t.ppf) on the effective samples.
    q = float(stdtrit(effective_dof(n, rho, p), 0.975))
    warnings = []
    for i, name in enumerate(PARAMETERS):
        span = hi[i] - lo[i]
        for bound, side in ((lo[i], "lower"), (hi[i], "upper")):
            if abs(x[i] - bound) <= 1e-6 * span:
                extra = ""
                if name == "fit_min" and side == "lower":
                    extra = (": the moment declines almost linearly, which the fatigue "
                             "model (13) does not describe; N-RM predictions from this "
                             "fit are unreliable")
                unit = "" if UNITS[name] == "1" else f" {UNITS[name]}"
                warnings.append(f"{name} ended at its {side} bound {bound:g}{unit}{extra}")
    if not result.success:
        warnings.append(f"the fit did not converge: {result.message}")
    note = correlation_warning(rho, n, float(np.sqrt(np.mean(resid ** 2))), float(x[0]))
    if note:
        warnings.append(note)
    if twin_warning:
        warnings.append(twin_warning)
    return MvcFit(M_max=float(x[0]), T_s=float(x[1]), fit_min=float(x[2]), T_fat=float(x[3]),
                  stderr={k: float(v) for k, v in zip(PARAMETERS, se)},
                  ci95={k: (float(v - q * s), float(v + q * s))
                        for k, v, s in zip(PARAMETERS, x, se)},
                  residual_rms=float(np.sqrt(np.mean(resid ** 2))),
                  n_samples=int(n),
                  covariance=tuple(tuple(float(c) for c in row) for row in cov), model=model,
                  warnings=warnings, residual_correlation=float(rho))


def exact_lag_twin(theta):
    """The other theta with the same exact-lag curve, or None (T_s = T_fat).

    The curve is A (1 - e^(-t/T_s)) + C (e^(-t/T_fat) - e^(-t/T_s)) with
    A = M_max fit_min, C = M_max (1 - fit_min) / (1 - T_s/T_fat); with T_s
    and T_fat exchanged, A' = A and C' = -(A + C) give the same function,
    so M_max' = A + C' (T_s - T_fat)/T_s and fit_min' = A / M_max'.

    Parameters
    ----------
    theta : sequence of 4 float
        (M_max [N.m], T_s [s], fit_min, T_fat [s]).

    Returns
    -------
    tuple of 4 float or None
    """
    M_max, T_s, fit_min, T_fat = (float(v) for v in theta)
    if T_s == T_fat:
        return None
    A = M_max * fit_min
    C = M_max * (1.0 - fit_min) * T_fat / (T_fat - T_s)
    C2 = -(A + C)
    M2 = A + C2 * (T_s - T_fat) / T_s
    if M2 == 0:
        return None
    return (M2, T_fat, A / M2, T_s)


def _inside(theta, lo, hi):
    return bool(np.all(np.asarray(theta) >= lo) and np.all(np.asarray(theta) <= hi))


def _swapped_start(x0, lo, hi):
    """The starting point with T_s and T_fat exchanged (for a slow sensor)."""
    x = np.array(x0, dtype=float)
    x[1], x[3] = x0[3], x0[1]
    return np.clip(x, lo, hi)


def _slow_sensor_start(x0, lo, hi):
    """A starting point for T_s > T_fat: the curve's 63 % time is then the
    sensor's, the fatigue is faster (0.3 of it) and hidden in the rise, and
    the peak is about fit_min M_max (fit_min 0.5)."""
    return np.clip([2.0 * x0[0], x0[1], 0.5, 0.3 * x0[1]], lo, hi)


def _better(new, old):
    """Whether least-squares result ``new`` beats ``old``: a clearly lower
    cost, or the same cost with T_s < T_fat where ``old`` has T_s > T_fat."""
    scale = max(old.cost, new.cost, 1e-300)
    if new.cost < old.cost - 1e-9 * scale - 1e-24:
        return True
    return abs(new.cost - old.cost) <= 1e-9 * scale + 1e-24 and new.x[1] < new.x[3] < old.x[1]


def _positive(name, value, unit):
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} = {value!r} is out of range; allowed: (0, inf) {unit}")
