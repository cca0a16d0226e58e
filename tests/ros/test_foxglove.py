"""The live view, checked from the wire by a client written from the protocol spec
(tests/foxglove_client.py, not the SDK): ``ecat-arm run … --foxglove`` and ``ecat-arm replay
BAG --foxglove``.

One lock-step run of torque_step_rigid serves a client that
- finds serverInfo's capabilities, the JointState advertise (ros2msg schema, cdr) and the
  robot's channels;
- decodes ≥ 100 /joint_states with rosbags' deserializer and finds each, byte for byte, in the
  run's bag at its stamp;
- gets the robot description (latched) and a mesh file through the assets capability, and the
  links' transforms every transforms_period of the stamps;
- sets /joint4_torque_servo.pd_adrc.kp and reads it back with ``ecat-arm param get``; gets a
  refusal with the node's reason for an invalid value, the gain unchanged;
- calls /hardware/reset_faults and decodes the hardware's answer.
"""
from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from foxglove_client import FoxgloveClient
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ecat_arm.bag.reader import BagReader

pytestmark = [pytest.mark.ros, pytest.mark.slow]
ECAT_ARM = [sys.executable, '-m', 'ecat_arm.cli']
SERVO = 'joint4_torque_servo'


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def _connect(port: int, run: subprocess.Popen, output: Path, timeout: float = 120.0
             ) -> FoxgloveClient:
    deadline = time.monotonic() + timeout
    while True:
        try:
            return FoxgloveClient(f'ws://127.0.0.1:{port}', timeout=30.0)
        except OSError:
            if run.poll() is not None or time.monotonic() > deadline:
                pytest.fail('no live view came up:\n' + output.read_text()[-3000:])
            time.sleep(0.2)


def _stop(run: subprocess.Popen) -> int:
    run.send_signal(signal.SIGINT)
    return run.wait(timeout=120)


