"""Payload electromagnet relay on a Pi GPIO (gpiozero), with a two-step armed release."""

from drivers.relay.driver import RelayConfig, RelayDriver

__all__ = ["RelayConfig", "RelayDriver"]
