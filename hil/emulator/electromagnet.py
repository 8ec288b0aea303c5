"""The electromagnet of the payload release (Section IV-C-2, Fig. 9), read from the relay's GPIO.

The relay module is low-level triggered: its IN line LOW closes the relay and energizes the
magnet, which holds the payload; HIGH opens it and the payload drops. This model reads the line
through gpiozero every plant step and exposes ``holding`` and the time the magnet let go; the
plant turns that into its payload release (state index 25 to 1.0, :mod:`hil.model.state`).

Where the level comes from (``ElectromagnetParams.pin`` through a gpiozero pin factory):

* tests: ``MockFactory`` shares one pin object per number, so the model reads the relay
  driver's own output pin (``undriven_level=True``: a pin that is no longer an output floats,
  and the module's pull-up reads HIGH, i.e. released);
* bench: a separate input wired to the relay's IN line, with ``undriven_level=None`` (the input
  reads the real line level). Never open the relay's output pin from a second process: gpiozero's
  pigpio pin constructor makes the pin an input, which drops the payload.

Choices: ``release_delay_s`` = 15 ms, relay drop-out (~5 ms) plus field decay of a small holding
magnet (~10 ms). Once released the payload stays released: re-energizing later does not catch
it again (``attach()`` models the operator attaching a new payload).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from gpiozero import Device

from hil.recording.cdr import NS_PER_S


@dataclass(frozen=True)
class ElectromagnetParams:
    pin: int | str = 17  # GPIO whose level is the relay's IN line
    energize_level: bool = False  # low-level triggered relay: LOW closes it
    undriven_level: bool | None = True  # level of the line when the pin is not an output
    release_delay_s: float = 0.015

    def __post_init__(self) -> None:
        if not 0.0 <= self.release_delay_s <= 1.0:
            raise ValueError(
                f"ElectromagnetParams.release_delay_s: must be in [0, 1] s, "
                f"got {self.release_delay_s}"
            )


class Electromagnet:
    """Holds the payload while the relay is closed; lets go ``release_delay_s`` after it opens."""

    def __init__(self, params: ElectromagnetParams | None = None, pin_factory: Any = None) -> None:
        self.params = params or ElectromagnetParams()
        factory = pin_factory if pin_factory is not None else Device.pin_factory
        if factory is None:
            raise ValueError(
                "Electromagnet: no gpiozero pin factory (pass pin_factory= or set "
                "Device.pin_factory, e.g. MockFactory() in tests)"
            )
        self._pin = factory.pin(self.params.pin)
        self.holding = True
        self.relay_opened_ns: int | None = None  # first update that saw the relay open
        self.release_time_ns: int | None = None  # when the magnet let go

    @property
    def level(self) -> bool:
        """Electrical level of the relay's IN line (True = HIGH)."""
        undriven = self.params.undriven_level
        if undriven is not None and self._pin.function != "output":
            return undriven
        return bool(round(float(self._pin.state)))

    @property
    def relay_closed(self) -> bool:
        """The relay is closed (magnet energized) right now."""
        return self.level == self.params.energize_level

    def update(self, t_ns: int) -> bool:
        """Read the line at bus time ``t_ns`` (call every plant step); returns ``holding``."""
        if not self.holding:
            return False
        if self.relay_closed:
            self.relay_opened_ns = None  # a glitch shorter than the delay does not drop it
            return True
        if self.relay_opened_ns is None:
            self.relay_opened_ns = int(t_ns)
        release_ns = self.relay_opened_ns + round(self.params.release_delay_s * NS_PER_S)
        if t_ns >= release_ns:
            self.holding = False
            self.release_time_ns = release_ns
        return self.holding

    def attach(self) -> None:
        """A new payload is put on the magnet (it drops again if the relay stays open)."""
        self.holding = True
        self.relay_opened_ns = None
        self.release_time_ns = None
