"""A driver node started beside the emulator takes its device's address from the emulator's
ready file (``--endpoints-file``): it waits for the file, a given address wins, an address the
emulator did not announce is a clear error, and a stop while waiting configures nothing."""

from __future__ import annotations

import argparse
import threading
import time
from pathlib import Path
from typing import Any, cast

import pytest

from drivers.base import DriverError
from hil.bench.driver_node import await_endpoints
from hil.bench.supervision import SignalFlag, write_ready_file


def _args(role: str, path: Path, **given: Any) -> argparse.Namespace:
    return argparse.Namespace(
        role=role, endpoints_file=str(path), url=None, port=None, qtm_port=None, **given
    )


def test_the_address_comes_from_the_file_once_it_is_written(tmp_path: Path) -> None:
    path = tmp_path / "emulator.json"
    endpoints = {
        "px4_url": "udpout:127.0.0.1:14999",
        "winch_port": "/dev/pts/9",
        "qtm_port": "22223",
    }
    writer = threading.Timer(0.2, write_ready_file, (path, endpoints))
    writer.start()
    stop = cast(Any, SignalFlag())
    px4, winch, mocap = _args("px4", path), _args("winch", path), _args("mocap", path)
    t0 = time.monotonic()
    assert await_endpoints(px4, stop) and time.monotonic() - t0 >= 0.15  # it waited
    assert await_endpoints(winch, stop) and await_endpoints(mocap, stop)
    assert (px4.url, winch.port, mocap.qtm_port) == (endpoints["px4_url"], "/dev/pts/9", 22223)
    given = _args("winch", path)
    given.port = "/dev/ttyUSB0"  # a real servo: the profile's port, not the emulator's
    assert await_endpoints(given, stop) and given.port == "/dev/ttyUSB0"
    relay = _args("relay", path)  # no address to take
    assert await_endpoints(relay, stop) and relay.url is None


def test_an_address_the_emulator_did_not_announce_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "emulator.json"
    write_ready_file(path, {"px4_url": "", "px4_sim_link": "tcp:127.0.0.1:4560"})
    with pytest.raises(DriverError, match=r"emulator\.json: the emulator announced no 'px4_url'"):
        await_endpoints(_args("px4", path), cast(Any, SignalFlag()))


def test_a_stop_while_waiting_configures_nothing(tmp_path: Path) -> None:
    stop = SignalFlag()
    threading.Timer(0.1, stop.set).start()
    args = _args("px4", tmp_path / "never.json")
    assert await_endpoints(args, cast(Any, stop)) is False and args.url is None


def test_a_ready_file_is_never_seen_half_written(tmp_path: Path) -> None:
    path = tmp_path / "ready.json"
    write_ready_file(path, {"endpoint": "tcp/127.0.0.1:7447"})
    assert path.read_text() == '{"endpoint": "tcp/127.0.0.1:7447"}'
    assert list(tmp_path.iterdir()) == [path]  # the temporary name is gone
