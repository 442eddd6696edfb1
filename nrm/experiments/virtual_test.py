"""The virtual N-RM test: trunk, trainer and controller FMUs coupled.

A forward simulation of the experimental N-RM test the paper's section 5
describes, with three FMI 2.0 co-simulation FMUs coupled by the project's
fixed-step master (:class:`nrm.experiments.cosim.System`)::

    controller.a ------------------------------> trunk.a
    trunk.phi, omega, alpha -------------------> trainer.phi, omega, alpha
    trainer.M_load ----------------------------> trunk.M_ext, controller.M_resist
    trunk.phi, omega --------------------------> controller.phi, omega

* ``trunk``: LumbarExtensor in mode 1 (dynamic), own load ``m = 0`` (the
  trainer delivers the load through ``M_ext``), starting on the reference
  motion (``phi0 = A0``, ``omega0 = A1 Omega``), its end stops those of the
  device (the trainer's ``phi_min``/``phi_max``).
* ``trainer``: TrainerDevice with ``m_stack`` the load under test and, unless
  given, the subject's load arm ``r0 = r_load_eff`` (0.22 h_S) and ``g``:
  with no friction, cam or inertia its ``M_load`` is the paper's r_load m g.
* ``controller``: ActivationController with the subject's nominal
  parameters (M_max, fit_min, T_fat, T_rec, fl_bar, fv_bar, the reference
  motion) and the trunk's ``Theta_total`` as its nominal inertia. It ends
  the set by the paper's criterion (``saturation``: the activation the
  motion needs, a_ff, reaches 1, or the unclipped command a_ff + PD
  feedback does, so a trunk weaker than the nominal model ends the set
  too) or the therapist's (``rom``: the trunk misses the range A0 +/- A1
  by more than a tolerance).

The stack's and lever's inertia (``stack_inertia``, ``Theta_lever``) stay
in the trainer by default (``inertia="trainer"``: the trainer adds the
inertial moment to ``M_load`` from the trunk's ``alpha``, one coupling step
late, as a device FMU with its own mass couples); ``inertia="trunk"`` puts
the reflected inertia m_stack r0^2 + Theta_lever into the trunk's
``Theta_device`` instead (exact, no delay; for a constant arm only), and
the controller's nominal inertia includes it through ``Theta_total``.

:func:`virtual_test` runs one set; :func:`virtual_nrm` searches the
heaviest load for which the set reaches N repetitions. SI units: kg, m, s,
rad, N, N.m.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from nrm.experiments.cosim import Connection, System
from nrm.limits import limit

TRUNK, TRAINER, CONTROLLER = "trunk", "trainer", "controller"
FMU_NAMES = {TRUNK: "LumbarExtensor", TRAINER: "TrainerDevice",
             CONTROLLER: "ActivationController"}
STOPS = {"saturation": 1, "rom": 2}
CAUSES = {1: "saturation", 2: "rom"}
INERTIA_ROUTES = ("trainer", "trunk")
#: Coupling step [s] when none is given: the ideal trainer's saturation
#: result moves by < 1 ms in end time from 1 to 100 ms (README).
DEFAULT_STEP = 0.01
#: The sampled PD feedback of the controller is stable for omega_n h < 1
#: (omega_n = 6 rad/s by default); steps are limited to this [s].
MAX_STEP = limit("virtual_step").hi
DEFAULT_MAX_REPS = 30
MAX_REPS = limit("virtual_max_reps").hi
MAX_LOAD = limit("m_stack").hi    # kg, TrainerDevice's m_stack range

CONNECTIONS = (
    Connection((TRUNK, "phi"), (TRAINER, "phi")),
    Connection((TRUNK, "omega"), (TRAINER, "omega")),
    Connection((TRUNK, "alpha"), (TRAINER, "alpha")),
    Connection((TRAINER, "M_load"), (TRUNK, "M_ext")),
    Connection((TRUNK, "phi"), (CONTROLLER, "phi")),
    Connection((TRUNK, "omega"), (CONTROLLER, "omega")),
    Connection((TRAINER, "M_load"), (CONTROLLER, "M_resist")),
    Connection((CONTROLLER, "a"), (TRUNK, "a")),
)

#: Sampled at every communication point: {key in Trajectories: (component, variable)}.
SAMPLED = {
    "phi": (TRUNK, "phi"), "omega": (TRUNK, "omega"), "alpha": (TRUNK, "alpha"),
    "fit": (TRUNK, "fit"), "trunk_reps": (TRUNK, "reps"),
    "trunk_exhausted": (TRUNK, "exhausted"), "t_exhausted": (TRUNK, "t_exhausted"),
    "M_load": (TRAINER, "M_load"), "x_stack": (TRAINER, "x_stack"),
    "a": (CONTROLLER, "a"), "a_ff": (CONTROLLER, "a_ff"),
    "a_ff_peak": (CONTROLLER, "a_ff_peak"), "phi_ref": (CONTROLLER, "phi_ref"),
    "fit_est": (CONTROLLER, "fit_est"), "reps": (CONTROLLER, "reps"),
    "set_over": (CONTROLLER, "set_over"), "stop_cause": (CONTROLLER, "stop_cause"),
    "t_over": (CONTROLLER, "t_over"),
}
VALID = [(c, "valid") for c in (TRUNK, TRAINER, CONTROLLER)]


@dataclass(frozen=True)
class Trajectories:
    """Sampled signals of one virtual test, at the communication points.

    Attributes
    ----------
    time : ndarray
        Communication points [s].
    phi, phi_ref : ndarray
        Trunk extension angle and the controller's reference [rad].
    omega : ndarray
        Trunk angular velocity [rad/s].
    a, a_ff : ndarray
        Activation command and its feed-forward part (the activation the
        motion needs, not clipped) [1].
    fit, fit_est : ndarray
        The trunk's fitness and the controller's estimate of it [1].
    M_load : ndarray
        The trainer's moment on the trunk [N.m].
    x_stack : ndarray
        Height of the weight stack [m].
    """

    time: np.ndarray
    phi: np.ndarray
    phi_ref: np.ndarray
    omega: np.ndarray
    a: np.ndarray
    a_ff: np.ndarray
    fit: np.ndarray
    fit_est: np.ndarray
    M_load: np.ndarray
    x_stack: np.ndarray


@dataclass(frozen=True)
class VirtualTest:
    """Outcome of one virtual set at a fixed load.

    Attributes
    ----------
    load_kg : float
        Stack mass m_stack [kg].
    reps : int
        Repetitions completed, as the controller counts them (whole
        repetitions of 2 pi / Omega before the end; with ``rom`` only those
        whose top was reached).
    t_end : float
        End of the set [s]: the controller's ``t_over`` (saturation: the
        exact time a_ff reached 1, between communication points), or the
        communication point at which ``max_reps`` was reached.
    cause : str
        ``"saturation"``, ``"rom"`` or ``"max_reps"``.
    stop : str
        The stop criterion asked for (``"saturation"`` or ``"rom"``).
    rom_tolerance_deg : float
        Tolerance of the rom criterion [deg].
    step : float
        Coupling step [s].
    max_reps : int
        The run stopped once this many repetitions were done.
    a_ff_peak : float
        Peak of the feed-forward activation until the end [1].
    fit_end : float
        The trunk's fitness at the end [1].
    trunk_reps : int
        Repetitions as the trunk FMU counts them (from its motion).
    trunk_failed : bool
        Whether the trunk FMU reported failure (``exhausted``: a = 1 held
        0.5 s without rising below the top).
    theta_nominal : float
        The controller's nominal inertia, the trunk's Theta_total [kg.m2].
    theta_device : float
        Inertia put into the trunk's Theta_device [kg.m2].
    trainer : dict
        The TrainerDevice parameters used (SI units).
    trajectories : Trajectories
    """

    load_kg: float
    reps: int
    t_end: float
    cause: str
    stop: str
    rom_tolerance_deg: float
    step: float
    max_reps: int
    a_ff_peak: float
    fit_end: float
    trunk_reps: int
    trunk_failed: bool
    theta_nominal: float
    theta_device: float
    trainer: dict
    trajectories: Trajectories = field(repr=False)

    def summary(self):
        """The scalar results as a JSON-ready dict (SI units)."""
        return {"load_kg": self.load_kg, "reps": self.reps, "t_end": self.t_end,
                "cause": self.cause, "stop": self.stop,
                "rom_tolerance_deg": self.rom_tolerance_deg, "step": self.step,
                "max_reps": self.max_reps, "a_ff_peak": self.a_ff_peak,
                "fit_end": self.fit_end, "trunk_reps": self.trunk_reps,
                "trunk_failed": self.trunk_failed, "theta_nominal": self.theta_nominal,
                "theta_device": self.theta_device, "trainer": dict(self.trainer)}


@dataclass(frozen=True)
class Trial:
    """One run of the N-RM search: load [kg], repetitions, end time [s],
    cause, and the excess estimate that steered the search (<= 0: N
    repetitions reached)."""

    load_kg: float
    reps: int
    t_end: float
    cause: str
    excess: float


@dataclass(frozen=True)
class VirtualNRM:
    """Result of the virtual N-RM search.

    Attributes
    ----------
    reps : int
        N.
    load_kg : float
        The virtual N-RM [kg]: the heaviest load found whose set reaches N
        repetitions; the true value lies in ``bracket``.
    bracket : tuple
        ``(reached, not reached)`` loads [kg], at most ``tolerance`` apart
        (``not reached`` None if even the heaviest load searched is done).
    start_kg : float
        First trial load [kg] (default: the inversion-based N-RM).
    stop : str
    step : float
        Coupling step [s].
    feasible : bool
        False if N repetitions fail even without load (``load_kg`` 0).
    evaluations : int
        Virtual sets run.
    trials : tuple of Trial
    message : str
    """

    reps: int
    load_kg: float
    bracket: tuple
    start_kg: float
    stop: str
    step: float
    feasible: bool
    evaluations: int
    trials: tuple
    message: str

    def summary(self):
        return {"nrm_kg": self.load_kg, "reps": self.reps, "bracket": list(self.bracket),
                "start_kg": self.start_kg, "stop": self.stop, "step": self.step,
                "feasible": self.feasible, "evaluations": self.evaluations,
                "trials": [t.__dict__ for t in self.trials], "message": self.message}


# --- checks ------------------------------------------------------------------------

def _real(name, value, lo, hi, unit, open_lo=False, open_hi=False):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value) \
        and (value > lo if open_lo else value >= lo) and (value < hi if open_hi else value <= hi)
    if not ok:
        left, right = "(" if open_lo else "[", ")" if open_hi else "]"
        raise ValueError(f"{name} = {value!r} is out of range; allowed: "
                         f"{left}{lo:g}, {hi:g}{right} {unit}".rstrip())
    return float(value)


def check_step(step):
    """The coupling step [s], in (0, MAX_STEP]."""
    return _real("step", step, 0.0, MAX_STEP, "s", open_lo=True)


def _check_max_reps(max_reps):
    if isinstance(max_reps, bool) or not isinstance(max_reps, int) \
            or not 1 <= max_reps <= MAX_REPS:
        raise ValueError(f"max_reps = {max_reps!r} is out of range; allowed: whole "
                         f"numbers 1..{MAX_REPS}")
    return max_reps


def _check_stop(stop):
    if stop not in STOPS:
        raise ValueError(f"stop = {stop!r} is unknown; allowed: {', '.join(STOPS)}")
    return stop


# --- the coupled system ----------------------------------------------------------------

class VirtualBench:
    """The three FMUs coupled, reusable for many virtual sets.

    Parameters
    ----------
    fmus : dict, optional
        ``{"trunk"|"trainer"|"controller": path}``; missing ones are found
        (or built) by :func:`nrm.fmi.cache.fmu_path`.
    """

    def __init__(self, fmus=None):
        from nrm.fmi.cache import fmu_path
        fmus = dict(fmus or {})
        unknown = set(fmus) - set(FMU_NAMES)
        if unknown:
            raise ValueError(f"unknown components {sorted(unknown)}; allowed: "
                             f"{', '.join(FMU_NAMES)}")
        paths = {c: fmus.get(c) or fmu_path(name) for c, name in FMU_NAMES.items()}
        self.system = System(paths, CONNECTIONS)
        self.paths = paths
        self._derived = {}
        md = self.system.sessions[TRAINER].model_description
        self.trainer_defaults = {v.name: _start_value(v) for v in md.modelVariables
                                 if v.causality == "parameter"}
        self.trainer_variables = {v.name: v for v in md.modelVariables
                                  if v.causality == "parameter"}

    def close(self):
        self.system.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _trunk_derived(self, params):
        """Theta_total [kg.m2], r_load_eff [m] and g [m/s2] of the trunk
        with these parameters, read from the FMU after initialization."""
        key = repr(sorted(params.items()))
        if key not in self._derived:
            if len(self._derived) >= 16:
                self._derived.clear()
            session = self.system.sessions[TRUNK]
            session.start(params)
            self._derived[key] = session.get(["Theta_total", "r_load_eff", "g"])
        return self._derived[key]

    def trainer_parameters(self, subject, load_kg, trainer=None):
        """TrainerDevice parameters for ``subject`` and ``load_kg`` [kg]:
        the FMU's defaults, r0 = the subject's r_load_eff [m], g the
        subject's, then ``trainer`` (by FMU name)."""
        trainer = dict(trainer or {})
        for name in trainer:
            if name == "m_stack":
                raise ValueError("m_stack is the load under test: give it as load_kg, "
                                 "not as a trainer parameter")
            if name not in self.trainer_variables:
                raise ValueError(f"TrainerDevice has no parameter {name!r}; allowed: "
                                 + ", ".join(n for n in self.trainer_variables
                                             if n != "m_stack"))
        base = dict(self.trainer_defaults)
        trunk = dict(subject.fmu_parameters(), mode=1)
        derived = self._trunk_derived(trunk)
        base.update(r0=derived["r_load_eff"], g=subject.parameter("g"))
        base.update(trainer)
        base["m_stack"] = float(load_kg)
        return base

    def parameters(self, subject, load_kg, stop="saturation", rom_tolerance_deg=5.0,
                   trainer=None, inertia="trainer", controller=None):
        """``{component: {parameter: value}}`` of one virtual set."""
        _check_stop(stop)
        _real("rom_tolerance_deg", rom_tolerance_deg, 0.0, 180.0, "deg")
        if inertia not in INERTIA_ROUTES:
            raise ValueError(f"inertia = {inertia!r} is unknown; allowed: "
                             f"{', '.join(INERTIA_ROUTES)}")
        tr = self.trainer_parameters(subject, load_kg, trainer)
        p = subject.fmu_parameters()
        theta_device = 0.0
        if inertia == "trunk":
            if tr["cam_slope"] != 0.0 or tr["cam_curvature"] != 0.0:
                raise ValueError("inertia = 'trunk' puts a constant reflected inertia "
                                 "into Theta_device: it needs a constant arm "
                                 "(cam_slope = cam_curvature = 0)")
            if tr["stack_inertia"]:
                theta_device += tr["m_stack"] * tr["r0"] ** 2
            theta_device += tr["Theta_lever"]
            tr["stack_inertia"], tr["Theta_lever"] = False, 0.0
        trunk = dict(p, mode=1, phi0=p["A0"], omega0=p["A1"] * p["Omega"],
                     phi_min=tr["phi_min"], phi_max=tr["phi_max"],
                     Theta_device=theta_device)
        derived = self._trunk_derived(trunk)
        ctl = {k: p[k] for k in ("A0", "A1", "Omega", "M_max", "fit_min", "T_fat", "T_rec",
                                 "fl_bar", "fv_bar")}
        ctl.update(Theta=derived["Theta_total"], stop=STOPS[stop],
                   rom_tolerance=math.radians(rom_tolerance_deg))
        ctl.update(controller or {})
        return {TRUNK: trunk, TRAINER: tr, CONTROLLER: ctl}

    def run(self, subject, load_kg, stop="saturation", rom_tolerance_deg=5.0, trainer=None,
            step=DEFAULT_STEP, max_reps=DEFAULT_MAX_REPS, inertia="trainer",
            controller=None):
        """One virtual set; see :func:`virtual_test`."""
        load_kg = _real("load_kg", load_kg, 0.0, MAX_LOAD, "kg")
        step = check_step(step)
        max_reps = _check_max_reps(max_reps)
        params = self.parameters(subject, load_kg, stop, rom_tolerance_deg, trainer,
                                 inertia, controller)
        self.system.parameters = params
        period = 2.0 * math.pi / params[CONTROLLER]["Omega"]
        n = int(math.ceil((max_reps + 1) * period / step - 1e-9))
        keys = list(SAMPLED)
        outputs = [SAMPLED[k] for k in keys] + VALID

        def stop_when(row):
            return (row[SAMPLED["set_over"]] or row[SAMPLED["reps"]] >= max_reps
                    or not all(row[v] for v in VALID))

        result = self.system.run(n * step, step, outputs, stop_when=stop_when)
        for comp, var in VALID:
            if not result[(comp, var)][-1]:
                messages = [m for _, _, m in self.system.sessions[comp].messages]
                raise RuntimeError(f"the {FMU_NAMES[comp]} FMU became invalid at t = "
                                   f"{result.time[-1]:.6g} s: "
                                   + (messages[-1] if messages else "no message"))
        col = {k: result[SAMPLED[k]] for k in keys}
        last = {k: v[-1] for k, v in col.items()}
        reps = int(last["reps"])
        if last["set_over"]:
            cause, t_end = CAUSES[int(last["stop_cause"])], float(last["t_over"])
        elif reps >= max_reps:
            cause, t_end = "max_reps", float(result.time[-1])
        else:
            raise RuntimeError(f"the virtual set at {load_kg:g} kg neither ended nor "
                               f"reached {max_reps} repetitions in {n * step:g} s")
        traj = Trajectories(time=result.time, phi=col["phi"], phi_ref=col["phi_ref"],
                            omega=col["omega"], a=col["a"], a_ff=col["a_ff"],
                            fit=col["fit"], fit_est=col["fit_est"], M_load=col["M_load"],
                            x_stack=col["x_stack"])
        return VirtualTest(
            load_kg=load_kg, reps=reps, t_end=t_end, cause=cause, stop=stop,
            rom_tolerance_deg=float(rom_tolerance_deg), step=step, max_reps=max_reps,
            a_ff_peak=float(last["a_ff_peak"]), fit_end=float(last["fit"]),
            trunk_reps=int(last["trunk_reps"]), trunk_failed=bool(last["trunk_exhausted"]),
            theta_nominal=float(params[CONTROLLER]["Theta"]),
            theta_device=float(params[TRUNK]["Theta_device"]),
            trainer={k: v for k, v in params[TRAINER].items()}, trajectories=traj)


