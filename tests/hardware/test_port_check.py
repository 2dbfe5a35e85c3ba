"""The ``--hardware`` port check (hardware/port_check.py): missing paths, regular files,
directories and refused TCP ports get a clear message; character devices, listening
ports and loop:// pass."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

from hardware.port_check import port_problem


def test_a_missing_device_path_is_named(tmp_path):
    path = tmp_path / "ttyUSB9"
    message = port_problem(str(path))
    assert message is not None and str(path) in message and "no such device" in message


def test_a_regular_file_is_not_a_serial_device(tmp_path):
    path = tmp_path / "device.log"
    path.write_text("not a port")
    message = port_problem(str(path))
    assert message is not None and str(path) in message and "regular file" in message


def test_a_directory_is_not_a_serial_device(tmp_path):
    message = port_problem(str(tmp_path))
    assert message is not None and str(tmp_path) in message and "directory" in message


def test_character_devices_pass():
    assert port_problem(os.devnull) is None
    master, slave = os.openpty()
    try:
        assert port_problem(os.ttyname(slave)) is None
    finally:
        os.close(master)
        os.close(slave)


def test_loop_url_passes():
    assert port_problem("loop://") is None


def closed_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on (bound, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_refused_tcp_port_is_named():
    url = f"socket://127.0.0.1:{closed_port()}"
    message = port_problem(url)
    assert message is not None and url in message and "cannot connect" in message


def test_a_listening_tcp_port_passes_and_the_probe_closes_its_connection():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as server:
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        assert port_problem(f"socket://127.0.0.1:{server.getsockname()[1]}") is None
        server.settimeout(5.0)
        conn, _ = server.accept()
        with conn:
            conn.settimeout(5.0)
            assert conn.recv(1) == b""  # the probe sent nothing and hung up


@pytest.mark.parametrize("url", ["socket://127.0.0.1", "socket://:5000",
                                 "socket://127.0.0.1:port"])
def test_a_socket_url_without_host_and_port_is_refused(url):
    message = port_problem(url)
    assert message is not None and "socket://host:port" in message


def test_an_empty_port_is_refused():
    assert "no port given" in port_problem("")


def test_other_pyserial_schemes_are_left_to_pyserial():
    assert port_problem("rfc2217://127.0.0.1:1") is None


def test_a_relative_path_is_checked_like_an_absolute_one(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("plain").write_text("")
    assert "regular file" in port_problem("plain")
