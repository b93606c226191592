"""RPLIDAR models: link speed, motor control, scan modes, nominal rates and datasheet ranges.

The adapter uses this table for the defaults (baud, typical scan mode, motor
control, the SensorSpec's range limits and nominal samples per revolution)
and the fake emulates each entry. Scan-mode tables follow what
GET_LIDAR_CONF reports on these units (mode ids, answer types, µs per
sample); values the vendor does not publish (C1/S-series tables) are
plausible choices that respect the link's bandwidth, not measurements.
"""

from __future__ import annotations

from dataclasses import dataclass

from ranger_driver.devices.rplidar_protocol import ANS_CAPSULE, ANS_DENSE, ANS_NODE, ANS_ULTRA


@dataclass(frozen=True, slots=True)
class ScanMode:
    id: int
    name: str
    answer_type: int
    us_per_sample: float
    max_distance: float  # metres

    @property
    def sample_rate(self) -> float:
        return 1e6 / self.us_per_sample


@dataclass(frozen=True, slots=True)
class RplidarModel:
    name: str
    model_byte: int
    hardware: int
    firmware: tuple[int, int]
    baud: int
    motor: str  # "dtr" (A1), "pwm" (accessory board), "rpm" (S series)
    scan_rate: float  # nominal revolutions per second
    min_range: float  # metres (datasheet)
    max_range: float
    modes: tuple[ScanMode, ...]
    typical: str  # name of the typical scan mode

    def mode(self, name: str) -> ScanMode:
        for m in self.modes:
            if m.name.lower() == name.lower():
                return m
        raise KeyError(
            f"scan mode {name!r} not offered by RPLIDAR {self.name} "
            f"(modes: {', '.join(m.name for m in self.modes)})"
        )

    @property
    def typical_mode(self) -> ScanMode:
        return self.mode(self.typical)

    def samples_per_rev(self, mode: ScanMode) -> float:
        return mode.sample_rate / self.scan_rate


def _std(us: float, dmax: float) -> ScanMode:
    return ScanMode(0, "Standard", ANS_NODE, us, dmax)


MODELS: dict[str, RplidarModel] = {
    m.name: m
    for m in (
        RplidarModel(
            "A1", 0x18, 7, (1, 29), 115200, "dtr", 5.5, 0.15, 12.0,
            (_std(500, 12), ScanMode(1, "Express", ANS_CAPSULE, 250, 12),
             ScanMode(2, "Boost", ANS_ULTRA, 125, 12)),
            "Standard",
        ),
        RplidarModel(
            "A2", 0x28, 5, (1, 27), 115200, "pwm", 10.0, 0.15, 12.0,
            (_std(500, 12), ScanMode(1, "Express", ANS_CAPSULE, 250, 12),
             ScanMode(2, "Boost", ANS_ULTRA, 125, 12)),
            "Boost",
        ),
        RplidarModel(
            "A3", 0x31, 6, (1, 26), 256000, "pwm", 10.0, 0.2, 25.0,
            (_std(500, 25), ScanMode(1, "Express", ANS_CAPSULE, 250, 25),
             ScanMode(2, "Boost", ANS_ULTRA, 62.5, 25),
             ScanMode(3, "Sensitivity", ANS_ULTRA, 62.5, 25),
             ScanMode(4, "Stability", ANS_ULTRA, 100, 25)),
            "Sensitivity",
        ),
        RplidarModel(
            "C1", 0x41, 18, (1, 2), 460800, "pwm", 10.0, 0.05, 12.0,
            (_std(200, 12), ScanMode(1, "DenseBoost", ANS_DENSE, 200, 12)),
            "DenseBoost",
        ),
        RplidarModel(
            "S1", 0x61, 18, (1, 4), 256000, "rpm", 10.0, 0.1, 40.0,
            (_std(250, 40), ScanMode(1, "DenseBoost", ANS_DENSE, 108.7, 40)),
            "DenseBoost",
        ),
        RplidarModel(
            "S2", 0x71, 18, (1, 1), 1000000, "rpm", 10.0, 0.05, 30.0,
            (_std(62.5, 30), ScanMode(1, "DenseBoost", ANS_DENSE, 31.25, 30)),
            "DenseBoost",
        ),
    )
}  # fmt: skip

DEFAULT_PWM = 660
MAX_PWM = 1023
DEFAULT_RPM = 600


def find_model(name: str) -> RplidarModel:
    """The model called ``name`` (case-insensitive; ``A1M8`` style names map to ``A1``)."""
    key = name.strip().upper()
    if key not in MODELS and len(key) > 2 and key[:2] in MODELS and key[0] == "A":
        key = key[:2]
    try:
        return MODELS[key]
    except KeyError:
        raise KeyError(f"unknown RPLIDAR model {name!r} (models: {', '.join(MODELS)})") from None


def model_for_byte(model_byte: int) -> RplidarModel | None:
    """The table entry with this GET_INFO model byte's series (A1M8 -> A1, ...)."""
    for m in MODELS.values():
        if m.model_byte >> 4 == model_byte >> 4:
            return m
    return None
