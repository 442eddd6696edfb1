"""A fixed-step co-simulation master over fmpy FMU instances.

:class:`System` couples FMI 2.0 co-simulation FMUs (one
:class:`nrm.fmi.session.FmuSession` each) through output-to-input
connections, optionally with a linear transformation ``factor * x +
offset`` (as SSP's LinearTransformation). At every communication point it
propagates the connections in an order that respects each FMU's declared
direct feedthrough (``ModelStructure/Outputs/@dependencies``; an output
without the attribute depends on every input), so an FMU whose outputs
depend on its inputs at the same instant (a trainer device's load moment
from the trunk's angle) is read only after its inputs are set; a cycle of
such dependencies (an algebraic loop) is an error. Then every FMU takes
the same step (all inputs held over it). Time in s, values in the FMUs'
own (SI) units.
"""

import contextlib
from dataclasses import dataclass, field

import numpy as np

from nrm.fmi.session import FmuError, FmuSession


class AlgebraicLoopError(ValueError):
    """The connections form a loop of direct feedthrough."""


@dataclass(frozen=True)
class Connection:
    """``dst = factor * src + offset``; ends are ``(component, variable)``."""

    src: tuple
    dst: tuple
    factor: float = 1.0
    offset: float = 0.0


@dataclass
class CosimResult:
    """Sampled outputs of a run: ``time`` [s] and ``values[(component, variable)]``."""

    time: np.ndarray
    values: dict = field(default_factory=dict)
    stopped_early: bool = False

    def __getitem__(self, key):
        return self.values[tuple(key)]