def _start_value(v):
    if v.type == "Real":
        return float(v.start)
    if v.type == "Integer":
        return int(v.start)
    if v.type == "Boolean":
        return v.start in (True, "true", "1", 1)
    return v.start


_benches = {}


def shared_bench(fmus=None):
    """The process-wide :class:`VirtualBench` for these FMUs (created once)."""
    key = repr(sorted((fmus or {}).items()))
    if key not in _benches:
        _benches[key] = VirtualBench(fmus)
    return _benches[key]


def virtual_test(subject, load_kg, stop="saturation", rom_tolerance_deg=5.0, trainer=None,
                 step=DEFAULT_STEP, max_reps=DEFAULT_MAX_REPS, inertia="trainer",
                 controller=None, bench=None):
    """One virtual set of the N-RM test at ``load_kg``.

    Parameters
    ----------
    subject : nrm.subject.Subject
    load_kg : float
        Stack mass [kg], in [0, 500].
    stop : str
        ``"saturation"`` (the paper's criterion: a_ff reaches 1) or
        ``"rom"`` (the therapist's: the trunk misses the range A0 +/- A1 by
        more than ``rom_tolerance_deg``).
    rom_tolerance_deg : float
        [deg], default 5.
    trainer : dict, optional
        TrainerDevice parameters by their FMU names (SI units), e.g.
        ``{"cam_slope": -0.2, "F_coulomb": 20.0, "c_visc": 50.0,
        "stack_inertia": True}``; not ``m_stack`` (that is ``load_kg``).
        Default: the ideal trainer (the paper's constant load moment).
    step : float
        Coupling step [s], in (0, 0.1].
    max_reps : int
        The run stops once this many repetitions are done (cause
        ``"max_reps"``).
    inertia : str
        ``"trainer"`` (default) or ``"trunk"``: where the stack's and
        lever's inertia go (module docstring).
    controller : dict, optional
        Overrides of the controller's parameters (e.g. ``omega_n``, ``zeta``).
    bench : VirtualBench, optional
        Default: the process-wide one.

    Returns
    -------
    VirtualTest
    """
    bench = bench or shared_bench()
    return bench.run(subject, load_kg, stop, rom_tolerance_deg, trainer, step, max_reps,
                     inertia, controller)


