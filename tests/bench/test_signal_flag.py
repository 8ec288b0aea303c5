"""The flag a stop signal sets (``hil.bench.supervision.SignalFlag``): its handler can never block
the process it stops. A ``threading.Event`` set from a handler does, when the signal lands while
the main thread is inside ``Event.wait()`` holding the Event's lock (a bench node stuck for ever
after its runner's death)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import threading

from hil.bench.supervision import SignalFlag

# A process that waits on the flag in a tight loop while signals rain on it (one every 0.5 ms),
# each handler setting the flag: with threading.Event this blocks inside the handler within a
# second (the handler runs in Condition.wait, which holds the lock that Event.set takes).
_HAMMER = textwrap.dedent(
    """
    import os, signal, threading, time
    from hil.bench.supervision import SignalFlag
    flag = SignalFlag()
    handled = 0
    def handler(*_):
        global handled
        handled += 1
        flag.set()
    signal.signal(signal.SIGUSR1, handler)
    done = threading.Event()
    def rain():
        while not done.is_set():
            os.kill(os.getpid(), signal.SIGUSR1)
            time.sleep(0.0005)
    threading.Thread(target=rain, daemon=True).start()
    t0 = time.monotonic()
    waits = 0
    while time.monotonic() - t0 < 1.5:
        flag.wait(0)
        waits += 1
    done.set()
    print(handled, waits)
    """
)


def test_a_handler_setting_the_flag_never_blocks_the_waiting_thread() -> None:
    out = subprocess.run(
        [sys.executable, "-c", _HAMMER], capture_output=True, text=True, timeout=30
    )
    assert out.returncode == 0, out.stderr[-2000:]
    handled, waits = map(int, out.stdout.split())
    assert handled > 100 and waits > 1000, out.stdout  # the signals did land during the waits


def test_set_wakes_every_waiter_and_stays_set() -> None:
    flag = SignalFlag()
    assert not flag.is_set() and flag.wait(0.01) is False
    woke: list[bool] = []
    waiters = [threading.Thread(target=lambda: woke.append(flag.wait(10.0))) for _ in range(3)]
    for w in waiters:
        w.start()
    flag.set()
    flag.set()  # a second set (a second signal) is harmless
    for w in waiters:
        w.join(5.0)
    assert woke == [True, True, True]
    assert flag.wait(0) is True and flag.wait(None) is True
    flag.close()
