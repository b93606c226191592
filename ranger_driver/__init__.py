"""ranger_driver: serial laser scanners and rangefinders to Player ranger log files.

The flow runs one way: bytes -> device adapter (``ranger_driver.devices``) ->
device frames -> scan assembler -> records -> log writer.
"""

__version__ = "0.1.0"