# --- the N-RM search -------------------------------------------------------------------

def _interp(t, time, values):
    return float(np.interp(t, time, values))


def _window_extreme(traj_t, y, lo, hi, fun):
    sel = (traj_t >= lo - 1e-9) & (traj_t <= hi + 1e-9)
    return fun(y[sel]) if np.any(sel) else None


def saturation_excess(result, reps, period):
    """How far the set at ``result.load_kg`` is from reaching ``reps``
    repetitions by the saturation criterion, as an activation excess [1]:
    the (estimated) peak of a_ff over ``reps`` repetitions minus 1.

    A set that reached them has measured it: a_ff_peak - 1 <= 0. A set that
    ended at t_end in repetition k + 1 has not; there a_ff is about the
    previous repetition's scaled by gamma = a_ff(t_end) / a_ff(t_end - T) =
    1 / a_ff(t_end - T) (the exact crossing time makes this continuous in
    the load), so its peak is gamma times the previous peak; later
    repetitions are extrapolated by the same factor per repetition.
    """
    if result.reps >= reps:
        return min(result.a_ff_peak - 1.0, -1e-12)
    tr = result.trajectories
    k, t_end = result.reps, result.t_end
    if k == 0 or t_end - period < tr.time[0]:
        return 0.5                                  # fails in the first repetition
    a_prev = _interp(t_end - period, tr.time, tr.a_ff)
    p_prev = _window_extreme(tr.time, tr.a_ff, t_end - 1.5 * period, t_end - 0.5 * period,
                             np.max)
    if not (a_prev > 0.0 and p_prev is not None):
        return 0.5
    gamma = max(1.0 / a_prev, 1.0)
    peak = max(p_prev, a_prev) * gamma * gamma ** max(reps - k - 1, 0)
    return max(peak - 1.0, 1e-12)


