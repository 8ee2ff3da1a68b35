"""A connected system of FMU instances: checked connections and the feedthrough order.

The order visits an instance after the sources of the inputs its outputs depend on
directly (the FMUs' ModelStructure), so connected values can be made consistent at a
communication point in one pass (Master.propagate). An algebraic loop, a cycle of direct
feedthrough, is reported by name. The master (master.py) steps the system.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from cosim.master.instance import ERROR, FATAL, FmuInstance, explained


@dataclass(frozen=True)
class Connection:
    source: str
    output: str
    target: str
    input: str

    def __str__(self) -> str:
        return f"{self.source}.{self.output} -> {self.target}.{self.input}"


class AlgebraicLoopError(ValueError):
    pass


def _depended_on(instance: FmuInstance, unknowns, outputs: set[str]) -> set[str]:
    """The inputs some of `outputs` depends on by `unknowns` (ModelStructure's Outputs or
    InitialUnknowns). FMI 2.0: an Unknown without a dependencies attribute depends on
    every known (FMPy gives None; an empty attribute, []: on none). An output that is not
    listed at all is taken as unknown too, so dependent on every input: the safe reading
    of a model description that says nothing."""
    inputs = {v.name for v in instance.description.modelVariables if v.causality == "input"}
    listed = {u.variable.name: u.dependencies for u in unknowns}
    out: set[str] = set()
    for name in outputs:
        dependencies = listed.get(name)
        if dependencies is None:
            return inputs
        out |= {d.name for d in dependencies if d.name in inputs}
    return out


def feedthrough_inputs(instance: FmuInstance) -> set[str]:
    """The inputs some output of this instance depends on directly in step mode (FMI
    ModelStructure/Outputs)."""
    outputs = {v.name for v in instance.description.modelVariables if v.causality == "output"}
    return _depended_on(instance, instance.description.outputs, outputs)


def connected_feedthrough_inputs(instance: FmuInstance, outputs: set[str]) -> set[str]:
    """The inputs some of these (connected) outputs depend on directly in step mode."""
    return _depended_on(instance, instance.description.outputs, outputs) if outputs else set()


def initial_inputs(instance: FmuInstance) -> set[str]:
    """The inputs some output of this instance depends on in initialisation mode (FMI
    ModelStructure/InitialUnknowns). An output of initial="exact" is not an unknown there:
    its start value is its value."""
    outputs = {v.name for v in instance.description.modelVariables
               if v.causality == "output" and v.initial != "exact"}
    return _depended_on(instance, instance.description.initialUnknowns, outputs)


def feedthrough_order(instances: dict[str, FmuInstance], connections: Iterable[Connection],
                      dependencies: Callable[[FmuInstance], set[str]] | None = None,
                      ) -> list[str]:
    """Instances sorted so that every direct-feedthrough connection runs forwards (the
    inputs outputs depend on: `dependencies`; by default those its *connected* outputs
    depend on in step mode, so an output nothing reads, such as the tether's
    `next_event_time` on its rate command, makes no loop)."""
    connections = list(connections)
    if dependencies is None:
        through = {name: connected_feedthrough_inputs(inst, {
            c.output for c in connections if c.source == name})
            for name, inst in instances.items()}
    else:
        through = {name: dependencies(inst) for name, inst in instances.items()}
    edges = {name: set() for name in instances}
    for c in connections:
        if c.input in through[c.target] and c.source != c.target:
            edges[c.source].add(c.target)
    order, state = [], dict.fromkeys(instances, 0)  # 0 new, 1 visiting, 2 done

    def visit(name: str, path: list[str]) -> None:
        if state[name] == 1:
            cycle = [*path[path.index(name):], name]
            raise AlgebraicLoopError("algebraic loop through direct feedthrough: "
                                     + " -> ".join(cycle))
        if state[name] == 0:
            state[name] = 1
            for nxt in sorted(edges[name]):
                visit(nxt, [*path, name])
            state[name] = 2
            order.append(name)

    for name in instances:
        visit(name, [])
    return order[::-1]


class System:
    def __init__(self, instances: dict[str, FmuInstance], connections: list[Connection]):
        self.instances = instances
        self.connections = connections
        for c in connections:
            for name, var, causality in ((c.source, c.output, "output"),
                                         (c.target, c.input, "input")):
                if name not in instances:
                    raise KeyError(f"connection {c}: no instance '{name}'")
                if instances[name].variable(var).causality != causality:
                    raise ValueError(f"connection {c}: {name}.{var} is not an {causality}")
            source_type = instances[c.source].variable(c.output).type
            target_type = instances[c.target].variable(c.input).type
            if source_type != target_type:
                raise ValueError(f"connection {c}: type mismatch, {source_type} output to "
                                 f"{target_type} input")
        self.order = feedthrough_order(instances, connections)

    def initialize(self, parameters: dict[str, dict[str, float]] | None = None,
                   start_time: float = 0.0, stop_time: float | None = None) -> None:
        """Initialise every instance with its parameters, the connected inputs set in
        initialisation mode: initial unknowns that depend on inputs are then consistent
        (set after exitInitializationMode, they would never be)."""
        parameters = parameters or {}
        for name, inst in self.instances.items():
            inst.enter_initialization(parameters.get(name, {}), start_time, stop_time)
        self._initial_exchange()
        for inst in self.instances.values():
            inst.exit_initialization(start_time)

    def _initial_exchange(self) -> None:
        """In initialisation mode: set each instance's connected inputs from its sources'
        outputs, visiting the instances in the order of their initial dependencies, until
        no input changes (one pass and a check when those dependencies do not loop)."""
        try:
            order = feedthrough_order(self.instances, self.connections, initial_inputs)
        except AlgebraicLoopError:  # looping, or undeclared: repeat the passes instead
            order = self.order
        into = {name: [c for c in self.connections if c.target == name] for name in order}
        written: dict[str, dict[str, float]] = {}
        for _ in range(len(order) + 1):
            changed = False
            for name in order:
                if not into[name]:
                    continue
                try:
                    values = {c.input: self.instances[c.source].get([c.output])[0]
                              for c in into[name]}
                except Exception as error:
                    raise explained(error, self.instances.values()) from None
                if values != written.get(name):
                    self.instances[name].set(values)
                    written[name], changed = values, True
            if not changed:
                return

    def unusable(self) -> set[str]:
        """Instances the master may no longer call (but to free them): those that returned
        fmi2Error or fmi2Fatal, and every instance of an FMU one of whose instances
        returned fmi2Fatal (FMI 2.0: it corrupts all of that FMU's instances)."""
        fatal = {inst.path for inst in self.instances.values() if inst.status >= FATAL}
        return {name for name, inst in self.instances.items()
                if inst.status >= ERROR or inst.path in fatal}

    def free_states(self, states: dict) -> None:
        """Free saved FMU states (instance name -> state), except those of instances the
        master may no longer call (after fmi2Error or fmi2Fatal)."""
        unusable = self.unusable()
        for name, state in states.items():
            if name not in unusable:
                self.instances[name].slave.freeFMUstate(state)

    def free(self) -> None:
        unusable = self.unusable()
        for name, inst in self.instances.items():
            inst.free(terminate=name not in unusable)
