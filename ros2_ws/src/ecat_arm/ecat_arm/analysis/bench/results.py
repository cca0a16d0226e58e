"""What a bench runs and what it gives back: the benches, their cases, the finished runs."""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ecat_arm.analysis import report as bag_report

#: bench name → (experiment, key in its JSON file) in run order.
BENCHES: dict[str, tuple[tuple[str, str], ...]] = {
    'table1': (('torque_step_rigid', 'rigid'), ('torque_step_elastic', 'elastic')),
    'harmonic': (('torque_sine_0.1hz', '0.1hz'), ('torque_sine_1hz', '1hz')),
    'table2': (('polishing', 'polishing'),),
}
BENCH_CHOICES = (*BENCHES, 'all')


@dataclass(frozen=True)
class Variant:
    """A case run beside a bench's own: an experiment with other settings, for the report
    to set next to the bench's numbers (the JSON documents hold the bench's own cases only).
    ``controllers``: the controllers it runs for (None: every controller of the bench)."""

    experiment: str
    key: str
    sets: tuple[str, ...] = ()
    controllers: tuple[str, ...] | None = None


#: The ideal loop (no I/O delay) for the paper's two headline laws; PD-ADRC under a longer
#: delay than the one it was tuned for; the polishing stroke with the force correction from the
#: joint torque sensors.
IDEAL_LOOP = 'hardware.io_delay_cycles=0'
DELAYED_LOOP_CYCLES = 2
DELAYED_LOOP = f'hardware.io_delay_cycles={DELAYED_LOOP_CYCLES}'
VARIANTS: dict[str, tuple[Variant, ...]] = {
    'table1': tuple(
        Variant(experiment, f'{env}_{name}', (sets,), controllers)
        for name, sets, controllers in (('ideal_loop', IDEAL_LOOP, ('dlr', 'pd_adrc')),
                                        (f'io_delay_{DELAYED_LOOP_CYCLES}', DELAYED_LOOP,
                                         ('pd_adrc',)))
        for experiment, env in BENCHES['table1']),
    'table2': (Variant('polishing_force_corrected', 'force_corrected'),),
}
#: Table column order: the paper's (TDC, DLR, ADRC, PD-ADRC), then the PID baseline.
DEFAULT_CONTROLLERS = ('tdc', 'dlr', 'adrc', 'pd_adrc', 'pid')

Log = Callable[[str], None]


@dataclass(frozen=True)
class BenchCase:
    """One run of a bench: experiment × controller, its bag and its JSON key."""

    bench: str
    experiment: str
    key: str
    controller: str
    bag_dir: Path
    #: ``--set`` overrides of a variant (empty for the bench's own cases)
    sets: tuple[str, ...] = ()
    variant: bool = False

    @property
    def name(self) -> str:
        return f'{self.experiment}_{self.controller}' + (f'_{self.key}' if self.sets else '')


@dataclass
class BenchRun:
    """A finished run: wall time, simulated time, the analysed bag or what went wrong."""

    case: BenchCase
    mode: str
    simulated_s: float
    wall_s: float
    #: the resolved parameters of every node, as the run recorded them in its bag
    params: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: the experiment's joint (torque kinds), None for the polishing stroke
    joint: str | None = None
    result: bag_report.RunReport | None = None
    error: str | None = None
    #: torque-kind runs: dtau/dq of the experiment joint fitted over the run (Nm/rad), the
    #: stiffness the joint's link sees through the tool, the contact and the braked joints
    link_stiffness: float | None = None

    @property
    def ok(self) -> bool:
        return self.error is None and self.result is not None

    @property
    def servo_node(self) -> str:
        """The node name of the experiment joint's torque servo ('' without a joint)."""
        return f'{self.joint}_torque_servo' if self.joint else ''

    def number(self, node: str, name: str) -> float | None:
        """Parameter ``name`` of ``node`` as the run used it, as a float; None when unset."""
        value = self.params.get(node, {}).get(name)
        return None if value is None else float(value)


@dataclass
class BenchResult:
    benches: tuple[str, ...]
    controllers: tuple[str, ...]
    inprocess: bool
    duration: float | None
    runs: list[BenchRun] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def failed(self) -> list[BenchRun]:
        return [r for r in self.runs if not r.ok]

    def metrics(self, bench: str, section: str, *,
                variants: bool = False) -> dict[str, dict[str, dict[str, Any]]]:
        """{controller: {key: metrics section}} of the successful runs of ``bench``: its own
        cases, or with ``variants`` its variants'."""
        out: dict[str, dict[str, dict[str, Any]]] = {}
        for r in self.runs:
            if r.case.bench == bench and r.case.variant == variants and r.ok \
                    and r.result is not None and section in r.result.metrics:
                out.setdefault(r.case.controller, {})[r.case.key] = r.result.metrics[section]
        return out

    def run(self, bench: str, key: str | None = None,
            controller: str | None = None) -> BenchRun | None:
        """The first successful run of ``bench`` (of that key and controller, when given)."""
        return next((r for r in self.runs if r.ok and r.case.bench == bench
                     and (key is None or r.case.key == key)
                     and (controller is None or r.case.controller == controller)), None)

    def planned(self, bench: str) -> BenchRun | None:
        """The first run of ``bench``, failed or not: its parameters are the plan's."""
        return next((r for r in self.runs if r.case.bench == bench), None)


def fmt(value: Any, digits: int, missing: str = '–') -> str:
    """A metric for a table cell: fixed ``digits``, ∞ for infinity, ``missing`` for None."""
    if value is None:
        return missing
    if isinstance(value, float) and math.isinf(value):
        return '∞'
    return f'{value:.{digits}f}'


def headline(run: BenchRun) -> str:
    """The run's one number for the progress line."""
    if not run.ok or run.result is None:
        return f'FAILED: {run.error}'
    m = run.result.metrics
    if 'step' in m:
        return (f'e_ss {fmt(m["step"]["ess_nm"], 3)} Nm, '
                f't_s {fmt(m["step"]["settling_time_ms"], 0, "∞")} ms')
    if 'tracking' in m:
        return (f'RMS {fmt(m["tracking"]["rms_nm"], 3)} Nm, '
                f'lag {fmt(m["tracking"]["lag_ms"], 1)} ms')
    if 'polishing' in m:
        return (f'F_z mean {fmt(m["polishing"]["fz_mean_n"], 3)} N, '
                f'max {fmt(m["polishing"]["fz_max_n"], 2)} N')
    return 'no metrics'