def _parabola_minimum(t, y):
    """Minimum of the least-squares parabola through (t, y), or None if it
    has no minimum ahead of the first sample."""
    if t.size < 3:
        return None
    c2, c1, c0 = np.polyfit(t - t[-1], y, 2)
    if c2 <= 0.0:
        return None
    tv = -c1 / (2.0 * c2)
    if tv < 0.0:
        return float(y[-1])
    return float(c0 - c1 * c1 / (4.0 * c2))


def rom_excess(result, reps, period, A0, A1):
    """How far the set is from reaching ``reps`` repetitions by the rom
    criterion, as the worst miss of the range in units of A1 [1]: per
    repetition the larger of (top - the highest phi in its rising half) and
    (bottom - the lowest phi after its top), with top = A0 + A1 - tol and
    bottom = A0 - A1 - tol (tol the rom tolerance). <= 0 where the set
    reached ``reps``; for a set that ended, the miss of its last
    repetition (where the trunk sank below the range, its lowest angle
    extrapolated by a parabola through the last 0.3 s). Not extrapolated to
    later repetitions: near the rom N-RM the repetitions fall steeply with
    the load (a set 0.02 kg above it may end after half of them), so any
    failing set is close in load."""
    tol = math.radians(result.rom_tolerance_deg)
    top, bottom = A0 + A1 - tol, A0 - A1 - tol
    tr = result.trajectories
    t, phi = tr.time, tr.phi
    n = max(result.reps + 1, 1) if result.reps < reps else reps
    per_rep = []
    for k in range(1, n + 1):
        t_top = (k - 1) * period + 0.25 * period
        hi = _window_extreme(t, phi, max(0.0, t_top - 0.5 * period), t_top, np.max)
        lo = _window_extreme(t, phi, t_top, t_top + period, np.min)
        miss = []
        if hi is not None and t_top <= t[-1] + 1e-9:
            miss.append(top - hi)
        if lo is not None:
            miss.append(bottom - lo)
        per_rep.append(max(miss) / A1 if miss else -math.inf)
    if result.reps >= reps:
        return min(max(per_rep), -1e-12)
    last = per_rep[-1]
    if phi[-1] < bottom:                            # sank below the range
        sel = t >= result.t_end - 0.3
        low = _parabola_minimum(t[sel], phi[sel])
        low = phi[-1] if low is None else min(low, phi[-1])
        last = max(last, (bottom - low) / A1)
    return max(last, 1e-12)


