"""Finding cameras: every USB device with iniVation's vendor ID and a known product ID, with its serial,
model, firmware (``bcdDevice & 0xFF``), logic version and resolution, as libcaer's ``usbDeviceFind`` reports
them. A device that cannot be opened is still listed, with the reason (most often permissions: see the udev
rules in ``hw/usb/65-mahowald-inivation.rules`` and docs/live.md)."""
from __future__ import annotations

from .protocol import MODELS, VID, DeviceInfo, make_device
from .transport import LibusbTransport, NoBackend, load_usb1


class NoDevice(LookupError):
    """No camera matches."""


def _open_error(e) -> str:
    name = type(e).__name__
    if "Access" in name:
        return "no permission to open it (install the udev rules, see docs/live.md)"
    if "Busy" in name:
        return "in use by another program"
    return f"cannot open it ({name})"


def discover() -> list[DeviceInfo]:
    """Attached cameras (raises ``NoBackend`` without the ``usb`` extra)."""
    usb1 = load_usb1()
    found = []
    with usb1.USBContext() as ctx:
        for dev in ctx.getDeviceIterator(skip_on_error=True):
            if dev.getVendorID() != VID or dev.getProductID() not in MODELS:
                continue
            model = MODELS[dev.getProductID()]
            bcd = dev.getbcdDevice()
            info = DeviceInfo(model.name, "?", bcd & 0xFF, bus=dev.getBusNumber(), address=dev.getDeviceAddress())
            try:
                handle = dev.open()
            except Exception as e:
                info.error = _open_error(e)
                found.append(info)
                continue
            try:
                handle.claimInterface(0)
                full = make_device(_Probe(handle, dev)).info()
                full.model = model.name if model.family != "DVXplorer" else "DVXplorer"
                if full.firmware < model.min_firmware:
                    full.error = f"firmware {full.firmware}, libcaer needs >= {model.min_firmware}"
                found.append(full)
            except Exception as e:
                info.serial = _serial(handle, dev)
                info.error = _open_error(e)
                found.append(info)
            finally:
                try:
                    handle.releaseInterface(0)
                except Exception:
                    pass
                handle.close()
    return found


def _serial(handle, dev):
    try:
        s = handle.getSerialNumber()
    except Exception:
        s = None
    return s or f"TMP{(dev.getBusNumber() << 8) | dev.getDeviceAddress():05d}"


class _Probe:
    """The control half of a transport, for reading a camera's identity during discovery."""
    emulated = False

    def __init__(self, handle, dev):
        self.handle = handle
        self.vid, self.pid, self.bcd_device = dev.getVendorID(), dev.getProductID(), dev.getbcdDevice()
        self.bus, self.address = dev.getBusNumber(), dev.getDeviceAddress()
        self.serial = _serial(handle, dev)

    def control_in(self, request, value, index, length):
        return bytes(self.handle.controlRead(0xC0, request, value, index, length, 1000))

    def control_out(self, request, value, index, data=b""):
        self.handle.controlWrite(0x40, request, value, index, bytes(data), 1000)


def open_transport(serial: str | None = None) -> LibusbTransport:
    """Open the first camera (or the one with ``serial``); raises ``NoDevice`` / ``NoBackend``."""
    usb1 = load_usb1()
    ctx = usb1.USBContext()
    problems = []
    try:
        for dev in ctx.getDeviceIterator(skip_on_error=True):
            if dev.getVendorID() != VID or dev.getProductID() not in MODELS:
                continue
            try:
                handle = dev.open()
            except Exception as e:
                problems.append(f"{MODELS[dev.getProductID()].name}: {_open_error(e)}")
                continue
            if serial and _serial(handle, dev) != serial:
                handle.close()
                continue
            try:
                if handle.getConfiguration() != 1:
                    handle.setConfiguration(1)
                handle.claimInterface(0)
            except Exception as e:
                handle.close()
                problems.append(f"{MODELS[dev.getProductID()].name}: {_open_error(e)}")
                continue
            return LibusbTransport(ctx, dev, handle)
    except BaseException:
        ctx.close()
        raise
    ctx.close()
    what = f"with serial {serial}" if serial else "attached"
    raise NoDevice(f"no iniVation camera {what}" + (f" ({'; '.join(problems)})" if problems else ""))


__all__ = ["discover", "open_transport", "NoDevice", "NoBackend"]
