"""A serial port owned by one reader thread, reopened whenever it goes away (unplug, board reset).

:class:`PortLink` is the I/O half shared by the serial backends (LocAR firmware, stock PANS): it
opens the port, reads whatever arrives and hands the bytes to :meth:`PortLink._on_bytes`, calls
:meth:`PortLink._on_tick` about every ``tick_s``, and when a read or write fails (the USB device
vanished, the pty closed) closes the port, emits ``disconnected``, and keeps retrying the same path
every ``reconnect_interval_s`` until it is back (``connected``). Framing stays in the pure decoders.

``serial_factory(port, baudrate)`` is injectable; the default opens a pyserial ``Serial`` that keeps
what the board said before the port was opened (pyserial flushes the input on open, which would eat
a boot banner written while the host was away).
"""

from __future__ import annotations

import logging
import os
import threading
import time
from typing import Any, Callable

from locar.driver.base import NeighbourEvent, RangingLink
from locar.errors import DeviceError, DeviceNotFoundError

log = logging.getLogger(__name__)

DEFAULT_BAUDRATE = 115200  # the J-Link CDC port of the DWM1001-DEV (hardware-facts.md)


def open_serial(port: str, baudrate: int = DEFAULT_BAUDRATE, *, read_timeout_s: float = 0.05):
    """A pyserial port in raw 8N1 mode that does not flush pending input on open."""
    import serial

    class _KeepInputSerial(serial.Serial):
        _opening = False

        # pyserial 3.5's POSIX open() calls _reset_input_buffer() (tcflush) after configuring the port
        def _reset_input_buffer(self) -> None:
            if not self._opening:
                super()._reset_input_buffer()

        def reset_input_buffer(self) -> None:
            if not self._opening:
                super().reset_input_buffer()

    ser = _KeepInputSerial()
    ser.port = port
    ser.baudrate = baudrate
    ser.timeout = read_timeout_s
    ser.write_timeout = 1.0
    if os.name == "posix":
        ser.exclusive = True  # a second program on the port would steal half the replies
    ser._opening = True
    try:
        ser.open()
    finally:
        ser._opening = False
    return ser


class PortLink(RangingLink):
    """Base of the serial backends: the reader thread, reconnects and writes (subclasses add framing)."""

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = DEFAULT_BAUDRATE,
        serial_factory: Callable[[str, int], Any] | None = None,
        clock: Callable[[], float] = time.time,
        reconnect_interval_s: float = 0.25,
        tick_s: float = 0.05,
        queue_size: int = 10_000,
    ) -> None:
        super().__init__(queue_size=queue_size)
        if baudrate <= 0:
            raise DeviceError(f"baud rate must be positive, got {baudrate}")
        self.port = port
        self.baudrate = baudrate
        self._factory = serial_factory or (lambda p, b: open_serial(p, b))
        self._clock = clock
        self._reconnect_interval_s = reconnect_interval_s
        self._tick_s = tick_s
        self._serial: Any = None
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self._connected = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_error: BaseException | None = None
        self.connects = 0
        self.disconnects = 0
        self.handler_errors = 0
        self.node_id = port  # subclasses replace it once the board says who it is

    # -- lifecycle -------------------------------------------------------------------------------
    def open(self, timeout_s: float = 5.0) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"serial-{self.port}", daemon=True)
        self._thread.start()
        if not self._connected.wait(timeout_s):
            self.close()
            raise DeviceNotFoundError(self.port, f"cannot open serial port {self.port!r} within {timeout_s:g} s: {self._last_error or 'no such port'}")

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._drop_port()
        self._connected.clear()

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    def wait_connected(self, timeout_s: float) -> bool:
        return self._connected.wait(timeout_s)

    # -- hooks for subclasses ----------------------------------------------------------------------
    def _on_connect(self) -> None:
        """Called in the reader thread right after the port (re)opened."""

    def _on_disconnect(self) -> None:
        """Called in the reader thread after the port went away."""

    def _on_bytes(self, data: bytes) -> None:
        """Called in the reader thread with every chunk read."""

    def _on_tick(self) -> None:
        """Called in the reader thread about every ``tick_s`` while connected."""

    # -- I/O ---------------------------------------------------------------------------------------
    def write(self, data: bytes) -> None:
        """Send bytes to the board; raises DeviceError when the port is not open (it reconnects by
        itself; callers retry or wait with :meth:`wait_connected`)."""
        with self._write_lock:
            ser = self._serial
            if ser is None:
                raise DeviceError(f"serial port {self.port!r} is not connected (unplugged?); the link reconnects by itself")
            try:
                ser.write(data)
                ser.flush()
            except Exception as err:  # pyserial raises SerialException/OSError/TypeError on a dead fd
                raise DeviceError(f"writing to {self.port!r} failed: {err}") from err

    def _drop_port(self) -> None:
        with self._write_lock:
            ser, self._serial = self._serial, None
        if ser is not None:
            try:
                ser.close()
            except Exception:  # closing a vanished device may fail again; nothing left to do
                pass

    def _run(self) -> None:
        next_tick = 0.0
        while not self._stop.is_set():
            if self._serial is None:
                try:
                    ser = self._factory(self.port, self.baudrate)
                except Exception as err:  # port absent (unplugged) or busy: retry the same path
                    self._last_error = err
                    self._stop.wait(self._reconnect_interval_s)
                    continue
                with self._write_lock:
                    self._serial = ser
                self.connects += 1
                self._guard(self._on_connect)
                self._connected.set()
                self._emit(NeighbourEvent(self._clock(), "connected", self.node_id, self.port))
            try:
                ser = self._serial
                waiting = ser.in_waiting if ser is not None else 0
                data = ser.read(max(1, min(waiting, 4096))) if ser is not None else b""
            except Exception as err:  # the device vanished mid-read
                self._lost(err)
                continue
            if data:
                self._guard(self._on_bytes, bytes(data))
            now = time.monotonic()
            if now >= next_tick:
                next_tick = now + self._tick_s
                self._guard(self._on_tick)

    def _lost(self, err: BaseException) -> None:
        log.info("serial port %s went away: %s; reconnecting", self.port, err)
        self._last_error = err
        self._connected.clear()
        self._drop_port()
        self.disconnects += 1
        self._guard(self._on_disconnect)
        self._emit(NeighbourEvent(self._clock(), "disconnected", self.node_id, str(err)))
        self._stop.wait(self._reconnect_interval_s)

    def _guard(self, fn, *args) -> None:
        # a bug in a handler must not kill the thread that owns the port
        try:
            fn(*args)
        except Exception:
            self.handler_errors += 1
            log.exception("serial link %s: handler %s failed", self.port, getattr(fn, "__name__", fn))
