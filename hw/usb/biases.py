"""Bias and configuration parameters of iniVation cameras, by name, with the vendor's presets.

Values and layouts are libcaer's (``include/libcaer/devices/{dvs128,davis,dvxplorer}.h``,
``src/davis.c``, ``src/davis_common.h``, ``src/dvxplorer.c``):

* **DVS128**: 12 biases of 24 bits, sent together (36 bytes, big-endian, in address order) with vendor
  request 0xB8. Preset ``default``: libcaer's defaults, "based on DVS128 Fast biases" (jAER's
  ``DVS128Fast.xml``).
* **DAVIS**: one 16-bit word per bias, configuration module 5 (``DAVIS_CONFIG_BIAS``), written with the
  FPGA configuration request. Coarse-fine current biases: bit 0 enabled, 1 N-type ("sex N"), 2 normal
  type (else cascode), 3 normal current level, bits 4-11 fine, 12-14 coarse. VDAC voltage biases: bits
  0-5 voltage, 6-8 current. Shifted-source biases: bits 0-1 operating mode (0 shifted source, 1 high
  impedance, 2 tied to rail), 2-3 voltage level (0 split gate, 1 single diode, 2 double diode), 4-9 ref,
  10-15 reg. DAVIS240 (old 22-branch generator) and DAVIS346 (37-branch) have different addresses.
  Preset ``default``: libcaer's ``davisCommonSendDefaultChipConfig``.
* **DVXplorer**: bias registers of the sensor chip (configuration module 5, ``DEVICE_DVS``), preset by
  the five "simple" sensitivities libcaer ships (``very_low`` ... ``very_high``; ``default``).

A bias is given either as an int (the raw word) or as a dict of its fields, e.g.
``{"coarse": 5, "fine": 255}`` (other fields take the defaults of libcaer's ``CF_N_TYPE``/``CF_P_TYPE``:
enabled, normal type and current level; the sex comes from the bias' name ending in ``Bn``/``Bp``).
"""
from __future__ import annotations

from dataclasses import dataclass

COARSE_CURRENTS_PA = (11, 94, 756, 6054, 48437, 387500, 3100000, 24800000)   # libcaer coarseCurrents


def coarse_fine(coarse: int, fine: int, enabled: bool = True, n_type: bool = True, normal: bool = True,
                current_normal: bool = True) -> int:
    """libcaer ``caerBiasCoarseFineGenerate``."""
    if not (0 <= coarse <= 7 and 0 <= fine <= 255):
        raise ValueError(f"coarse must be 0..7 and fine 0..255 (got {coarse}, {fine})")
    return (int(enabled) | int(n_type) << 1 | int(normal) << 2 | int(current_normal) << 3
            | fine << 4 | coarse << 12)


def parse_coarse_fine(v: int) -> dict:
    return {"coarse": (v >> 12) & 7, "fine": (v >> 4) & 0xFF, "enabled": bool(v & 1), "n_type": bool(v & 2),
            "normal": bool(v & 4), "current_normal": bool(v & 8)}


def coarse_fine_current_pa(v: int) -> float:
    """The nominal current of a coarse-fine bias (libcaer ``caerBiasCoarseFineToCurrent``)."""
    f = parse_coarse_fine(v)
    return 0.0 if f["fine"] == 0 else round(COARSE_CURRENTS_PA[f["coarse"]] * f["fine"] / 255.0)


def vdac(voltage: int, current: int) -> int:
    """libcaer ``caerBiasVDACGenerate``."""
    if not (0 <= voltage <= 63 and 0 <= current <= 7):
        raise ValueError(f"VDAC voltage must be 0..63 and current 0..7 (got {voltage}, {current})")
    return voltage | current << 6


SS_MODES = {"shifted_source": 0, "hi_z": 1, "tied_to_rail": 2}
SS_LEVELS = {"split_gate": 0, "single_diode": 1, "double_diode": 2}


def shifted_source(ref: int, reg: int, mode: str = "shifted_source", level: str = "split_gate") -> int:
    """libcaer ``caerBiasShiftedSourceGenerate``."""
    if not (0 <= ref <= 63 and 0 <= reg <= 63):
        raise ValueError(f"shifted-source ref and reg must be 0..63 (got {ref}, {reg})")
    return SS_MODES[mode] | SS_LEVELS[level] << 2 | ref << 4 | reg << 10


