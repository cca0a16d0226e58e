"""A joint's torque tracking error in a recorded run, from Python: the BagReader and numpy.

    python scripts/analyse_bag.py bags/<run> [--joint joint4]

The sensed joint torque (``/joint_states`` effort) against the desired torque the servo was
given (``/desired_joint_torques`` effort, held from each message to the next, as
``ecat-arm report`` aligns them), over the whole run: RMS, mean and largest error, and the
share of samples within 1 Nm. A bag that cannot be read, or one without the joint, is one line
and exit code 2.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from ecat_arm.bag import BagReader

WITHIN_NM = 1.0


def tracking_error(reader: BagReader, joint: str) -> tuple[np.ndarray, np.ndarray]:
    """(t, sensed - desired torque) of ``joint``, one sample per joint state."""
    sensed = reader.series('/joint_states')
    desired = reader.series('/desired_joint_torques')
    for series, topic in ((sensed, '/joint_states'), (desired, '/desired_joint_torques')):
        if joint not in series['names']:
            raise ValueError(f'{reader.path}: {topic} has no joint {joint} '
                             f'(joints: {", ".join(series["names"])})')
    tau = sensed['effort'][:, sensed['names'].index(joint)]
    tau_d = desired['effort'][:, desired['names'].index(joint)]
    # the desired torque in force at each state: the last one stamped at or before it
    k = np.searchsorted(desired['t'], sensed['t'], side='right') - 1
    return sensed['t'], tau - tau_d[np.clip(k, 0, None)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('bag', help='bag directory or .mcap file')
    parser.add_argument('--joint', default='joint4', help='joint name (default joint4)')
    args = parser.parse_args(argv)
    try:
        reader = BagReader(args.bag)
        t, error = tracking_error(reader, args.joint)
    except ValueError as exc:
        print(f'analyse_bag: {exc}', file=sys.stderr)
        return 2
    worst = int(np.argmax(np.abs(error)))
    print(f'{args.joint} torque tracking, {t.size} samples over {t[-1] - t[0]:.3f} s:')
    print(f'  RMS error    {np.sqrt(np.mean(error ** 2)):.4f} Nm')
    print(f'  mean error   {np.mean(error):+.4f} Nm')
    print(f'  max |error|  {abs(error[worst]):.4f} Nm at t = {t[worst]:.3f} s')
    print(f'  within {WITHIN_NM:g} Nm  {100 * np.mean(np.abs(error) <= WITHIN_NM):.1f} % of '
          'samples')
    return 0


if __name__ == '__main__':
    sys.exit(main())
