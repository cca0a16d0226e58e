"""Run by tests/cli/test_ray_sweep.py inside a network namespace that has only loopback: a Ray
cluster of a head and one worker node (ray.cluster_utils, one CPU each), and two sweeps on it:
``OUT/whole`` as it is, ``OUT/killed`` with the worker node killed once 4 points are in.
Prints one JSON line: each sweep's exit code and stderr tail."""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

from ray.cluster_utils import Cluster


def main() -> int:
    out, sweep = Path(sys.argv[1]), sys.argv[2:]
    cluster = Cluster(initialize_head=True,
                      head_node_args={'num_cpus': 1, 'include_dashboard': False})
    report: dict[str, object] = {}
    try:
        worker = cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        for name in ('whole', 'killed'):
            results = out / name / 'results.csv'
            run = subprocess.Popen([*sweep, '--out', str(out / name), '--address',
                                    cluster.address], stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)
            if name == 'killed':
                deadline = time.monotonic() + 300
                while time.monotonic() < deadline and run.poll() is None and (
                        not results.exists() or len(results.read_text().splitlines()) < 5):
                    time.sleep(0.05)
                report['rows_when_killed'] = len(results.read_text().splitlines()) - 1
                cluster.remove_node(worker, allow_graceful=False)
            stdout, stderr = run.communicate(timeout=600)
            report[name] = {'code': run.returncode, 'stderr': stderr[-2000:]}
    finally:
        cluster.shutdown()
    print(json.dumps(report))
    return 0


if __name__ == '__main__':
    sys.exit(main())