def inversion_nrm(subject, reps, bench=None):
    """The inversion-based iterative N-RM [kg] (``simulated_nrm``, the
    paper's m_sim), run on the bench's own LumbarExtensor FMU file."""
    from nrm.experiments.repetition_maximum import simulated_nrm
    from nrm.fmi.session import shared_session
    bench = bench or shared_bench()
    return simulated_nrm(subject, reps, tolerance=0.01,
                         session=shared_session(bench.paths[TRUNK])).load_kg


def virtual_nrm(subject, reps, stop="saturation", rom_tolerance_deg=5.0, trainer=None,
                step=DEFAULT_STEP, tolerance=0.02, start_kg=None, inertia="trainer",
                controller=None, max_evaluations=30, bench=None):
    """The heaviest load whose virtual set reaches ``reps`` repetitions.

    Every trial is one :func:`virtual_test` with ``max_reps = reps`` (the
    run stops once the N repetitions are done). The search starts from the
    inversion-based iterative N-RM (``simulated_nrm``, the paper's m_sim)
    unless ``start_kg`` is given, and is steered by a continuous excess
    rather than the integer repetitions: for ``saturation`` the activation
    a_ff would peak at over N repetitions (measured where the set reached
    them, estimated from the exact end time where it did not, see
    :func:`saturation_excess`), for ``rom`` the worst miss of the range
    (:func:`rom_excess`). The load is bracketed by secant steps on the
    excess, then narrowed by secant steps through the last two trials
    (regula falsi or bisection where those leave the bracket or stall),
    every trial at least 0.45 ``tolerance`` inside the bracket, until the
    bracket is at most ``tolerance`` [kg] wide. Which side of the bracket
    a trial lands on is decided by the repetitions reached, never by the
    estimate.

    Parameters are those of :func:`virtual_test`, plus ``reps`` (N >= 1),
    ``tolerance`` [kg] in [0.001, 1] and ``max_evaluations``.

    Returns
    -------
    VirtualNRM
    """
    reps = _check_max_reps(reps)
    _check_stop(stop)
    tolerance = _real("tolerance", tolerance, 0.001, 1.0, "kg")
    step = check_step(step)
    bench = bench or shared_bench()
    p = subject.fmu_parameters()
    period = 2.0 * math.pi / p["Omega"]
    if start_kg is None:
        start_kg = inversion_nrm(subject, reps, bench)
    m0 = min(max(_real("start_kg", start_kg, 0.0, MAX_LOAD, "kg"), 0.0), MAX_LOAD)
    trials = []

    def excess(m):
        if len(trials) >= max_evaluations:
            raise RuntimeError(f"the virtual N-RM search did not converge in "
                               f"{max_evaluations} sets")
        r = bench.run(subject, m, stop, rom_tolerance_deg, trainer, step, reps, inertia,
                      controller)
        if stop == "saturation":
            g = saturation_excess(r, reps, period)
        else:
            g = rom_excess(r, reps, period, p["A0"], p["A1"])
        ok, g = r.reps >= reps, float(g)
        trials.append(Trial(float(m), r.reps, r.t_end, r.cause, g))
        return ok, g

    def done(lo, hi, feasible, message):
        return VirtualNRM(reps, lo, (lo, hi), m0, stop, step, feasible, len(trials),
                          tuple(trials), message)

    lo = hi = None                                   # (load, excess): reached / not
    ok, g = excess(m0)
    if ok:
        lo = (m0, g)
    else:
        hi = (m0, g)
        if m0 == 0.0:
            return done(0.0, 0.0, False, f"too weak for {reps} repetitions even "
                                         "without load")
    # Second trial: the activation grows about in proportion to the load;
    # the rom criterion ends sets a few per cent later than saturation.
    if stop == "saturation":
        m1 = m0 / (1.0 + g)
    else:
        m1 = m0 * (1.03 if ok else 0.97)
    m1 = min(max(m1, 0.7 * m0), 1.3 * m0) if m0 > 0 else 1.0
    if abs(m1 - m0) < tolerance:
        m1 = m0 + (tolerance if ok else -tolerance)
    prev = (m0, g)
    m = min(max(m1, 0.0), MAX_LOAD)
    while lo is None or hi is None:
        ok, g = excess(m)
        if ok:
            lo = (m, g) if lo is None or m > lo[0] else lo
        else:
            hi = (m, g) if hi is None or m < hi[0] else hi
        if hi is not None and lo is None and m <= 0.0:
            return done(0.0, 0.0, False, f"too weak for {reps} repetitions even "
                                         "without load")
        if lo is not None and hi is None and m >= MAX_LOAD:
            return done(MAX_LOAD, None, True, f"{reps} repetitions are reached even at "
                                              f"{MAX_LOAD:g} kg")
        if lo is None or hi is None:     # secant, at most doubling the step
            slope = (g - prev[1]) / (m - prev[0]) if m != prev[0] else 0.0
            dm = -g / slope if slope > 0 else (m - prev[0]) * 2.0
            limit = 2.0 * max(abs(m - prev[0]), tolerance)
            dm = max(-limit, min(limit, dm))
            if abs(dm) < tolerance:
                dm = tolerance if ok else -tolerance
            prev = (m, g)
            m = min(max(m + dm, 0.0), MAX_LOAD)
    lo, hi = _narrow(lo, hi, trials, excess, tolerance, stop)
    return done(lo[0], hi[0], True,
                f"virtual {reps}-RM = {lo[0]:.2f} kg ({stop}; bracket "
                f"{lo[0]:.3f}-{hi[0]:.3f} kg, {len(trials)} sets)")


