"""Design-time mu-synthesis toolchain (independent of the bus)."""
