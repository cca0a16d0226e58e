"""The live server's pure parts: the --foxglove address, the description's CDR and mesh URIs."""
from __future__ import annotations

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import String

from ecat_arm.live_server import parse_address, string_cdr, with_mesh_uris
from ecat_arm_core.hardware import robot_description


@pytest.mark.parametrize('text, expected', [('8765', ('127.0.0.1', 8765)),
                                            ('0.0.0.0:9000', ('0.0.0.0', 9000)),
                                            ('[::1]:8765', ('::1', 8765)),
                                            (':0', ('127.0.0.1', 0))])
def test_addresses(text, expected) -> None:
    assert parse_address(text) == expected


@pytest.mark.parametrize('text', ['', 'host:', 'host:port', '127.0.0.1:65536', '-1'])
def test_bad_addresses(text) -> None:
    with pytest.raises(ValueError):
        parse_address(text)


@pytest.mark.parametrize('text', ['', 'a', 'abc', 'abcd', '<robot name="ü"/>'])
def test_string_cdr_is_what_rclpy_writes_padded_as_dds_sends_it(text) -> None:
    data = string_cdr(text)
    written = serialize_message(String(data=text))
    assert data[:len(written)] == written and len(data) % 4 == 0
    assert set(data[len(written):]) <= {0} and len(data) - len(written) < 4
    assert deserialize_message(data, String).data == text


def test_meshes_become_file_uris_and_only_they_are_served() -> None:
    urdf, _ = robot_description({})
    text, files = with_mesh_uris(urdf)
    assert files and all(uri.startswith('file:///') for uri in files)
    assert all(path.is_file() for path in files.values())
    assert 'filename="/' not in text and all(f'filename="{uri}"' in text for uri in files)
