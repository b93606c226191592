"""Device protocol cores and adapters (installed as ``ranger_driver.devices``).

Everything here is sans-I/O: bytes in, events out; commands out as bytes.
Nothing in this package touches a port, a clock, a thread or a file, and
nothing here imports from the rest of ``ranger_driver``.
"""