def _param_get(env: dict[str, str], name: str) -> str:
    out = subprocess.run([*ECAT_ARM, 'param', 'get', SERVO, name], env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout.strip()


@pytest.fixture(scope='module')
def typestore():
    return get_typestore(Stores.ROS2_JAZZY)


def test_live_view_of_a_run(tmp_path, ros_env, processes, typestore):
    port = _free_port()
    bag = tmp_path / 'bag'
    output = tmp_path / 'run.log'
    # Long enough to do everything below while it runs; stopped with Ctrl-C once done.
    with output.open('w') as log:
        run = subprocess.Popen([*ECAT_ARM, 'run', 'torque_step_rigid', '--duration', '600',
                                '--bag', str(bag), '--foxglove', f'127.0.0.1:{port}'],
                               env=ros_env, stdout=log, stderr=subprocess.STDOUT,
                               start_new_session=True)
    processes.append(run)
    with _connect(port, run, output) as client:
        capabilities = set(client.server_info['capabilities'])
        assert {'parameters', 'parametersSubscribe', 'services', 'time', 'assets'} \
            <= capabilities
        assert client.subprotocol == 'foxglove.sdk.v1'
        assert 'cdr' in client.server_info['supportedEncodings']

        joint_states = client.wait_for_channel('/joint_states')
        assert (joint_states['schemaName'], joint_states['schemaEncoding'],
                joint_states['encoding']) == ('sensor_msgs/msg/JointState', 'ros2msg', 'cdr')
        assert joint_states['schema'].startswith('# This is a message that holds data')
        sub = client.subscribe(joint_states['id'])
        received = client.messages(sub, 150, timeout=120)
        client.unsubscribe(sub)

        description = client.wait_for_channel('/robot_description')
        urdf_msg = client.messages(client.subscribe(description['id']), 1, timeout=30)[0][1]
        urdf = typestore.deserialize_cdr(urdf_msg, 'std_msgs/msg/String').data
        assert '<robot' in urdf and 'ft_tool' in urdf
        mesh = urdf.split('filename="file://', 1)[1].split('"', 1)[0]
        assert client.fetch_asset('file://' + mesh, timeout=30) == Path(mesh).read_bytes()

        transforms = client.wait_for_channel('/transforms')
        assert transforms['schemaName'] == 'foxglove.FrameTransforms'
        frames = client.messages(client.subscribe(transforms['id']), 5, timeout=60)
        # One per transforms_period (20 ms) of the stamps, each at its /joint_states stamp.
        steps = {b[0] - a[0] for a, b in zip(frames, frames[1:])}
        assert steps == {20_000_000}
        assert all(f[0] % 1_000_000 == 0 for f in frames)

        client.wait_until(lambda: client.time() is not None, 'a time message')

        # Parameters: listed, set, refused with the node's reason.
        name = f'/{SERVO}.pd_adrc.kp'
        deadline = time.monotonic() + 60
        while not any(p['name'] == name for p in client.get_parameters([])):
            assert time.monotonic() < deadline, 'the servo parameters are not offered'
            time.sleep(0.2)
        before = client.get_parameters([name])[0]['value']
        wanted = round(float(before) * 1.25, 6)
        reply = client.set_parameters([{'name': name, 'value': wanted}])
        assert reply['parameters'] == [{'name': name, 'value': wanted, 'type': 'float64'}]
        assert float(_param_get(ros_env, 'pd_adrc.kp')) == wanted
        reply = client.set_parameters([{'name': name, 'value': -1.0}])
        status = client.wait_for_status(lambda s: name in s['message'], timeout=30)
        assert status['level'] == 2 and 'pd_adrc.kp' in status['message'] \
            and '-1' in status['message']
        assert reply['parameters'][0]['value'] == wanted  # kept
        assert float(_param_get(ros_env, 'pd_adrc.kp')) == wanted
        # A change made elsewhere (ecat-arm param set) is pushed to a client subscribed to it.
        client.subscribe_parameter_updates([name])
        elsewhere = round(wanted * 1.1, 6)
        changed = subprocess.run([*ECAT_ARM, 'param', 'set', SERVO, 'pd_adrc.kp',
                                  str(elsewhere)], env=ros_env, capture_output=True, text=True,
                                 timeout=120)
        assert changed.returncode == 0, changed.stdout + changed.stderr
        client.wait_until(lambda: any(p['name'] == name and p['value'] == elsewhere
                                      for update in client.parameter_updates() for p in update),
                          'the pushed change', timeout=30)

        # Services: the hardware's answer, decoded from the advertised schema.
        service = client.wait_for_service('/hardware/reset_faults')
        assert service['type'] == 'std_srvs/srv/Trigger'
        assert service['response']['schemaName'] == 'std_srvs/srv/Trigger_Response'
        response_type = 'std_srvs/msg/Trigger_Response'  # rosbags files types under msg/
        types = get_types_from_msg(service['response']['schema'], response_type)
        store = get_typestore(Stores.ROS2_JAZZY)
        store.register(types)
        request = b'\x00\x01\x00\x00\x00'  # Trigger_Request: its one placeholder uint8
        answer = store.deserialize_cdr(client.call_service(service['id'], request, timeout=30),
                                       response_type)
        assert (answer.success, answer.message) == (True, 'no drive in fault')
    assert _stop(run) == 0, output.read_text()[-3000:]

    # Every message the client got is the bag's message of that stamp, byte for byte.
    reader = BagReader(bag)
    recorded = {_stamp(m.data): m.data
                for m in reader.messages(['/joint_states'])}
    assert len(received) == 150
    for log_ns, data in received:
        msg = typestore.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
        assert list(msg.name) == [f'joint{i}' for i in range(1, 8)]
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == log_ns
        assert recorded[log_ns] == data


def _stamp(data: bytes) -> int:
    sec = int.from_bytes(data[4:8], 'little', signed=True)
    return sec * 1_000_000_000 + int.from_bytes(data[8:12], 'little')


@pytest.mark.parametrize('address, reason', [('127.0.0.1:notaport', 'HOST:]PORT'),
                                             ('127.0.0.1:70000', '0..65535')])
def test_a_malformed_address_is_one_line_and_exit_2(ros_env, address, reason):
    out = subprocess.run([*ECAT_ARM, 'run', 'torque_step_rigid', '--foxglove', address],
                         env=ros_env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert len(out.stderr.strip().splitlines()) == 1 and reason in out.stderr
    assert 'Traceback' not in out.stderr


def test_a_port_in_use_is_one_line_and_exit_2(ros_env):
    with socket.socket() as busy:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        port = busy.getsockname()[1]
        for command in (['run', 'torque_step_rigid'], ['replay', 'nowhere']):
            out = subprocess.run([*ECAT_ARM, *command, '--foxglove', str(port)], env=ros_env,
                                 capture_output=True, text=True, timeout=120)
            assert out.returncode == 2, out.stderr
            assert len(out.stderr.strip().splitlines()) == 1
            assert 'cannot listen there' in out.stderr


def test_replay_serves_the_bag(tmp_path, ros_env, processes, typestore):
    bag = tmp_path / 'bag'
    made = subprocess.run([*ECAT_ARM, 'run', 'torque_step_rigid', '--inprocess', '--duration',
                           '2', '--bag', str(bag)], env=ros_env, capture_output=True, text=True,
                          timeout=300)
    assert made.returncode == 0, made.stderr
    port = _free_port()
    output = tmp_path / 'replay.log'
    with output.open('w') as log:
        replay = subprocess.Popen([*ECAT_ARM, 'replay', str(bag), '--loop', '--foxglove',
                                   str(port)], env=ros_env, stdout=log,
                                  stderr=subprocess.STDOUT, start_new_session=True)
    processes.append(replay)
    recorded = {_stamp(m.data): m.data for m in BagReader(bag).messages(['/joint_states'])}
    with _connect(port, replay, output) as client:
        channel = client.wait_for_channel('/joint_states')
        received = client.messages(client.subscribe(channel['id']), 100, timeout=120)
        transforms = client.wait_for_channel('/transforms')
        assert client.messages(client.subscribe(transforms['id']), 2, timeout=60)
    assert _stop(replay) == 0, output.read_text()[-3000:]
    for log_ns, data in received:
        assert recorded[log_ns] == data
