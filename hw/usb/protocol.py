"""The USB protocol of iniVation cameras: identifiers, vendor requests, configuration addresses and the
start / stop sequences, per libcaer (``src/usb_utils.{h,c}``, ``src/dvs128.{h,c}``, ``src/davis.{h,c}``,
``src/davis_common.h``, ``src/dvxplorer.{h,c}``; addresses from ``include/libcaer/devices/*.h``).

Every camera has vendor ID 0x152A and is used through interface 0, configuration 1.

* **DVS128** (PID 0x8400, firmware >= 14): events on bulk IN 0x86 (8 transfers of 4 KiB in libcaer);
  vendor requests 0xB3 start / 0xB4 stop the stream, 0xB8 sends the 12 biases (36 bytes), 0xBB resets the
  timestamp counter, 0xBD the pixel array, 0xBE sets timestamp master (wValue 1 / 0).
* **DAVIS** FX2 (PID 0x841B, firmware >= 4) and FX3 (PID 0x841A, firmware >= 6), logic version 18 (patch
  >= 1); **DVXplorer** (PID 0x8419, firmware >= 8, logic 18 patch >= 2): events on bulk IN 0x82 (8
  transfers of 8 KiB). Configuration goes through the FPGA: vendor request 0xBF with wValue = module,
  wIndex = parameter and a 4-byte big-endian value (OUT to set, IN to read); 0xC2 sets several at once.
* Start (DAVIS, libcaer ``davisDataStart``): stop everything (DVS, APS, IMU, external input, MUX, timestamp
  counter, USB, chip), wait 10 ms, clear the endpoint halt, submit the transfers, run the chip, wait 200 ms
  for the biases to settle, run USB, the timestamp counter and the MUX, wait 50 ms, then run DVS, APS, IMU
  and the external-input detector. Stop: the reverse. DVXplorer is the same without the chip / APS steps,
  then resets the sensor's timestamp and puts it in streaming mode.
"""
from __future__ import annotations

import struct
import time
from dataclasses import dataclass, field

from . import biases as B

VID = 0x152A
INTERFACE = 0

# -------------------------------------------------------------------------------------- vendor requests
REQ_FPGA_CONFIG = 0xBF
REQ_FPGA_CONFIG_MULTIPLE = 0xC2
REQ_DVS128_START, REQ_DVS128_STOP, REQ_DVS128_BIASES = 0xB3, 0xB4, 0xB8
REQ_DVS128_RESET_TS, REQ_DVS128_RESET_ARRAY, REQ_DVS128_TS_MASTER = 0xBB, 0xBD, 0xBE

# ----------------------------------------------------------------------------- configuration modules
MUX, DVS, APS, IMU, EXTINPUT, BIAS, SYSINFO, USB = 0, 1, 2, 3, 4, 5, 6, 9
DVX_CHIP, DVX_CROPPER, DVX_ACTIVITY, DVX_CHIP_BIAS = 20, 21, 22, 23     # DVXplorer host-side modules

# named parameters: "module.name" -> (module, address). DAVIS and DVXplorer share MUX/DVS/IMU/EXTINPUT/
# SYSINFO/USB addresses for the entries below.
CONFIG = {
    "mux.run": (MUX, 0), "mux.timestamp_run": (MUX, 1), "mux.timestamp_reset": (MUX, 2), "mux.run_chip": (MUX, 3),
    "mux.drop_extinput_on_stall": (MUX, 4), "mux.drop_dvs_on_stall": (MUX, 5),
    "mux.statistics_dvs_dropped": (MUX, 83),
    "dvs.size_columns": (DVS, 0), "dvs.size_rows": (DVS, 1), "dvs.orientation": (DVS, 2), "dvs.run": (DVS, 3),
    "aps.size_columns": (APS, 0), "aps.size_rows": (APS, 1), "aps.run": (APS, 4), "aps.exposure": (APS, 12),
    "aps.frame_interval": (APS, 13), "aps.global_shutter": (APS, 7),
    "imu.type": (IMU, 0), "imu.orientation": (IMU, 1), "imu.run_accelerometer": (IMU, 2),
    "imu.run_gyroscope": (IMU, 3), "imu.run_temperature": (IMU, 4),
    "extinput.run_detector": (EXTINPUT, 0), "extinput.detect_rising": (EXTINPUT, 1),
    "extinput.detect_falling": (EXTINPUT, 2), "extinput.detect_pulses": (EXTINPUT, 3),
    "sysinfo.logic_version": (SYSINFO, 0), "sysinfo.chip_id": (SYSINFO, 1), "sysinfo.is_master": (SYSINFO, 2),
    "sysinfo.logic_clock": (SYSINFO, 3), "sysinfo.adc_clock": (SYSINFO, 4), "sysinfo.usb_clock": (SYSINFO, 5),
    "sysinfo.clock_deviation": (SYSINFO, 6), "sysinfo.logic_patch": (SYSINFO, 7),
    "usb.run": (USB, 0), "usb.early_packet_delay": (USB, 1),
}
DVX_CONFIG = {"dvx.mode": (DVX_CHIP, 0), "dvx.timestamp_reset": (DVX_CHIP, 29)}
DVX_MODE_OFF, DVX_MODE_STREAM = 0, 2
DVX_DEVICE_DVS = 5                   # the sensor's own register space (libcaer DEVICE_DVS)
DVX_REG_MODE, DVX_REG_TIMESTAMP_RESET = 0x3000, 0x3238

