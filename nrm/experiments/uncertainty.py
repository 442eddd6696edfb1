"""95 % intervals of the N-RM propagated from the MVC fit.

The MVC fit (:func:`nrm.experiments.mvc.fit_mvc`) gives theta = (M_max
[N.m], T_s [s], fit_min, T_fat [s]) with its 4 x 4 covariance C. Two ways
carry that uncertainty to an N-RM [kg]:

* **Monte Carlo** (:func:`monte_carlo_interval`): draw theta from the
  normal distribution N(theta_hat, C) *restricted to the fit's allowed box*
  (:data:`nrm.experiments.mvc.BOUNDS`): a draw outside the box is rejected
  and drawn again, so the draws follow the truncated normal, which is the
  posterior of theta under the fit's Gaussian approximation with a flat
  prior on the box. The share of rejected draws is reported, and a warning
  is raised when it exceeds :data:`MAX_REJECTED` (the box then cuts the
  normal distribution so much that the interval rests on the bound, not on
  the data - typically a parameter ended at its bound). The interval is
  the 2.5 and 97.5 percentiles of the N-RM over the accepted draws.
* **Linearisation** (:func:`linearised_interval`): the N-RM's gradient g
  with respect to theta by central differences with steps of one standard
  error of each parameter (where the bound is closer than one standard
  error, a one-sided difference of one full standard error on the other
  side, never a step shortened to the distance to the bound), and
  the interval ``estimate +- z sqrt(g' C g)`` with z the normal 97.5 %
  quantile (1.95996). Over a standard error the N-RM is very nearly linear
  in theta (the tests check the linearisation against a Monte Carlo for
  both methods), and it costs 8 evaluations instead of thousands.

:func:`nrm_intervals` is what :func:`nrm.prediction.predict` uses: Monte
Carlo for the closed form (eq. 21 on all draws at once, under 1 us per draw:
:data:`CLOSED_FORM_DRAWS` draws with seed :data:`SEED`, reproducible), and
the linearisation for the iterative simulation (each evaluation is a full
N-RM search through the FMU, about 3 ms; 8 searches at a tolerance of
:data:`GRADIENT_TOLERANCE` kg). The lower 95 % bound (``conservative_kg``,
:data:`CONSERVATIVE_LABEL`) is the lower end of the interval (of the lower
of the two lower ends when both methods are asked), never below 0 kg: a
bound from the fit's noise only, not a safety margin against the model's
error (:data:`CONSERVATIVE_NOTE`). The covariance allows for serially
correlated residuals (:func:`nrm.experiments.mvc.serial_covariance`).

**A parameter at its bound** (as the fit judges it: within 1e-6 of the
box's span) leaves no valid interval: the fit's normal approximation does
not hold there, the truncated Monte Carlo then puts the lower end barely
below the estimate (the box cuts off the lower half of the distribution)
and the one-sided linearisation sees only one side. :func:`nrm_intervals`
then gives no interval and no lower bound, ``valid`` False, and a
warning saying why.

The interval covers the *statistical* uncertainty of the fit only. A model
that does not describe the recording adds a bias it cannot show: fitted
with the paper's eq. (13), an MVC produced by the exact sensor lag of
eq. (12) (as the FMU's) carries a bias of about 0.7 % in M_max and fit_min
for person 2, several standard errors at low noise; fit ``model =
"exact-lag"`` to remove it.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.special import ndtri

from nrm.experiments.mvc import BOUNDS, PARAMETERS
from nrm.limits import is_number
from nrm.experiments.repetition_maximum import simulated_nrm
from nrm.formulas.analytic import check_reps, closed_form_nrm, eq21, eq21_array

LEVEL = 0.95
#: Monte Carlo draws for the closed form's interval, and their seed.
CLOSED_FORM_DRAWS = 4000
SEED = 20240917
#: Bracket width [kg] of the N-RM searches of the linearisation.
GRADIENT_TOLERANCE = 1e-4
#: Share of rejected draws above which an interval is flagged.
MAX_REJECTED = 0.05
APPROACHES = ("monte-carlo", "linearisation")
METHODS = ("closed-form", "simulate")
#: What the lower bound is and is not (the paper's Table 1: predicted
#: against measured 10-RM, 25 % mean and 17 % median absolute error).
CONSERVATIVE_LABEL = "lower 95 % bound (fit uncertainty only)"
CONSERVATIVE_NOTE = (
    "the lower 95 % bound covers only the MVC fit's noise, not the model's error: in the "
    "paper the predicted 10-RM differed from the measured one by 25 % on average (median "
    "17 %); it is not a safety margin, start below it and adjust to the patient")


@dataclass(frozen=True)
class NrmInterval:
    """A two-sided interval of one N-RM [kg].

    Attributes
    ----------
    method : {"closed-form", "simulate"}
        Eq. (21) or the iterative simulation through the FMU.
    approach : {"monte-carlo", "linearisation"}
    reps : int
        N.
    estimate_kg : float
        The N-RM at the fitted theta [kg].
    low_kg, high_kg : float
        The interval's ends [kg].
    level : float
        Its nominal coverage (0.95).
    stdev_kg : float
        Standard deviation of the N-RM [kg] (over the draws, or sqrt(g' C g)).
    draws : int
        Accepted Monte Carlo draws (0 for the linearisation).
    rejected : float
        Share of draws that fell outside the allowed box and were drawn
        again (Monte Carlo), or 0.
    gradient : tuple of float or None
        dN-RM/dtheta [kg per unit of M_max, T_s, fit_min, T_fat] (linearisation).
    warnings : list of str
    steps : tuple of (float, float) or None
        The linearisation's steps ``(down, up)`` per parameter, in its unit
        (0 for a side not stepped to); None for a Monte Carlo interval.
    """

    method: str
    approach: str
    reps: int
    estimate_kg: float
    low_kg: float
    high_kg: float
    level: float
    stdev_kg: float
    draws: int = 0
    rejected: float = 0.0
    gradient: tuple | None = None
    warnings: list = field(default_factory=list)
    steps: tuple | None = None

    @property
    def bounds(self):
        """``[low_kg, high_kg]``."""
        return [self.low_kg, self.high_kg]

    def as_dict(self):
        return {"method": self.method, "approach": self.approach, "reps": self.reps,
                "estimate_kg": self.estimate_kg, "ci_kg": self.bounds, "level": self.level,
                "stdev_kg": self.stdev_kg, "draws": self.draws, "rejected": self.rejected,
                "gradient": None if self.gradient is None else list(self.gradient),
                "warnings": list(self.warnings)}


def covariance_of(fit):
    """The fit's 4 x 4 covariance as an array, checked (finite, symmetric,
    positive semi-definite); ValueError naming what is wrong otherwise."""
    cov = np.asarray(fit.covariance, dtype=float)
    if cov.shape != (4, 4):
        raise ValueError(f"fit.covariance must be 4 x 4 (M_max, T_s, fit_min, T_fat); "
                         f"got shape {cov.shape}")
    if not np.all(np.isfinite(cov)):
        raise ValueError("fit.covariance is not finite (the fit's Jacobian is singular): "
                         "no interval can be propagated")
    cov = 0.5 * (cov + cov.T)
    if np.min(np.linalg.eigvalsh(cov)) < -1e-9 * max(np.max(np.abs(np.diag(cov))), 1e-300):
        raise ValueError("fit.covariance is not positive semi-definite")
    return cov


def _box():
    lo, hi = (np.array(b, dtype=float) for b in zip(*(BOUNDS[k] for k in PARAMETERS)))
    return lo, hi


def theta_draws(theta, covariance, draws, seed=SEED):
    """Draws of theta from N(theta, covariance) restricted to the fit's box.

    Parameters
    ----------
    theta : sequence of 4 float
        (M_max [N.m], T_s [s], fit_min, T_fat [s]).
    covariance : array_like, 4 x 4
        In the same order [products of those units].
    draws : int
        Number of draws wanted (>= 10).
    seed : int
        Seed of numpy's generator.

    Returns
    -------
    samples : ndarray, shape (draws, 4)
        Accepted draws, every one inside :data:`nrm.experiments.mvc.BOUNDS`.
    rejected : float
        Share of all draws made that fell outside the box.
    """
    if isinstance(draws, bool) or not isinstance(draws, (int, np.integer)) or draws < 10:
        raise ValueError(f"draws = {draws!r} is out of range; allowed: whole numbers >= 10")
    theta = np.asarray(theta, dtype=float)
    cov = np.asarray(covariance, dtype=float)
    lo, hi = _box()
    if np.any(theta < lo) or np.any(theta > hi):
        raise ValueError(f"theta = {tuple(theta)} lies outside the fit's allowed box {BOUNDS}")
    rng = np.random.default_rng(seed)
    accepted, made, outside, have = [], 0, 0, 0
    # Rejection sampling of the truncated normal, in batches; give up when
    # the box holds too little of the distribution to fill the sample.
    for _ in range(50):
        batch = rng.multivariate_normal(theta, cov, size=max(draws, 100), method="eigh")
        inside = np.all((batch >= lo) & (batch <= hi), axis=1)
        made += batch.shape[0]
        outside += int(np.count_nonzero(~inside))
        accepted.append(batch[inside])
        have += int(np.count_nonzero(inside))
        if have >= draws:
            break
    if have < draws:
        raise ValueError("the fit's normal distribution lies almost entirely outside the "
                         "allowed parameter box: no interval can be propagated")
    return np.concatenate(accepted)[:draws], outside / made


def _nrm_function(subject, reps, method, fit_tilde, session, tolerance):
    if method == "closed-form" and fit_tilde == "fit_min":
        # Eq. (21) itself, without building a Subject per draw (half the cost):
        # only M_max, fit_min and T_fat vary; T_s does not enter it.
        p = subject.fmu_parameters()
        const = dict(Theta=p["Theta"], r_load=p["r_load"], A1=p["A1"], Omega=p["Omega"],
                     fl=p["fl_bar"], fv=p["fv_bar"], g=p["g"])

        def f(theta):
            return eq21(reps, float(theta[0]), float(theta[3]), float(theta[2]), **const)[1]

        def many(samples):      # eq. (21) on all draws at once (numpy), as eq21 per draw
            return eq21_array(reps, samples[:, 0], samples[:, 3], samples[:, 2], **const)
        f.many = many
    elif method == "closed-form":
        def f(theta):
            return closed_form_nrm(subject.with_theta(*theta), reps, fit_tilde=fit_tilde).load_kg
    elif method == "simulate":
        def f(theta):
            s = subject.with_theta(*theta)
            start = max(closed_form_nrm(s, reps).load_kg, 0.0)
            return simulated_nrm(s, reps, tolerance=tolerance, start_kg=start,
                                 session=session).load_kg
    else:
        raise ValueError(f"method = {method!r} is unknown; allowed: {', '.join(METHODS)}")
    return f


def _centre(subject, fit):
    """theta of ``subject``, which must be the fit's estimate."""
    theta = np.array([subject.M_max, subject.T_s, subject.fit_min, subject.T_fat], dtype=float)
    fitted = np.asarray(fit.theta, dtype=float)
    if not np.allclose(theta, fitted, rtol=1e-9, atol=0.0):
        raise ValueError(f"subject theta {tuple(theta)} is not the fit's estimate "
                         f"{tuple(fitted)}: build the subject from fit.theta")
    return theta


def _check_level(level):
    if not is_number(level):
        raise ValueError(f"level = {level!r} is not a number; allowed: [0.5, 1)")
    if not (math.isfinite(level) and 0.5 <= level < 1.0):
        raise ValueError(f"level = {level!r} is out of range; allowed: [0.5, 1)")
    return float(level)


#: Within this share of a parameter's allowed span of a bound counts as on it
#: (the fit's own rule).
AT_BOUND = 1e-6


def at_bounds(theta):
    """Names and sides (``"lower"``/``"upper"``) of the parameters of theta
    (M_max [N.m], T_s [s], fit_min, T_fat [s]) at a bound of the fit's box."""
    lo, hi = _box()
    out = []
    for i, name in enumerate(PARAMETERS):
        near = AT_BOUND * (hi[i] - lo[i])
        if theta[i] - lo[i] <= near:
            out.append((name, "lower"))
        elif hi[i] - theta[i] <= near:
            out.append((name, "upper"))
    return out


def monte_carlo_interval(subject, reps, fit, method="closed-form", draws=CLOSED_FORM_DRAWS,
                         seed=SEED, level=LEVEL, fit_tilde="fit_min", session=None,
                         tolerance=0.01):
    """Interval of the N-RM [kg] by Monte Carlo over the fit's covariance.

    Parameters
    ----------
    subject : nrm.subject.Subject
        The patient, with theta = ``fit.theta`` (ValueError otherwise).
    reps : int
        N >= 1.
    fit : nrm.experiments.mvc.MvcFit
        Supplies the 4 x 4 covariance of theta (M_max [N.m], T_s [s],
        fit_min, T_fat [s]).
    method : {"closed-form", "simulate"}
        Eq. (21), or the iterative search through the FMU (one search per
        draw, about 3 ms each).
    draws : int
        Accepted draws (>= 10); draws outside the fit's allowed box are
        rejected and drawn again (a truncated normal).
    seed : int
        Seed of the draws (the interval is reproducible).
    level : float
        Coverage of the interval, in [0.5, 1) (default 0.95).
    fit_tilde : see :func:`nrm.formulas.analytic.closed_form_nrm`.
    tolerance : float
        Bracket width of each simulated search [kg].

    Returns
    -------
    NrmInterval
        The percentile interval; ``warnings`` says when more than
        :data:`MAX_REJECTED` of the draws left the box.
    """
    reps = check_reps(reps)
    level = _check_level(level)
    theta = _centre(subject, fit)
    cov = covariance_of(fit)
    f = _nrm_function(subject, reps, method, fit_tilde, session, tolerance)
    samples, rejected = theta_draws(theta, cov, draws, seed)
    many = getattr(f, "many", None)
    values = many(samples) if many else np.array([f(row) for row in samples])
    low, high = np.quantile(values, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    warnings = []
    if rejected > MAX_REJECTED:
        warnings.append(_box_warning(method, rejected))
    return NrmInterval(method, "monte-carlo", reps, float(f(theta)), float(low), float(high),
                       level, float(np.std(values, ddof=1)), int(draws), float(rejected),
                       None, warnings)


def _box_warning(method, rejected):
    return (f"{100 * rejected:.0f} % of the parameter draws for the {method} interval fell "
            "outside the allowed range of theta (a parameter is at or near its bound): the "
            "interval reflects that bound more than the recording")


def linearised_interval(subject, reps, fit, method="simulate", level=LEVEL,
                        fit_tilde="fit_min", session=None, tolerance=GRADIENT_TOLERANCE,
                        centre_kg=None):
    """Interval of the N-RM [kg] by linearisation around the fitted theta.

    The gradient of the N-RM with respect to theta by central differences
    with a step of one standard error per parameter, shortened to stay
    inside the fit's allowed box (one-sided where the estimate sits on a
    bound); then ``estimate +- z sqrt(g' C g)``, z the normal quantile of
    ``(1 + level) / 2``. Where a bound is closer than one standard error,
    the difference is one-sided with a full standard error on the other
    side (``steps`` records them).

    Parameters
    ----------
    subject, reps, fit, method, level, fit_tilde, session :
        As for :func:`monte_carlo_interval`.
    tolerance : float
        Bracket width of the simulated searches [kg] (default 1e-4, well
        below the differences over one standard error).
    centre_kg : float, optional
        Centre the interval on this estimate [kg] (e.g. the prediction's own
        search, to a coarser tolerance) instead of the gradient search's.

    Returns
    -------
    NrmInterval
        ``gradient`` holds g [kg per N.m, s, 1, s]; ``warnings`` says when a
        parameter sits at a bound of the box.
    """
    reps = check_reps(reps)
    level = _check_level(level)
    theta = _centre(subject, fit)
    cov = covariance_of(fit)
    f = _nrm_function(subject, reps, method, fit_tilde, session, tolerance)
    lo, hi = _box()
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    f0 = float(f(theta))
    grad = np.zeros(4)
    steps = []
    warnings = []
    for i in range(4):
        # A central difference of one SE each way; where the bound on one
        # side is closer than one SE, a one-sided difference of one full SE
        # on the other (a step shortened to the distance to the bound can
        # shrink to 1e-6 of the range, below the searches' tolerance).
        h = se[i]
        room_up, room_down = hi[i] - theta[i], theta[i] - lo[i]
        if h <= 0:
            up = down = 0.0
        elif room_up >= h and room_down >= h:
            up = down = h
        elif room_up >= h:
            up, down = h, 0.0
        elif room_down >= h:
            up, down = 0.0, h
        else:    # the box is narrower than one SE on both sides: the wider side, all of it
            up, down = (room_up, 0.0) if room_up >= room_down else (0.0, room_down)
        if h > 0 and (up <= 0 or down <= 0):
            side = "upper" if up <= 0 else "lower"
            warnings.append(f"{PARAMETERS[i]} lies within one standard error of its {side} "
                            f"bound: the {method} interval's linearisation is one-sided there")
        steps.append((float(down), float(up)))
        plus, minus = theta.copy(), theta.copy()
        plus[i] += up
        minus[i] -= down
        if up > 0 and down > 0:
            grad[i] = (f(plus) - f(minus)) / (up + down)
        elif up > 0:
            grad[i] = (f(plus) - f0) / up
        elif down > 0:
            grad[i] = (f0 - f(minus)) / down
    sd = float(math.sqrt(max(grad @ cov @ grad, 0.0)))
    z = float(ndtri((1.0 + level) / 2.0))
    c = f0 if centre_kg is None else float(centre_kg)
    return NrmInterval(method, "linearisation", reps, c, c - z * sd, c + z * sd, level, sd,
                       0, 0.0, tuple(float(g) for g in grad), warnings, tuple(steps))


@dataclass(frozen=True)
class NrmUncertainty:
    """Intervals of one N-RM by the methods asked, and their lower 95 % bound.

    Attributes
    ----------
    closed_form, simulated : NrmInterval or None
        None for a method not asked.
    conservative_kg : float or None
        The lower end of the interval (the lower of both lower ends when
        both methods were asked), at least 0 [kg]: the lower 95 % bound
        from the fit's noise only, not a safety margin against the model's
        error (:data:`CONSERVATIVE_NOTE`). None when no interval could be
        propagated (a singular fit, a parameter at its bound: ``warnings``
        says why).
    warnings : list of str
    valid : bool
        False when the intervals could not be propagated (then both are None).
    """

    closed_form: NrmInterval | None
    simulated: NrmInterval | None
    conservative_kg: float | None
    warnings: list = field(default_factory=list)
    valid: bool = True


def nrm_intervals(subject, reps, fit, method="both", fit_tilde="fit_min", session=None,
                  draws=CLOSED_FORM_DRAWS, seed=SEED, level=LEVEL, simulated_kg=None):
    """The intervals :func:`nrm.prediction.predict` reports.

    Closed form: :func:`monte_carlo_interval` with ``draws`` draws and
    ``seed``; simulation: :func:`linearised_interval` (8 FMU searches).

    Parameters
    ----------
    method : {"both", "closed-form", "simulate"}
    simulated_kg : float, optional
        The simulated N-RM already found [kg]: the simulated interval is
        centred on it.
    Other parameters as for :func:`monte_carlo_interval`.

    Returns
    -------
    NrmUncertainty
    """
    if method not in ("both",) + METHODS:
        raise ValueError(f"method = {method!r} is unknown; allowed: both, {', '.join(METHODS)}")
    reps = check_reps(reps)
    _centre(subject, fit)
    try:
        covariance_of(fit)
    except ValueError as e:      # a singular fit: the prediction stands, without interval
        return NrmUncertainty(None, None, None, [f"no interval: {e}"], valid=False)
    edge = at_bounds(np.asarray(fit.theta, dtype=float))
    if edge:
        names = ", ".join(f"{name} at its {side} bound" for name, side in edge)
        return NrmUncertainty(None, None, None, [
            f"no interval and no lower bound: {names}; there the fit's normal approximation "
            "does not hold and the allowed range cuts off one side of the parameter's "
            "distribution, so an interval would rest on the bound, not on the recording "
            "(a truncated one would put its lower end barely below the estimate)"],
            valid=False)
    cf = sim = None
    warnings = []
    if method in ("both", "closed-form"):
        try:
            cf = monte_carlo_interval(subject, reps, fit, "closed-form", draws=draws,
                                      seed=seed, level=level, fit_tilde=fit_tilde)
        except ValueError as e:  # the box holds almost none of the distribution
            warnings.append(f"no closed-form interval: {e}")
    if method in ("both", "simulate"):
        sim = linearised_interval(subject, reps, fit, "simulate", level=level,
                                  session=session, centre_kg=simulated_kg)
    lows = [iv.low_kg for iv in (cf, sim) if iv is not None]
    warnings += [w for iv in (cf, sim) if iv is not None for w in iv.warnings]
    return NrmUncertainty(cf, sim, max(min(lows), 0.0) if lows else None, warnings)