@dataclass(frozen=True)
class Bias:
    name: str
    address: int
    kind: str          # "dvs128" (24-bit current), "coarse_fine", "vdac", "shifted_source", "register"

    def encode(self, value) -> int:
        if isinstance(value, (int,)) and not isinstance(value, bool):
            v = int(value)
        elif isinstance(value, dict):
            v = self._from_fields(dict(value))
        else:
            raise TypeError(f"bias {self.name}: give an int or a dict of fields, not {value!r}")
        limit = {"dvs128": 1 << 24, "register": 1 << 8}.get(self.kind, 1 << 16)
        if not 0 <= v < limit:
            raise ValueError(f"bias {self.name}: {v} does not fit {limit.bit_length() - 1} bits")
        return v

    def _from_fields(self, f):
        if self.kind == "coarse_fine":
            f.setdefault("n_type", self.name.lower().endswith("bn"))
            return coarse_fine(**f)
        if self.kind == "vdac":
            return vdac(**f)
        if self.kind == "shifted_source":
            return shifted_source(**f)
        raise TypeError(f"bias {self.name} takes a raw int")


def _cf_n(c, f, **kw):
    return coarse_fine(c, f, n_type=True, **kw)


def _cf_p(c, f, **kw):
    return coarse_fine(c, f, n_type=False, **kw)


# ----------------------------------------------------------------------------------------- DVS128
DVS128_BIASES = tuple(Bias(n, i, "dvs128") for i, n in enumerate(
    ("cas", "injGnd", "reqPd", "puX", "diffOff", "req", "refr", "puY", "diffOn", "diff", "foll", "pr")))
DVS128_PRESETS = {"default": {"cas": 1992, "injGnd": 1108364, "reqPd": 16777215, "puX": 8159221, "diffOff": 132,
                              "req": 309590, "refr": 969, "puY": 16777215, "diffOn": 209996, "diff": 13125,
                              "foll": 271, "pr": 217}}

# ------------------------------------------------------------------------------------------ DAVIS
_DAVIS240 = [("DiffBn", 0, "coarse_fine"), ("OnBn", 1, "coarse_fine"), ("OffBn", 2, "coarse_fine"),
             ("ApsCasEpc", 3, "coarse_fine"), ("DiffCasBnc", 4, "coarse_fine"), ("ApsROSFBn", 5, "coarse_fine"),
             ("LocalBufBn", 6, "coarse_fine"), ("PixInvBn", 7, "coarse_fine"), ("PrBp", 8, "coarse_fine"),
             ("PrSFBp", 9, "coarse_fine"), ("RefrBp", 10, "coarse_fine"), ("AEPdBn", 11, "coarse_fine"),
             ("LcolTimeoutBn", 12, "coarse_fine"), ("AEPuXBp", 13, "coarse_fine"), ("AEPuYBp", 14, "coarse_fine"),
             ("IFThrBn", 15, "coarse_fine"), ("IFRefrBn", 16, "coarse_fine"), ("PadFollBn", 17, "coarse_fine"),
             ("ApsOverflowLevelBn", 18, "coarse_fine"), ("BiasBuffer", 19, "coarse_fine"),
             ("SSP", 20, "shifted_source"), ("SSN", 21, "shifted_source")]
_DAVIS346 = [("ApsOverflowLevel", 0, "vdac"), ("ApsCas", 1, "vdac"), ("AdcRefHigh", 2, "vdac"),
             ("AdcRefLow", 3, "vdac"), ("AdcTestVoltage", 4, "vdac"), ("LocalBufBn", 8, "coarse_fine"),
             ("PadFollBn", 9, "coarse_fine"), ("DiffBn", 10, "coarse_fine"), ("OnBn", 11, "coarse_fine"),
             ("OffBn", 12, "coarse_fine"), ("PixInvBn", 13, "coarse_fine"), ("PrBp", 14, "coarse_fine"),
             ("PrSFBp", 15, "coarse_fine"), ("RefrBp", 16, "coarse_fine"), ("ReadoutBufBp", 17, "coarse_fine"),
             ("ApsROSFBn", 18, "coarse_fine"), ("AdcCompBp", 19, "coarse_fine"), ("ColSelLowBn", 20, "coarse_fine"),
             ("DACBufBp", 21, "coarse_fine"), ("LcolTimeoutBn", 22, "coarse_fine"), ("AEPdBn", 23, "coarse_fine"),
             ("AEPuXBp", 24, "coarse_fine"), ("AEPuYBp", 25, "coarse_fine"), ("IFRefrBn", 26, "coarse_fine"),
             ("IFThrBn", 27, "coarse_fine"), ("BiasBuffer", 34, "coarse_fine"), ("SSP", 35, "shifted_source"),
             ("SSN", 36, "shifted_source")]