# DAVIS chip identifiers (libcaer DAVIS_CHIP_*)
CHIPS = {0: "DAVIS240A", 1: "DAVIS240B", 2: "DAVIS240C", 3: "DAVIS128", 4: "DAVIS346A", 5: "DAVIS346B",
         6: "DAVIS640", 7: "DAVIS640H", 8: "DAVIS208", 9: "DAVIS346C", 19: "DVXplorer Lite", 20: "DVXplorer"}


@dataclass(frozen=True)
class Model:
    """One USB product: how to find it and how to stream from it."""
    name: str               # "DVS128", "DAVIS FX2", "DAVIS FX3", "DVXplorer"
    family: str             # decoder family: "DVS128", "DAVIS", "DVXplorer"
    pid: int
    endpoint: int
    transfer_size: int
    min_firmware: int
    logic_version: int | None = None
    min_logic_patch: int | None = None
    transfers: int = 8


MODELS = {
    0x8400: Model("DVS128", "DVS128", 0x8400, 0x86, 4096, 14),
    0x841B: Model("DAVIS FX2", "DAVIS", 0x841B, 0x82, 8192, 4, 18, 1),
    0x841A: Model("DAVIS FX3", "DAVIS", 0x841A, 0x82, 8192, 6, 18, 1),
    0x8419: Model("DVXplorer", "DVXplorer", 0x8419, 0x82, 8192, 8, 18, 2),
}
MODEL_BY_NAME = {m.name: m for m in MODELS.values()}


@dataclass
class DeviceInfo:
    """What discovery reports about one camera."""
    model: str
    serial: str
    firmware: int
    width: int | None = None
    height: int | None = None
    chip: str | None = None
    logic_version: int | None = None
    bus: int | None = None
    address: int | None = None
    emulated: bool = False
    error: str | None = None       # e.g. "no permission (see docs/live.md)", "firmware 3 < 4"
    extra: dict = field(default_factory=dict)

    def line(self) -> str:
        geo = f"{self.width}x{self.height}" if self.width else "?x?"
        where = "emulated" if self.emulated else f"bus {self.bus} address {self.address}"
        s = (f"{self.model:<10} serial {self.serial:<9} firmware {self.firmware:<3} "
             f"{('logic ' + str(self.logic_version)) if self.logic_version is not None else '':<9} "
             f"{geo:<8} {self.chip or '':<10} {where}")
        return s + (f"  ({self.error})" if self.error else "")


def _be32(v: int) -> bytes:
    return struct.pack(">I", int(v) & 0xFFFFFFFF)