def _narrow(lo, hi, trials, excess, tolerance, stop):
    """The bracket ``(lo, hi)`` of :func:`virtual_nrm` ((load, excess) that
    reaches / does not reach N) narrowed to ``tolerance`` [kg] by trials
    ``excess(m) -> (reached, excess)``."""
    # The secant through the last two trials where it
    # falls inside the bracket (the excess is nearly linear in the load,
    # measured exactly on the reaching side), else regula falsi between
    # the bracket's ends, bisection when four trials (rom: two) have not
    # halved the bracket. Every trial stays 0.45 tolerance inside the
    # bracket, so a trial just below the root is followed by one just
    # above it.
    width = [hi[0] - lo[0]]
    stall = 4 if stop == "saturation" else 2
    while hi[0] - lo[0] > tolerance:
        a, b = lo[0], hi[0]
        (m1, g1), (m2, g2) = [(t.load_kg, t.excess) for t in trials[-2:]]
        x = m2 - g2 * (m2 - m1) / (g2 - g1) if g2 != g1 else None
        if x is None or not a < x < b:
            x = a - lo[1] * (b - a) / (hi[1] - lo[1]) if hi[1] != lo[1] else 0.5 * (a + b)
        if len(width) >= stall + 1 and width[-1] > 0.5 * width[-stall - 1]:
            x = 0.5 * (a + b)
        margin = min(0.45 * tolerance, 0.25 * (b - a))
        x = min(max(x, a + margin), b - margin)
        ok, g = excess(float(x))
        if ok:
            lo = (float(x), g)
        else:
            hi = (float(x), g)
        width.append(hi[0] - lo[0])
    return lo, hi
