"""A bag as tables: BagReader.table and .dataframe, `ecat-arm export` (CSV, Parquet) and the
runnable example scripts/analyse_bag.py, checked value by value against the messages written."""
from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from synthetic_bags import joint_state, write_torque_bag

from ecat_arm.bag import BagReader, Rosbag2McapWriter
from ecat_arm.cli import main as ecat_arm

REPO = Path(__file__).resolve().parents[2]
NAMES = ['joint1', 'joint4']
N = 50


def _diagnostics(k: int):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    m = DiagnosticArray()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    m.status = [DiagnosticStatus(level=b'\x00', name='hardware: bus', hardware_id='ethercat',
                                 values=[KeyValue(key='cycle', value=str(k))])]
    if k % 2:  # a status some messages lack
        m.status.append(DiagnosticStatus(level=b'\x02', name='hardware: drive joint4',
                                         message='Fault'))
    return m


@pytest.fixture(scope='module')
def bag(tmp_path_factory) -> Path:
    """States, a command with effort only, a wrench, /clock and diagnostics; log time 1 ms
    after each stamp, so that the two time columns differ."""
    from geometry_msgs.msg import WrenchStamped
    from rosgraph_msgs.msg import Clock
    path = tmp_path_factory.mktemp('bags') / 'mixed'
    with Rosbag2McapWriter(path) as w:
        states = w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        command = w.add_topic('/joint4/motor_torque_command', 'sensor_msgs/msg/JointState')
        wrench = w.add_topic('/ft_sensor/wrench', 'geometry_msgs/msg/WrenchStamped')
        clock = w.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        diagnostics = w.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
        w.add_topic('/impedance/pose', 'geometry_msgs/msg/PoseStamped')  # no messages
        for k in range(N):
            t_ns, log_ns = k * 1_000_000, k * 1_000_000 + 1_000_000
            w.write(states, serialize_message(joint_state(
                t_ns, NAMES, [0.1 * k, -0.1 * k], [1.0 / 3, 2.0], [k + 0.5, math.pi * k])),
                log_ns, log_ns)
            w.write(command, serialize_message(joint_state(t_ns, ['joint4'], effort=[k / 7])),
                    log_ns, log_ns)
            m = WrenchStamped()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
            m.wrench.force.z, m.wrench.torque.x = -float(k), 0.01 * k
            w.write(wrench, serialize_message(m), log_ns, log_ns)
            tick = Clock()
            tick.clock.sec, tick.clock.nanosec = divmod(t_ns, 1_000_000_000)
            w.write(clock, serialize_message(tick), log_ns, log_ns)
            if k % 10 == 0 or k % 10 == 1:
                w.write(diagnostics, serialize_message(_diagnostics(k)), log_ns, log_ns)
    return path


def test_joint_states_one_column_per_joint_per_field(bag) -> None:
    reader = BagReader(bag)
    table, series = reader.table('/joint_states'), reader.series('/joint_states')
    assert list(table) == ['t', 'log_time', 'joint1.position', 'joint1.velocity',
                           'joint1.effort', 'joint4.position', 'joint4.velocity', 'joint4.effort']
    np.testing.assert_array_equal(table['t'], np.arange(N) * 1_000_000 * 1e-9)  # ns → s
    np.testing.assert_array_equal(table['log_time'], np.arange(1, N + 1) * 1_000_000 * 1e-9)
    np.testing.assert_array_equal(table['joint4.effort'], series['effort'][:, 1])
    np.testing.assert_array_equal(table['joint4.effort'], math.pi * np.arange(N))
    np.testing.assert_array_equal(table['joint1.velocity'], np.full(N, 1.0 / 3))
    command = reader.table('/joint4/motor_torque_command')
    assert list(command) == ['t', 'log_time', 'joint4.effort']  # what the messages fill
    np.testing.assert_array_equal(command['joint4.effort'], np.arange(N) / 7)
    wrench = reader.table('/ft_sensor/wrench')
    assert list(wrench)[2:] == ['force.x', 'force.y', 'force.z', 'torque.x', 'torque.y',
                                'torque.z']
    np.testing.assert_array_equal(wrench['force.z'], -np.arange(N, dtype=float))


def test_any_other_type_is_flattened_and_gaps_are_empty(bag) -> None:
    reader = BagReader(bag)
    clock = reader.table('/clock')
    assert list(clock) == ['t', 'log_time', 'clock.sec', 'clock.nanosec']
    np.testing.assert_array_equal(clock['t'], clock['log_time'])  # no header: the log time
    np.testing.assert_array_equal(clock['clock.nanosec'], np.arange(N) * 1_000_000)
    assert clock['clock.sec'].dtype == np.int64
    diag = reader.table('/diagnostics')
    ks = np.array([k for k in range(N) if k % 10 in (0, 1)])
    np.testing.assert_array_equal(diag['t'], ks * 1_000_000 * 1e-9)  # the header stamp
    assert list(diag['status[0].values[0].value']) == [str(k) for k in ks]
    assert list(diag['status[0].name']) == ['hardware: bus'] * ks.size
    assert list(diag['status[1].message']) == ['' if k % 2 == 0 else 'Fault' for k in ks]
    level = diag['status[1].level']
    assert np.isnan(level[ks % 2 == 0]).all() and (level[ks % 2 == 1] == 2).all()
    with pytest.raises(ValueError, match='topic /impedance/pose has no messages'):
        reader.table('/impedance/pose')