class Device:
    """Configuration and start / stop of one camera over a transport (``hw/usb/transport.py``)."""
    family = "?"
    biases: dict = {}
    presets: dict = {}

    def __init__(self, transport, model: Model):
        self.t = transport
        self.model = model
        self._bias_values: dict = {}

    # FPGA configuration (DAVIS, DVXplorer)
    def config_set(self, module: int, param: int, value: int):
        self.t.control_out(REQ_FPGA_CONFIG, module, param, _be32(value))

    def config_get(self, module: int, param: int) -> int:
        data = self.t.control_in(REQ_FPGA_CONFIG, module, param, 4)
        if len(data) != 4:
            raise OSError(f"{self.model.name}: configuration read ({module}, {param}) returned {len(data)} bytes")
        return struct.unpack(">I", bytes(data))[0]

    def set(self, name: str, value: int):
        """Set a named configuration parameter (``CONFIG`` keys, e.g. ``"dvs.run"``)."""
        module, param = CONFIG.get(name) or DVX_CONFIG.get(name) or (None, None)
        if module is None:
            raise KeyError(f"unknown parameter {name!r} (known: {sorted(CONFIG)})")
        self.config_set(module, param, value)

    def get(self, name: str) -> int:
        module, param = CONFIG.get(name) or DVX_CONFIG.get(name) or (None, None)
        if module is None:
            raise KeyError(f"unknown parameter {name!r} (known: {sorted(CONFIG)})")
        return self.config_get(module, param)

    # biases
    def set_bias(self, name: str, value):
        if name not in self.biases:
            raise KeyError(f"{self.model.name} has no bias {name!r} (biases: {sorted(self.biases)})")
        b = self.biases[name]
        v = b.encode(value)
        self._bias_values[name] = v
        self._send_bias(b, v)

    def get_bias(self, name: str) -> int | None:
        return self._bias_values.get(name)

    def apply_preset(self, name: str):
        if name not in self.presets:
            raise KeyError(f"{self.model.name} has no bias preset {name!r} (presets: {sorted(self.presets)})")
        for k, v in self.presets[name].items():
            self.set_bias(k, v)

    def _send_bias(self, bias, value):
        self.config_set(BIAS, bias.address, value)

    # overridden per family
    def info(self) -> DeviceInfo:
        raise NotImplementedError

    def decoder(self):
        raise NotImplementedError

    def send_default_config(self):
        self.apply_preset("default")

    def start(self, submit):
        """Start streaming; ``submit()`` starts the bulk transfers at the right step of the sequence."""
        raise NotImplementedError

    def stop(self):
        raise NotImplementedError

    def device_dropped(self) -> int | None:
        """Events the device itself dropped on a transfer stall (DAVIS / DVXplorer statistics), if known."""
        return None


class Dvs128(Device):
    family = "DVS128"
    biases = B.table(B.DVS128_BIASES)
    presets = B.DVS128_PRESETS

    def info(self) -> DeviceInfo:
        return DeviceInfo("DVS128", self.t.serial, self.t.bcd_device & 0xFF, 128, 128, "DVS128", None,
                          self.t.bus, self.t.address, getattr(self.t, "emulated", False))

    def decoder(self):
        from encoders.codecs.inivation_usb import Dvs128Decoder
        return Dvs128Decoder()

    def _send_bias(self, bias, value):
        # the DVS128 takes all 12 biases at once, in address order, 3 bytes big-endian each
        vals = dict(self.presets["default"])
        vals.update(self._bias_values)
        payload = b"".join(struct.pack(">I", vals[b.name])[1:] for b in sorted(self.biases.values(),
                                                                                 key=lambda b: b.address))
        self.t.control_out(REQ_DVS128_BIASES, 0, 0, payload)

    def start(self, submit):
        submit()
        self.t.control_out(REQ_DVS128_START, 0, 0, b"")

    def stop(self):
        self.t.control_out(REQ_DVS128_STOP, 0, 0, b"")

    def reset_timestamps(self):
        self.t.control_out(REQ_DVS128_RESET_TS, 0, 0, b"")