DAVIS240_BIASES = tuple(Bias(*b) for b in _DAVIS240)
DAVIS346_BIASES = tuple(Bias(*b) for b in _DAVIS346)

_SS = shifted_source(1, 33)
DAVIS240_PRESETS = {"default": {
    "DiffBn": _cf_n(4, 39), "OnBn": _cf_n(5, 255), "OffBn": _cf_n(4, 0), "ApsCasEpc": _cf_n(5, 185, normal=False),
    "DiffCasBnc": _cf_n(5, 115, normal=False), "ApsROSFBn": _cf_n(6, 219), "LocalBufBn": _cf_n(5, 164),
    "PixInvBn": _cf_n(6, 144), "PrBp": _cf_p(2, 58), "PrSFBp": _cf_p(1, 16), "RefrBp": _cf_p(4, 25),
    "AEPdBn": _cf_n(6, 91), "LcolTimeoutBn": _cf_n(5, 49), "AEPuXBp": _cf_p(4, 80), "AEPuYBp": _cf_p(7, 152),
    "IFThrBn": _cf_n(5, 255), "IFRefrBn": _cf_n(5, 255), "PadFollBn": _cf_n(7, 215),
    "ApsOverflowLevelBn": _cf_n(6, 253), "BiasBuffer": _cf_n(5, 254), "SSP": _SS, "SSN": _SS}}
DAVIS346_PRESETS = {"default": {
    "ApsOverflowLevel": vdac(27, 6), "ApsCas": vdac(21, 6), "AdcRefHigh": vdac(32, 7), "AdcRefLow": vdac(1, 7),
    "AdcTestVoltage": vdac(21, 7), "LocalBufBn": _cf_n(5, 164), "PadFollBn": _cf_n(7, 215, enabled=False),
    "DiffBn": _cf_n(4, 39), "OnBn": _cf_n(5, 255), "OffBn": _cf_n(4, 1), "PixInvBn": _cf_n(6, 144),
    "PrBp": _cf_p(2, 58), "PrSFBp": _cf_p(1, 16), "RefrBp": _cf_p(4, 25), "ReadoutBufBp": _cf_p(6, 20),
    "ApsROSFBn": _cf_n(6, 219), "AdcCompBp": _cf_p(5, 20), "ColSelLowBn": _cf_n(0, 1), "DACBufBp": _cf_p(6, 60),
    "LcolTimeoutBn": _cf_n(5, 49), "AEPdBn": _cf_n(6, 91), "AEPuXBp": _cf_p(4, 80), "AEPuYBp": _cf_p(7, 152),
    "IFRefrBn": _cf_n(5, 255), "IFThrBn": _cf_n(5, 255), "BiasBuffer": _cf_n(5, 254), "SSP": _SS, "SSN": _SS}}

# -------------------------------------------------------------------------------------- DVXplorer
# sensor registers (libcaer src/dvxplorer.h), written through configuration module 5 (DEVICE_DVS)
DVX_REGISTERS = {"current_range_log_sf_on_rest": 0x000B, "current_range_loga_logd_monitor": 0x000C,
                 "current_level_sf_off": 0x0012, "current_amp": 0x0018, "current_on": 0x001C,
                 "current_off": 0x001E}
DVXPLORER_BIASES = tuple(Bias(n, a, "register") for n, a in DVX_REGISTERS.items())
_DVX_COMMON = {"current_amp": 0x04, "current_range_loga_logd_monitor": 0x14}
DVXPLORER_PRESETS = {
    "very_low": {**_DVX_COMMON, "current_range_log_sf_on_rest": 0x06, "current_level_sf_off": 0x7D,
                 "current_on": 0x06, "current_off": 0x02},
    "low": {**_DVX_COMMON, "current_range_log_sf_on_rest": 0x06, "current_level_sf_off": 0x7D,
            "current_on": 0x03, "current_off": 0x05},
    "default": {**_DVX_COMMON, "current_range_log_sf_on_rest": 0x06, "current_level_sf_off": 0x7D,
                "current_on": 0x00, "current_off": 0x08},
    "high": {**_DVX_COMMON, "current_range_log_sf_on_rest": 0x04, "current_level_sf_off": 0x7F,
             "current_on": 0x05, "current_off": 0x03},
    "very_high": {**_DVX_COMMON, "current_range_log_sf_on_rest": 0x04, "current_level_sf_off": 0x7F,
                  "current_on": 0x02, "current_off": 0x06},
}


def table(biases) -> dict:
    return {b.name: b for b in biases}