def test_dataframe_has_the_tables_columns(bag, monkeypatch) -> None:
    reader = BagReader(bag)
    frame = reader.dataframe('/joint_states')
    table = reader.table('/joint_states')
    assert list(frame.columns) == list(table)
    np.testing.assert_array_equal(frame['joint4.effort'].to_numpy(), table['joint4.effort'])
    monkeypatch.setitem(sys.modules, 'pandas', None)  # as where pandas is not installed
    with pytest.raises(ModuleNotFoundError, match='needs pandas'):
        reader.dataframe('/joint_states')


def _read_csv(path: Path) -> dict[str, list[str]]:
    with path.open(newline='') as f:
        rows = list(csv.reader(f))
    return {name: [row[i] for row in rows[1:]] for i, name in enumerate(rows[0])}


def _as_numbers(cells: list[str]) -> np.ndarray:
    return np.array([float(c) if c else np.nan for c in cells])


def test_export_csv_writes_every_topic_with_messages_exactly(bag, tmp_path, capsys) -> None:
    out = tmp_path / 'csv'
    assert ecat_arm(['export', str(bag), '--out', str(out)]) == 0
    files = sorted(str(p.relative_to(out)) for p in out.rglob('*.csv'))
    assert files == ['clock.csv', 'diagnostics.csv', 'ft_sensor/wrench.csv',
                     'joint4/motor_torque_command.csv', 'joint_states.csv']
    assert f'{out / "joint_states.csv"}: {N} rows, 8 columns' in capsys.readouterr().out
    reader = BagReader(bag)
    for topic, name in (('/joint_states', 'joint_states.csv'),
                        ('/ft_sensor/wrench', 'ft_sensor/wrench.csv'),
                        ('/diagnostics', 'diagnostics.csv')):
        table, written = reader.table(topic), _read_csv(out / name)
        assert list(written) == list(table)
        for column, values in table.items():
            if values.dtype == object:
                assert written[column] == list(values)
            else:  # every digit kept, NaN as an empty cell
                np.testing.assert_array_equal(_as_numbers(written[column]), values)


def test_export_parquet_and_topic_selection(bag, tmp_path) -> None:
    import pyarrow.parquet as pq
    out = tmp_path / 'pq'
    assert ecat_arm(['export', str(bag), '--format', 'parquet', '--topics', '/joint_states',
                     '/diagnostics', '--out', str(out)]) == 0
    assert sorted(p.name for p in out.rglob('*')) == ['diagnostics.parquet',
                                                     'joint_states.parquet']
    reader = BagReader(bag)
    for topic in ('/joint_states', '/diagnostics'):
        written = pq.read_table(out / f'{topic[1:]}.parquet').to_pydict()
        table = reader.table(topic)
        assert list(written) == list(table)
        for column, values in table.items():
            if values.dtype == object:
                assert written[column] == list(values)
            else:
                np.testing.assert_array_equal(np.array(written[column], dtype=float), values)


def test_export_bad_input_is_one_line_and_exit_2(bag, tmp_path, capsys, monkeypatch) -> None:
    (tmp_path / 'file').write_text('')
    cases = [
        (['export', str(tmp_path / 'nope')], 'no such file or directory'),
        (['export', str(bag), '--topics', '/nope'], 'no topic /nope in the bag'),
        (['export', str(bag), '--topics', '/impedance/pose'], 'no messages on /impedance/pose'),
        (['export', str(bag), '--out', str(tmp_path / 'file')], 'is not a directory'),
    ]
    for args, message in cases:
        assert ecat_arm(args) == 2, args
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    with pytest.raises(SystemExit) as exited:
        ecat_arm(['export', str(bag), '--format', 'xls'])
    assert exited.value.code == 2 and 'invalid choice' in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, 'pyarrow', None)  # as where pyarrow is not installed
    monkeypatch.setitem(sys.modules, 'pyarrow.parquet', None)
    assert ecat_arm(['export', str(bag), '--format', 'parquet', '--out', str(tmp_path / 'p')]) == 2
    err = capsys.readouterr().err
    assert 'needs the pyarrow package' in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / 'p').exists()


def test_analyse_script_prints_the_tracking_error_of_the_run(tmp_path) -> None:
    t = np.arange(0, 2.0, 0.001)
    reference = np.where(t < 1.0, 5.0, 25.0)
    sensed = reference + np.where(t < 1.5, 0.5, -2.0)  # +0.5 Nm for 1.5 s, -2 Nm after
    bag = write_torque_bag(tmp_path / 'run', t, reference, sensed,
                           {'name': 'x', 'kind': 'torque_step'})
    script = [sys.executable, str(REPO / 'scripts' / 'analyse_bag.py')]
    out = subprocess.run([*script, str(bag)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    rms = math.sqrt((1500 * 0.25 + 500 * 4.0) / 2000)
    assert out.stdout.splitlines() == [
        'joint4 torque tracking, 2000 samples over 1.999 s:',
        f'  RMS error    {rms:.4f} Nm',
        f'  mean error   {(1500 * 0.5 - 500 * 2.0) / 2000:+.4f} Nm',
        '  max |error|  2.0000 Nm at t = 1.500 s',
        '  within 1 Nm  75.0 % of samples']
    bad = subprocess.run([*script, str(bag), '--joint', 'joint9'], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 2 and 'has no joint joint9' in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