class System:
    """FMUs coupled by connections, run with a fixed communication step.

    Parameters
    ----------
    components : dict
        ``{name: fmu_path}``; each gets its own instance.
    connections : list of Connection
    parameters : dict, optional
        ``{name: {variable: value}}`` set before initialization.
    """

    def __init__(self, components, connections, parameters=None):
        self.sessions = {}
        for name, path in components.items():
            try:
                self.sessions[name] = FmuSession(path, instance_name=name)
            except Exception as e:
                self.close()
                text = " ".join(str(e).split()) or type(e).__name__
                if isinstance(e, FmuError):
                    raise FmuError(f"component {name!r}: {text}", e.status, e.messages) from e
                raise RuntimeError(f"component {name!r}: {text}") from e
        self.parameters = {name: dict(values) for name, values in (parameters or {}).items()}
        for name in self.parameters:
            if name not in self.sessions:
                raise ValueError(f"parameters for unknown component {name!r}; "
                                 f"components: {', '.join(self.sessions)}")
        self.connections = list(connections)
        for c in self.connections:
            for end, causality in ((c.src, ("output",)), (c.dst, ("input",))):
                comp, var = end
                if comp not in self.sessions:
                    raise ValueError(f"connection {c.src} -> {c.dst}: unknown component {comp!r}")
                v = self.sessions[comp].variables.get(var)
                if v is None:
                    raise ValueError(f"connection {c.src} -> {c.dst}: {comp} has no variable {var!r}")
                if v.causality not in causality:
                    raise ValueError(f"connection {c.src} -> {c.dst}: {comp}.{var} is "
                                     f"{v.causality}, not {causality[0]}")
        self.order = self._propagation_order()
        self.stages = self._stages()
        self._exchange_calls = None

    # --- structure -------------------------------------------------------

    def _feedthrough(self, comp):
        """``{output: set of inputs it depends on directly}`` for ``comp``."""
        md = self.sessions[comp].model_description
        inputs = {v.name for v in md.modelVariables if v.causality == "input"}
        deps = {}
        for unknown in md.outputs:
            if unknown.dependencies is None:
                deps[unknown.variable.name] = set(inputs)
            else:
                deps[unknown.variable.name] = {d.name for d in unknown.dependencies} & inputs
        return deps

    def _propagation_order(self):
        """Connections sorted so that a feedthrough output is read after the
        inputs it depends on are set (Kahn's algorithm)."""
        feed = {comp: self._feedthrough(comp) for comp in self.sessions}
        pending = list(self.connections)
        done_inputs = set()
        into = {}
        for c in self.connections:
            into.setdefault(c.dst, []).append(c)
        order = []
        while pending:
            ready = []
            for c in pending:
                comp, out = c.src
                needed = {(comp, i) for i in feed[comp].get(out, ())}
                if all(n in done_inputs or n not in into for n in needed):
                    ready.append(c)
            if not ready:
                loop = ", ".join(f"{c.src[0]}.{c.src[1]} -> {c.dst[0]}.{c.dst[1]}" for c in pending)
                raise AlgebraicLoopError(f"algebraic loop through direct feedthrough: {loop}")
            for c in ready:
                pending.remove(c)
                order.append(c)
            done_inputs |= {c.dst for c in ready}
        return order

    def _stages(self):
        """The ordered connections cut into stages: within a stage no source
        output depends on an input set in the same stage, so each stage
        reads every source component once and writes every destination
        component once (the values are those of a one-by-one propagation in
        the same order, with far fewer FMI calls)."""
        feed = {comp: self._feedthrough(comp) for comp in self.sessions}
        stages, current, written = [], [], set()
        for c in self.order:
            comp, out = c.src
            if {(comp, i) for i in feed[comp].get(out, ())} & written:
                stages.append(current)
                current, written = [], set()
            current.append(c)
            written.add(c.dst)
        if current:
            stages.append(current)
        staged = []
        for stage in stages:
            reads = {}
            for c in stage:
                names = reads.setdefault(c.src[0], [])
                if c.src[1] not in names:
                    names.append(c.src[1])
            staged.append((reads, stage))
        return staged

    # --- running ---------------------------------------------------------

    def _exchange(self):
        """``exchange()``: the propagation of :attr:`stages` through the
        sessions' prepared calls (:meth:`FmuSession.getter`,
        :meth:`FmuSession.setter`), made once per system: per stage the same
        FMI calls in the same order, and the same values, as reading each
        source with :meth:`FmuSession.get`, computing ``factor * x +
        offset`` and writing each destination with :meth:`FmuSession.set`
        (a master's per-step Python is most of a run over native FMUs)."""
        if self._exchange_calls is not None:
            return self._exchange_calls
        plan = []
        for reads, stage in self.stages:
            getters, where = [], {}
            for comp, names in reads.items():
                for position, var in enumerate(names):
                    where[(comp, var)] = (len(getters), position)
                getters.append(self.sessions[comp].getter(names))
            writes = {}
            for c in stage:
                writes.setdefault(c.dst[0], {})[c.dst[1]] = c
            setters = [(self.sessions[comp].setter(list(into)),
                        [(*where[c.src], c.factor, c.offset) for c in into.values()])
                       for comp, into in writes.items()]
            plan.append((getters, setters))

        def exchange():
            for getters, setters in plan:
                got = [get() for get in getters]
                for set_values, sources in setters:
                    set_values([factor * got[g][p] + offset for g, p, factor, offset in sources])
        self._exchange_calls = exchange
        return exchange

    def _propagate(self):
        with contextlib.ExitStack() as held:
            for session in self.sessions.values():
                held.enter_context(session.lock)
            self._exchange()()

    def start(self, start_time=0.0):
        """Initialize every component: the connected values are exchanged in
        initialization mode, in dependency order (an input an FMU reads at
        fmi2ExitInitializationMode, say the motion a controller freezes for
        the first step, is the connected output's initial value), then once
        more after it."""
        for name, session in self.sessions.items():
            session.enter_initialization(self.parameters.get(name, {}),
                                         start_time=start_time)
        self._propagate()
        for session in self.sessions.values():
            session.exit_initialization()
        self._propagate()
        self.time = start_time

    def step(self, h):
        for session in self.sessions.values():
            session.step(h)
        self.time += h
        self._propagate()

    def run(self, stop_time, step, outputs, start_time=0.0, stop_when=None):
        """Run from ``start_time`` to ``stop_time`` [s] with communication
        step ``step`` [s], sampling ``outputs`` (a list of ``(component,
        variable)``) at every communication point.

        ``stop_when(values)``, if given, is called with the sampled values
        ``{(component, variable): value}`` after every step; a true result
        ends the run there (``stopped_early``).
        """
        if not (step > 0.0 and np.isfinite(step)):
            raise ValueError(f"step = {step!r} s must be > 0")
        n = int(round((stop_time - start_time) / step))
        if n < 1 or abs(start_time + n * step - stop_time) > 1e-9 * max(1.0, abs(stop_time)):
            raise ValueError(f"stop_time - start_time = {stop_time - start_time!r} s must "
                             f"be a positive multiple of step = {step!r} s")
        outputs = [tuple(o) for o in outputs]
        by_comp = {}
        for comp, var in outputs:
            if comp not in self.sessions:
                raise ValueError(f"output {comp}.{var}: unknown component")
            by_comp.setdefault(comp, []).append(var)
        with contextlib.ExitStack() as held:
            for session in self.sessions.values():
                held.enter_context(session.lock)
            return self._run(n, step, by_comp, start_time, stop_when)

    def _run(self, n, step, by_comp, start_time, stop_when):
        """:meth:`run`'s steps, its sessions' locks held: every step through
        prepared calls (:meth:`_exchange`, :meth:`FmuSession.getter`,
        :meth:`FmuSession.stepper`), the FMI calls and values of
        :meth:`step` and :meth:`FmuSession.get`."""
        self.start(start_time)
        columns = {(comp, var): np.empty(n + 1) for comp, names in by_comp.items()
                   for var in names}
        times = start_time + np.arange(n + 1) * step
        samplers = [(self.sessions[comp].getter(names),
                     [columns[(comp, var)] for var in names], [(comp, var) for var in names])
                    for comp, names in by_comp.items()]
        steppers = [(session, session.stepper()) for session in self.sessions.values()]
        exchange = self._exchange()

        def sample(i):
            row = {} if stop_when is not None else None
            for get, targets, keys in samplers:
                got = get()
                for column, x in zip(targets, got):
                    column[i] = x
                if row is not None:
                    row.update(zip(keys, got))
            return row

        sample(0)
        stopped = False
        last = n
        for i in range(n):
            t, t_next = times[i], times[i + 1]
            for session, do_step in steppers:
                do_step(t, step)
                session.time = t_next
            exchange()
            row = sample(i + 1)
            if stop_when is not None and stop_when(row):
                stopped, last = True, i + 1
                break
        self.time = times[last]
        return CosimResult(times[:last + 1], {o: c[:last + 1] for o, c in columns.items()},
                           stopped)

    def close(self):
        for session in self.sessions.values():
            session.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
