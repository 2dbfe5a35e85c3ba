"""``gimbal emulate --firmware PORT`` and ``build.py --kind firmware`` as a user meets them:
the URL first, Ctrl-C or SIGTERM ending the emulator with it (and the emulator ending when
gimbal emulate is killed), and bad input as exit code 2 with one clear message: an unknown
port (the valid ones listed), an image not built, QEMU or the cross compiler missing (the
install command), a TCP port in use."""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import build as build_script
from cli.main import main
from firmware import build as firmware_build
from firmware.ports import RUNNABLE
from hardware.link import GimbalLink
from orchestration import firmware_process

ROOT = Path(__file__).resolve().parents[2]


def emulate(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "cli.emulate", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def first_line(proc: subprocess.Popen, timeout: float = 60.0) -> str:
    readable, _, _ = select.select([proc.stdout], [], [], timeout)
    assert readable, "gimbal emulate printed nothing"
    return proc.stdout.readline().strip()


def children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.exists() else []


def gone(pid: int, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
        except FileNotFoundError:
            return True
        if state == "Z":   # ended, not yet reaped by whoever is its parent now
            return True
        time.sleep(0.05)
    return False


@pytest.mark.parametrize(("port", "stop"), [("mps2-an385", signal.SIGINT),
                                            ("posix", signal.SIGTERM)])
def test_the_url_comes_first_and_a_stop_leaves_no_process(firmware_dir, port, stop):
    proc = emulate("--firmware", port, "--listen", "tcp")
    try:
        url = first_line(proc)
        assert url.startswith("socket://127.0.0.1:"), url
        link = GimbalLink(url, timeout=1.0)
        link.open()
        try:
            assert link.handshake().counts_per_rev == 131072
        finally:
            link.close()
        emulator = children(proc.pid)
        assert len(emulator) == 1
        proc.send_signal(stop)
        assert proc.wait(30) == 0
        assert gone(emulator[0])
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)


def test_the_emulator_ends_when_gimbal_emulate_is_killed(firmware_dir):
    proc = emulate("--firmware", "netduinoplus2")
    try:
        assert first_line(proc).startswith("socket://")
        emulator = children(proc.pid)
        assert len(emulator) == 1
        proc.kill()
        proc.wait(10)
        assert gone(emulator[0])
    finally:
        if proc.poll() is None:
            proc.kill()


def error_of(capsys, *args: str) -> str:
    assert main(["emulate", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_an_unknown_port_lists_the_valid_ones(capsys):
    err = error_of(capsys, "--firmware", "stm32f4")
    assert "unknown port" in err and all(p in err for p in RUNNABLE)


def test_an_emulated_board_serves_tcp_only(firmware_dir, capsys):
    assert "TCP only" in error_of(capsys, "--firmware", "mps2-an385", "--listen", "pty")
    assert "--config" in error_of(capsys, "--firmware", "posix", "--config", "x.toml")


def test_a_port_in_use_is_named(firmware_dir, capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        number = taken.getsockname()[1]
        for port in ("posix", "mps2-an385"):
            err = error_of(capsys, "--firmware", port, "--listen", "tcp", "--port", str(number))
            assert f"127.0.0.1:{number} is in use" in err


def test_missing_qemu_gives_the_install_command(firmware_dir, capsys, monkeypatch):
    monkeypatch.setattr(firmware_process.shutil, "which", lambda name: None)
    assert "sudo apt-get install qemu-system-arm" in error_of(capsys, "--firmware",
                                                              "mps2-an385")


def test_an_image_not_built_says_how_to_build_it(capsys, monkeypatch, tmp_path):
    monkeypatch.setattr(firmware_process, "BUILD", tmp_path)
    assert "make firmware" in error_of(capsys, "--firmware", "posix")


def test_a_missing_cross_compiler_gives_the_install_command(capsys, monkeypatch):
    monkeypatch.setattr(firmware_build.shutil, "which", lambda name: None)
    assert build_script.main(["--kind", "firmware", "--only", "stm32f4"]) == 2
    err = capsys.readouterr().err
    assert "sudo apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi" in err
    assert build_script.main(["--kind", "firmware", "--only", "nope"]) == 2
    assert "unknown port nope" in capsys.readouterr().err


def test_the_images_and_their_reports_are_there(firmware_dir):
    for port in ("posix", "mps2-an385", "netduinoplus2", "stm32f4", "core-m3"):
        folder = firmware_dir / port
        image = folder / ("gimbal-firmware" if port == "posix" else "firmware.elf")
        assert image.stat().st_size > 0 and (folder / "firmware.map").exists()
        report = (folder / "size.txt").read_text()
        assert "core" in report and "total" in report
    assert os.access(firmware_dir / "posix" / "gimbal-firmware", os.X_OK)