class Davis(Device):
    family = "DAVIS"

    def __init__(self, transport, model):
        super().__init__(transport, model)
        self._info = None
        # the waits of the start sequence let a real FPGA drain and biases settle; an emulator needs none
        self.sleep = (lambda s: None) if getattr(transport, "emulated", False) else time.sleep

    def info(self) -> DeviceInfo:
        if self._info is None:
            g = lambda name: self.get(name)  # noqa: E731
            chip_id = g("sysinfo.chip_id")
            cols, rows = g("dvs.size_columns"), g("dvs.size_rows")
            orient = g("dvs.orientation")
            invert = bool(orient & 4)
            w, h = (rows, cols) if invert else (cols, rows)
            self._info = DeviceInfo(self.family if self.family == "DVXplorer" else "DAVIS", self.t.serial,
                                    self.t.bcd_device & 0xFF, w, h, CHIPS.get(chip_id, f"chip {chip_id}"),
                                    g("sysinfo.logic_version"), self.t.bus, self.t.address,
                                    getattr(self.t, "emulated", False),
                                    extra={"chip_id": chip_id, "invert_xy": invert,
                                           "imu_type": g("imu.type"), "imu_orientation": g("imu.orientation"),
                                           "usb_clock_mhz": g("sysinfo.usb_clock"),
                                           "is_master": bool(g("sysinfo.is_master"))})
            if self.model.logic_version is not None and self._info.logic_version != self.model.logic_version:
                self._info.error = (f"logic version {self._info.logic_version}, libcaer needs "
                                    f"{self.model.logic_version} (update the firmware with iniVation's Flashy)")
        return self._info

    @property
    def chip(self) -> str:
        return self.info().chip

    @property
    def biases(self):
        return B.table(B.DAVIS240_BIASES if self.chip.startswith("DAVIS240") else B.DAVIS346_BIASES)

    @property
    def presets(self):
        return B.DAVIS240_PRESETS if self.chip.startswith("DAVIS240") else B.DAVIS346_PRESETS

    def decoder(self):
        from encoders.codecs.inivation_usb import IMU_MPU6X50, IMU_MPU9250, DavisDecoder
        i = self.info()
        flip = i.extra.get("imu_orientation", 0) & 7
        return DavisDecoder(i.width, i.height, i.extra.get("invert_xy", False), flip,
                            IMU_MPU9250 if i.extra.get("imu_type") == 2 else IMU_MPU6X50)

    def send_default_config(self):
        self.apply_preset("default")
        for name, v in (("mux.timestamp_reset", 0), ("mux.drop_extinput_on_stall", 1), ("mux.drop_dvs_on_stall", 1),
                        ("extinput.detect_rising", 0), ("extinput.detect_falling", 0), ("extinput.detect_pulses", 1)):
            self.set(name, v)
        self.set_early_packet_delay(8)

    def set_early_packet_delay(self, blocks_125us: int):
        """Send a USB packet at least every ``blocks_125us`` x 125 us (libcaer default 8: 1 ms); the FPGA
        counts USB clock cycles."""
        mhz = self.info().extra.get("usb_clock_mhz") or 30
        self.set("usb.early_packet_delay", round(blocks_125us * 125 * mhz))

    _RUN = ("dvs.run", "aps.run", "imu.run_accelerometer", "imu.run_gyroscope", "imu.run_temperature",
            "extinput.run_detector")

    def _all_off(self):
        for name in self._RUN + ("mux.run", "mux.timestamp_run", "usb.run", "mux.run_chip"):
            self.set(name, 0)

    def start(self, submit):
        self._all_off()
        self.sleep(0.010)                           # FPGA buffers drain
        self.t.clear_halt(self.model.endpoint)
        submit()
        self.set("mux.run_chip", 1)
        self.sleep(0.200)                           # biases settle
        for name in ("usb.run", "mux.timestamp_run", "mux.run"):
            self.set(name, 1)
        self.sleep(0.050)
        for name in self._RUN:
            self.set(name, 1)

    def stop(self):
        self._all_off()

    def device_dropped(self):
        try:
            return self.get("mux.statistics_dvs_dropped")
        except OSError:
            return None


class Dvxplorer(Davis):
    family = "DVXplorer"
    biases = B.table(B.DVXPLORER_BIASES)
    presets = B.DVXPLORER_PRESETS
    _RUN = ("dvs.run", "imu.run_accelerometer", "imu.run_gyroscope", "imu.run_temperature", "extinput.run_detector")

    def info(self) -> DeviceInfo:
        i = super().info()
        i.model = "DVXplorer"
        return i

    def decoder(self):
        from encoders.codecs.inivation_usb import DvxplorerDecoder
        i = self.info()
        return DvxplorerDecoder(i.width, i.height, i.extra.get("invert_xy", False),
                                i.extra.get("imu_orientation", 0) & 7)

    def _send_bias(self, bias, value):
        self.config_set(DVX_DEVICE_DVS, bias.address, value)

    def send_default_config(self):
        self.apply_preset("default")
        for name, v in (("mux.timestamp_reset", 0), ("mux.drop_extinput_on_stall", 1), ("mux.drop_dvs_on_stall", 0)):
            self.set(name, v)
        self.set_early_packet_delay(8)

    def _all_off(self):
        for name in self._RUN + ("mux.run", "mux.timestamp_run", "usb.run"):
            self.set(name, 0)

    def start(self, submit):
        self._all_off()
        self.sleep(0.010)
        self.t.clear_halt(self.model.endpoint)
        submit()
        for name in ("usb.run", "mux.timestamp_run", "mux.run"):
            self.set(name, 1)
        self.sleep(0.050)
        for name in self._RUN:
            self.set(name, 1)
        self.config_set(DVX_DEVICE_DVS, DVX_REG_TIMESTAMP_RESET, 1)   # libcaer DVX_DVS_CHIP_TIMESTAMP_RESET
        self.config_set(DVX_DEVICE_DVS, DVX_REG_TIMESTAMP_RESET, 0)
        self.config_set(DVX_DEVICE_DVS, DVX_REG_MODE, DVX_MODE_STREAM)

    def stop(self):
        self.config_set(DVX_DEVICE_DVS, DVX_REG_MODE, DVX_MODE_OFF)
        self._all_off()


FAMILIES = {"DVS128": Dvs128, "DAVIS": Davis, "DVXplorer": Dvxplorer}


def make_device(transport) -> Device:
    model = MODELS.get(transport.pid)
    if model is None:
        raise ValueError(f"USB device {VID:04x}:{transport.pid:04x} is not a supported iniVation camera")
    return FAMILIES[model.family](transport, model)
