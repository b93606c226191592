"""Fake devices for tests and demos (installed as ``ranger_driver.fakes``).

Each fake is a device emulator built on the encoding side of the same codecs
the adapters decode with, served behind a real pty (``fakes.pty``) or over
loopback TCP. Scenes are deterministic (seeded); fault knobs inject noise,
drops, stalls, disconnects and reboots.
"""
