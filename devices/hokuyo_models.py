"""Built-in Hokuyo model table: PP values and VV/II strings, used only when PP is unavailable.

Values from ../shared/docs/scip.md section 8.1 (PP per model, observed
where a capture exists) and sections 5.1/5.3 (VV/II strings). The adapter
prefers the device's own PP; the fake devices use this table to answer.
``lookup`` matches a model name loosely (case, vendor suffix, PROD text).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ranger_driver.devices.scip import PPInfo


@dataclass(frozen=True, slots=True)
class HokuyoModel:
    """One model: its PP parameters and typical VV/II strings."""

    name: str
    pp: PPInfo
    vv: dict[str, str] = field(default_factory=dict)
    ii: dict[str, str] = field(default_factory=dict)
    intensities: bool = False  # GE/ME supported
    scip1_at_boot: bool = False  # URG-04LX firmware 3.x boots in SCIP 1.1

    @property
    def scan_period(self) -> float:
        """Seconds per revolution (60 / SCAN)."""
        return 60.0 / self.pp.scan_rpm


_VENDOR = "Hokuyo Automatic Co.,Ltd."


def _model(
    name: str,
    pmodl: str,
    dmin: int,
    dmax: int,
    ares: int,
    amin: int,
    amax: int,
    afrt: int,
    rpm: int,
    *,
    prod: str,
    firm: str,
    prot: str = "SCIP 2.0",
    serial: str = "H0000000",
    ii: dict[str, str],
    intensities: bool = False,
    scip1_at_boot: bool = False,
) -> HokuyoModel:
    return HokuyoModel(
        name=name,
        pp=PPInfo(pmodl, dmin, dmax, ares, amin, amax, afrt, rpm),
        vv={"VEND": _VENDOR, "PROD": prod, "FIRM": firm, "PROT": prot, "SERI": serial},
        ii={"MODL": pmodl, **ii},
        intensities=intensities,
        scip1_at_boot=scip1_at_boot,
    )


def _ii(speed: str, mesm: str, sbps: str, stat: str = "Sensor works well.") -> dict[str, str]:
    return {
        "LASR": "OFF",
        "SCSP": speed,
        "MESM": mesm,
        "SBPS": sbps,
        "TIME": "000000",
        "STAT": stat,
    }


MODELS: dict[str, HokuyoModel] = {
    m.name: m
    for m in (
        _model(
            "URG-04LX", f"URG-04LX({_VENDOR})", 20, 5600, 1024, 44, 725, 384, 600,
            prod="SOKUIKI Sensor URG-04LX", firm="3.1.04(02/Aug./2007)", serial="H0706400",
            ii=_ii("Initial(600[rpm])<-Default setting by user", "IDLE",
                   "19200[bps]<-Default setting by user"),
            scip1_at_boot=True,
        ),
        _model(
            "URG-04LX-UG01", f"URG-04LX-UG01({_VENDOR})", 20, 5600, 1024, 44, 725, 384, 600,
            prod="SOKUIKI Sensor URG-04LX-UG01", firm="3.4.03(17/Dec./2012)",
            ii=_ii("Initial(600[rpm])<-Default setting by user", "IDLE", "USB Full Speed"),
        ),
        _model(
            "UTM-30LX", f"UTM-30LX({_VENDOR})", 23, 60000, 1440, 0, 1080, 540, 2400,
            prod="SOKUIKI Sensor TOP-URG UTM-30LX", firm="P.1.05(17/Apr./2009)",
            serial="00903971",
            ii=_ii("Initial(2400[rpm])<-Default setting by user", "CLASSIC", "USB Full Speed"),
            intensities=True,
        ),
        _model(
            "UTM-30LX-EW", "UTM-30LX-EW", 23, 60000, 1440, 0, 1080, 540, 2400,
            prod="UTM-30LX-EW", firm="1.1.0 (2011-09-30)", prot="SCIP 2.2",
            ii=_ii("2400", "000 Idle", "Ethernet 100 [Mbps]", "Stable 000 no error."),
            intensities=True,
        ),
        _model(
            "UST-10LX", "UST-10LX", 20, 30000, 1440, 0, 1080, 540, 2400,
            prod="UST-10LX", firm="4.1.0b-A", prot="SCIP 2.2",
            ii=_ii("2400", "Measuring by Sensitive Mode", "Ethernet 100 [Mbps]",
                   "sensor is working normally"),
            intensities=True,
        ),
        _model(
            "UXM-30LX-E", f"UXM-30LX-E({_VENDOR})", 100, 100000, 1440, 0, 760, 380, 1200,
            prod="SOKUIKI Sensor Tough-URG UXM-30LX-E", firm="0.3.01(11/Mar./2010)",
            serial="H0909106",
            ii=_ii("Initial(1200[rpm])", "STANDARD(max:100000[mm])", "USB Full Speed"),
            intensities=True,
        ),
    )
}  # fmt: skip


def _norm(text: str) -> str:
    return "".join(c for c in text.upper() if c.isalnum())


def lookup(name: str | None) -> HokuyoModel | None:
    """The table entry for a model name, PP ``MODL`` or VV ``PROD`` text; None if unknown.

    The longest matching name wins, so ``URG-04LX-UG01`` is not taken for ``URG-04LX``.
    """
    if not name:
        return None
    key = _norm(name.split("(")[0]) or _norm(name)
    if not key:
        return None
    best = None
    for model in MODELS.values():
        m = _norm(model.name)
        if m == key or (m in key and (best is None or len(m) > len(_norm(best.name)))):
            if m == key:
                return model
            best = model
    return best
