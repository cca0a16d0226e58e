"""``ecat-arm bench``: the paper's experiments, every controller, one report next to the paper.

A bench is a list of experiment × controller runs (:data:`~.results.BENCHES`): ``table1`` the
joint 4 torque steps on the rigid fixture and on the foam (§5.1, Fig. 9–10, Table 1),
``harmonic`` the sines on the foam (Fig. 11), ``table2`` the polishing stroke under impedance
control (§5.2, Fig. 13, Table 2), ``all`` the three. Every run is planned by the same
:func:`ecat_arm.runtime.launcher.plan_run` as ``ecat-arm run``: the servo gains are the ones of
``config/servos.yaml`` in every environment, only the ``controller`` parameter changes. A run
goes through the composed lock-step graph (:class:`ecat_arm.runtime.launcher.Supervisor`) or, with
``inprocess``, through :func:`ecat_arm.runtime.inprocess.simulate` (the same plant and controllers,
byte-identical joint data), and records ``OUT/bags/<experiment>_<controller>/``.

The numbers come from the bags only, through :func:`ecat_arm.analysis.report.analyse_bag`. By
concern:

- :mod:`.planning`: the input, the cases, planning and running each, the bench loop;
- :mod:`.results`: the cases and finished runs (with the parameters each recorded);
- :mod:`.documents`: table1.json, harmonic.json, table2.json; :mod:`.outputs` writes them with
  report.md, metrics.json and the figures;
- :mod:`.paper`: the paper's published numbers, its statements with their checks, the
  comparison; :mod:`.targets`: the issue's targets for PD-ADRC;
- :mod:`.narrative`: report.md, every number in it computed from the runs or the code.
"""
from ecat_arm.analysis.bench.planning import run_bench
from ecat_arm.analysis.bench.results import (
    BENCH_CHOICES,
    BENCHES,
    DEFAULT_CONTROLLERS,
    BenchCase,
    BenchResult,
    BenchRun,
)

__all__ = ['BENCHES', 'BENCH_CHOICES', 'DEFAULT_CONTROLLERS', 'BenchCase', 'BenchResult',
           'BenchRun', 'run_bench']
