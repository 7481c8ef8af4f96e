"""The transport a camera is driven through: synchronous vendor control transfers and asynchronous bulk IN
transfers. ``LibusbTransport`` talks to a real device through libusb (the ``libusb1`` package, with the
library from the ``libusb-package`` wheel when the system has none: ``pip install mahowald[usb]``);
``hw.usb.emulator.EmulatedTransport`` implements the same interface in process.

Bulk streaming follows libcaer's ``usb_utils.c``: ``transfers`` (at least 8) transfers of ``size`` bytes stay
submitted; a completed one hands its bytes to ``on_data(bytes, arrival_ns)`` (``time.perf_counter_ns`` at
completion, in the transport's event thread) and is resubmitted. A transfer that ends in any status other
than completed or cancelled (no device, error, stall: what an unplug produces) is not resubmitted; when the
last transfer is gone ``on_end(reason)`` is called once with ``"unplugged"`` if any failed, else
``"stopped"``. Data carried by cancelled transfers is still delivered.
"""
from __future__ import annotations

import threading
import time

MIN_TRANSFERS = 8


class NoBackend(RuntimeError):
    """libusb is not available (the optional ``usb`` extra is not installed)."""


class Transport:
    """Interface; attributes ``vid``, ``pid``, ``bcd_device``, ``serial``, ``bus``, ``address``."""
    vid = pid = bcd_device = 0
    serial = ""
    bus = address = None
    emulated = False

    def control_out(self, request: int, value: int, index: int, data: bytes = b"") -> None:
        raise NotImplementedError

    def control_in(self, request: int, value: int, index: int, length: int) -> bytes:
        raise NotImplementedError

    def clear_halt(self, endpoint: int) -> None:
        raise NotImplementedError

    def start_bulk(self, endpoint: int, transfers: int, size: int, on_data, on_end) -> None:
        raise NotImplementedError

    def stop_bulk(self, timeout: float = 2.0) -> None:
        raise NotImplementedError

    def close(self) -> None:
        pass

    @property
    def in_flight(self) -> int:
        return 0


def load_usb1():
    """The ``usb1`` module with a loaded libusb: the system's, else the ``libusb-package`` wheel's."""
    try:
        import usb1
    except ImportError as e:
        raise NoBackend("USB access needs the optional dependencies: pip install 'mahowald[usb]' "
                        "(libusb1 and libusb-package)") from e
    try:
        import libusb_package
        path = libusb_package.get_library_path()
    except Exception:  # no wheel: libusb1 finds the system library itself
        path = None
    if path is not None and not getattr(load_usb1, "_loaded", False):
        import ctypes
        try:
            usb1.loadLibrary(ctypes.CDLL(path))
        except OSError as e:
            raise NoBackend(f"cannot load libusb from {path}: {e}") from e
        load_usb1._loaded = True
    return usb1


class LibusbTransport(Transport):
    """A real camera through libusb (``handle`` from ``usb1``); opened by ``hw.usb.discover.open_transport``."""
    REQUEST_OUT = 0x40   # vendor, device, host-to-device
    REQUEST_IN = 0xC0

    def __init__(self, context, device, handle, timeout_ms: int = 1000):
        self.usb1 = load_usb1()
        self.ctx, self.device, self.handle = context, device, handle
        self.vid, self.pid = device.getVendorID(), device.getProductID()
        self.bcd_device = device.getbcdDevice()
        self.bus, self.address = device.getBusNumber(), device.getDeviceAddress()
        try:
            self.serial = handle.getSerialNumber() or ""
        except Exception:
            self.serial = ""
        if not self.serial:   # libcaer's stand-in for a device without a serial descriptor
            self.serial = f"TMP{(self.bus << 8) | self.address:05d}"
        self.timeout_ms = timeout_ms
        self._transfers: list = []
        self._active = 0
        self._failed = 0
        self._running = False
        self._lock = threading.Lock()
        self._thread = None
        self._on_data = self._on_end = None

    def control_out(self, request, value, index, data=b""):
        self.handle.controlWrite(self.REQUEST_OUT, request, value, index, bytes(data), self.timeout_ms)

    def control_in(self, request, value, index, length):
        return bytes(self.handle.controlRead(self.REQUEST_IN, request, value, index, length, self.timeout_ms))

    def clear_halt(self, endpoint):
        self.handle.clearHalt(endpoint)

    @property
    def in_flight(self) -> int:
        return self._active

    def start_bulk(self, endpoint, transfers, size, on_data, on_end):
        if transfers < MIN_TRANSFERS:
            raise ValueError(f"keep at least {MIN_TRANSFERS} transfers in flight (got {transfers})")
        self._on_data, self._on_end = on_data, on_end
        self._running = True
        self._failed = 0
        for _ in range(transfers):
            tr = self.handle.getTransfer()
            tr.setBulk(endpoint, size, callback=self._callback, timeout=0)
            tr.submit()
            self._transfers.append(tr)
            self._active += 1
        self._thread = threading.Thread(target=self._events, name="usb-events", daemon=True)
        self._thread.start()

    def _events(self):
        while self._active > 0:
            try:
                self.ctx.handleEventsTimeout(0.01)
            except self.usb1.USBErrorInterrupted:
                continue
            except Exception:   # the context went away: treat every transfer as failed
                with self._lock:
                    self._failed += self._active
                    self._active = 0
                break
        self._on_end("unplugged" if self._failed else "stopped")

    def _callback(self, tr):
        u = self.usb1
        status = tr.getStatus()
        if status in (u.TRANSFER_COMPLETED, u.TRANSFER_CANCELLED):
            n = tr.getActualLength()
            if n:
                self._on_data(bytes(tr.getBuffer()[:n]), time.perf_counter_ns())
        if status == u.TRANSFER_COMPLETED and self._running:
            try:
                tr.submit()
                return
            except Exception:
                status = -1
        with self._lock:
            if status != u.TRANSFER_CANCELLED:
                self._failed += 1
            self._active -= 1

    def stop_bulk(self, timeout=2.0):
        self._running = False
        deadline = time.monotonic() + timeout
        while self._active > 0 and time.monotonic() < deadline:
            for tr in self._transfers:
                try:
                    tr.cancel()
                except Exception:   # already done
                    pass
            time.sleep(0.001)
        if self._thread is not None:
            self._thread.join(max(0.0, deadline - time.monotonic()) + 0.1)
        self._transfers.clear()

    def close(self):
        try:
            self.handle.releaseInterface(0)
        except Exception:
            pass
        try:
            self.handle.close()
        finally:
            self.ctx.close()
