"""The emulated MX-64 winch servo in a process of its own, as a real servo on a USB adapter is:
its answers do not wait for another program's threads.

    python -m hil.emulator.servo_process --ready-file F [--id 1] [--tension 0] [--stats-file F]

Creates the servo's pseudo-terminal, writes ``{"port": "/dev/pts/N"}`` to the ready file, and
runs the servo in real time (:class:`hil.emulator.dynamixel.EmulatorThread`) until SIGINT or
SIGTERM, or its parent dies; then writes the link's counts (:class:`LinkStats`) to the stats
file. Point a bench profile's ``[winch] port`` at the port to drive it with the real driver.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
from pathlib import Path

from hil.bench.supervision import SignalFlag, die_with_parent
from hil.emulator.dynamixel import EmulatedMX64, EmulatorThread, WinchParams


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hil.emulator.servo_process")
    parser.add_argument("--ready-file", type=Path, required=True, help="where the port goes")
    parser.add_argument("--stats-file", type=Path, default=None, help="link counts at exit")
    parser.add_argument("--id", type=int, default=1, help="Dynamixel ID (default 1)")
    parser.add_argument(
        "--tension", type=float, default=0.0, help="cable tension on the spool, N (default 0)"
    )
    args = parser.parse_args(argv)
    stop = SignalFlag()  # set in a signal handler: no threading.Event
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    die_with_parent(signal.SIGTERM)
    servo = EmulatedMX64(dxl_id=args.id, params=WinchParams(), l0=0.0)
    try:
        with EmulatorThread(servo, cable_tension_N=args.tension):
            args.ready_file.write_text(json.dumps({"port": servo.port_path}))
            while not stop.wait(0.1):
                pass
    finally:
        servo.close()
        if args.stats_file is not None:
            args.stats_file.write_text(json.dumps(dataclasses.asdict(servo.stats)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
