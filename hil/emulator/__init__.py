"""Emulated devices that speak the real device protocols (DESIGN.md §6)."""
